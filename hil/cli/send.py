"""`lcacc send`: one raw frame in can-utils cansend syntax."""

from __future__ import annotations

import click

from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.cli_options import FiniteFloatRange, bus_options, open_cli_bus
from lcacc_ecu.process import stop_on_signals


@click.command("send")
@click.argument("frame")
@bus_options
@click.option("--count", type=click.IntRange(min=1), default=1, show_default=True,
              help="Send the frame this many times.")
@click.option("--period", "period_ms", type=FiniteFloatRange(min=0.0), default=100.0,
              show_default=True, help="Milliseconds between frames (with --count).")
def send_command(frame: str, bus_opts: BusOptions, count: int, period_ms: float) -> None:
    """Send one raw FRAME in can-utils cansend syntax: 123#DEADBEEF, 1F334455#11.22,
    123#R, 213##311223344 (CAN FD). The data goes out as given: no CRC, no counter."""
    import time

    from hil.third_node.cansend import FrameSyntaxError, parse_frame

    try:
        msg = parse_frame(frame)
    except FrameSyntaxError as exc:
        raise click.BadParameter(str(exc), param_hint="FRAME") from exc
    bus = open_cli_bus(bus_opts)
    stop = stop_on_signals()
    sent = 0
    start = time.monotonic()
    try:
        while sent < count and not stop.is_set():
            if sent:  # absolute deadlines: the period does not drift with the send time
                stop.wait(max(0.0, start + sent * period_ms / 1e3 - time.monotonic()))
                if stop.is_set():
                    break
            bus.send(msg)
            sent += 1
    finally:
        bus.shutdown()
    click.echo(f"sent {sent} x {frame}", err=True)
