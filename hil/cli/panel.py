"""`lcacc panel`: the live panel in the browser for any bus."""

from __future__ import annotations

from pathlib import Path

import click

from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.cli_options import (
    ConfigError,
    bus_options,
    load_ecu_params,
    open_cli_bus,
    params_option,
    profile_option,
)
from lcacc_ecu.process import stop_on_signals


@click.command("panel")
@bus_options
@click.option("--port", type=click.IntRange(0, 65535), default=0, show_default=True,
              help="Port on 127.0.0.1 (0: any free one).")
@click.option("--url-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also write the page's URL (it carries the secret) to DIR/panel.url, 0600.")
@params_option("TOML file of ECU parameters: the THW/TTC of the drawn eq. 11 distances.")
@profile_option("product")
def panel_command(bus_opts: BusOptions, port: int, url_dir: Path | None,
                  params_file: str | None, profile: str) -> None:
    """A live panel in the browser for any bus: the car, the ECU, the bus table, the DTCs,
    and the driver's controls and fault injection. Runs until Ctrl-C.

    Prints the page's URL (127.0.0.1, a secret path: open it in a browser on this machine)."""
    from hil.third_node.panel.server import Panel

    params = load_ecu_params(params_file, None, None, profile)
    bus = open_cli_bus(bus_opts)
    panel = Panel(bus, "lcacc panel", params, open_uds_bus=lambda: open_cli_bus(bus_opts),
                  port=port)
    try:
        try:
            panel.start()
        except OSError as exc:
            raise ConfigError(f"--port {port}: {exc.strerror or exc}") from exc
        if url_dir is not None:
            panel.write_url(url_dir)
        click.echo(panel.url)
        click.echo("panel: serving until Ctrl-C", err=True)
        stop_on_signals().wait()
    finally:
        panel.close()
        bus.shutdown()
