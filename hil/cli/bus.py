"""`lcacc bus`: the embedded loopback bus on its own."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from lcacc_ecu.cli import CLOCKS
from lcacc_ecu.cli_options import ConfigError
from lcacc_ecu.process import stop_on_signals


@click.command("bus")
@click.option("--url-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also write the URL to DIR/bus.url (mode 0600) for the other commands.")
@click.option("--log", "logs", multiple=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Log the bus to this file (repeatable; formats as lcacc run --log).")
@click.option("--clock", type=click.Choice(CLOCKS), default="realtime", show_default=True,
              help="Log timestamps: wall time, or the SIM_TIME of HIL_SYNC frames (lockstep).")
def bus_command(url_dir: Path | None, logs: tuple[Path, ...], clock: str) -> None:
    """Run the embedded loopback bus on its own (as `lcacc run` does), until Ctrl-C.

    Prints the URL (it carries the bus's secret) on stdout; every node, tool or foreign peer
    joins with python-can's remote interface: -i remote -c URL.
    """
    import can

    from hil.bus.log import BusLog, LogFormatError, log_format
    from hil.bus.server import EmbeddedBus

    for path in logs:
        try:
            log_format(path)
        except LogFormatError as exc:
            raise ConfigError(str(exc)) from exc
    stop = stop_on_signals()
    bus_log = BusLog(logs, lockstep=clock == "lockstep",
                     epoch_s=round(time.time(), 3)) if logs else None
    if url_dir is not None and not url_dir.is_dir():
        raise ConfigError(f"--url-dir {url_dir}: no such folder")
    with EmbeddedBus() as embedded:
        if url_dir is not None:
            embedded.write_url(url_dir)
        local = embedded.local_bus()
        notifier = can.Notifier(local, [bus_log], timeout=0.05) if bus_log else None
        click.echo(embedded.url)
        click.echo(f"bus: -i remote -c {embedded.url} (Ctrl-C ends it)", err=True)
        sys.stdout.flush()
        try:
            stop.wait()
        finally:
            if notifier is not None:
                notifier.stop()
            local.shutdown()
