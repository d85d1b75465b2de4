"""`lcacc monitor`: the live bus decoded with the DBC."""

from __future__ import annotations

import sys

import click

from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.cli_options import FiniteFloatRange, bus_options, open_cli_bus
from lcacc_ecu.process import stop_on_signals


@click.command("monitor")
@bus_options
@click.option("--duration", type=FiniteFloatRange(min=0.1), default=None,
              help="Stop after this many seconds (default: until Ctrl-C).")
@click.option("--interval", type=FiniteFloatRange(min=0.1), default=1.0, show_default=True,
              help="Seconds between table refreshes.")
def monitor_command(bus_opts: BusOptions, duration: float | None, interval: float) -> None:
    """Decode the live bus with the DBC: per-ID rate, age and latest values."""
    from hil.third_node.monitor import monitor

    bus = open_cli_bus(bus_opts)
    try:
        monitor(bus, stop_on_signals(), duration, interval, click.echo,
                clear=sys.stdout.isatty())
    finally:
        bus.shutdown()
