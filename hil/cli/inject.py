"""`lcacc inject`: a driver input, a frame fault or a flood on a running bus."""

from __future__ import annotations

import click

from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.cli_options import FiniteFloatRange, bus_options, open_cli_bus
from lcacc_ecu.process import stop_on_signals

INJECT_HELP = """Send a driver input or a frame fault to the plant on a running bus, or flood it.

\b
  turn-signal left|right|off     set-speed KMH (0..250)    time-gap S (0.5..5)
  style C (0.1..2.5)             acc on|off                pedal brake|gas|release
        (the ranges DRIVER_INPUTS carries; the ECU clamps a time gap to 0.8..2.2 s and a
        style to 0.5..2, and reports what it uses)
  fault KIND MESSAGE [--duration S] [--value X]
        KIND: drop delay duplicate stuck counter crc dlc range noise spoof, or none
        (ends an open fault on MESSAGE); --duration 0 = until released; --value: delay
        steps, noise bits per frame
  flood RATE --duration S [--seed N]   random frames (random 11-bit IDs, DLC, payload)
"""

DRIVER_INPUTS = ("turn-signal", "set-speed", "time-gap", "style", "acc", "pedal")


@click.command("inject", help=INJECT_HELP)
@click.argument("what", type=click.Choice([*DRIVER_INPUTS, "fault", "flood"]))
@click.argument("args", nargs=-1, required=True)
@click.option("--duration", type=FiniteFloatRange(min=0.0), default=None,
              help="fault: seconds (0 = until released; default 0); flood: seconds (default 1).")
@click.option("--value", type=FiniteFloatRange(), default=0.0, show_default=True,
              help="fault: the kind's parameter (delay steps, noise bits).")
@click.option("--seed", type=int, default=0, show_default=True, help="flood: random seed.")
@bus_options
def inject_command(what: str, args: tuple[str, ...], duration: float | None, value: float,
                   seed: int, bus_opts: BusOptions) -> None:
    from hil.third_node.injector import (
        InjectError,
        fault_frames,
        flood_plan,
        inject_frames,
        send_flood,
    )

    want = {"fault": 2}.get(what, 1)
    plan: list = []
    if len(args) != want:
        usage = {"fault": "KIND MESSAGE", "flood": "RATE"}.get(what, "VALUE")
        raise click.UsageError(f"inject {what} takes {usage}")
    try:
        if what == "fault":
            frames = fault_frames(args[0], args[1], duration or 0.0, value)
        elif what == "flood":
            try:
                rate = float(args[0])
            except ValueError:
                raise InjectError(f"flood RATE must be frames/s, got {args[0]!r}") from None
            plan = flood_plan(rate, 1.0 if duration is None else duration, seed)
            frames = []
        else:
            frames = inject_frames(what, args[0])
    except InjectError as exc:
        raise click.BadParameter(str(exc), param_hint="ARGS") from exc
    bus = open_cli_bus(bus_opts)
    try:
        if what == "flood":
            sent = send_flood(bus, plan, stop_on_signals())
            click.echo(f"flooded {sent} frames", err=True)
            return
        for frame in frames:
            bus.send(frame)
    finally:
        bus.shutdown()
    click.echo(f"sent {what} {' '.join(args)}", err=True)
