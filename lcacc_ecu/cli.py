"""`lcacc-ecu`: the ECU's own commands (also part of `lcacc`): run the ECU node, benchmarks.

This module never imports `hil`: the ECU ships and runs without the test equipment.
"""

from __future__ import annotations

import dataclasses
import signal
import sys
import threading
from pathlib import Path

import click

from lcacc_ecu.can.bus import BusError, open_bus
from lcacc_ecu.can.contract import ECU_RECEIVE
from lcacc_ecu.cli_options import ConfigError, bus_options, params_option, solver_option
from lcacc_ecu.clock import Clock, LockstepClock, RealTimeClock
from lcacc_ecu.core.params import ParamError, Params, load_params

CLOCKS = ("realtime", "lockstep")


def load_ecu_params(params_file: str | None, controller: str | None,
                    solver: str | None) -> Params:
    """Package defaults, then the file, then command-line choices; errors exit 2."""
    try:
        params = load_params(params_file) if params_file else Params()
    except ParamError as exc:
        raise ConfigError(f"bad parameter file: {exc}") from exc
    if controller:
        params = params.replace(controller=controller)
    if solver:
        params = params.replace(solver=dataclasses.replace(params.solver, backend=solver))
    return params


def make_clock(kind: str, params: Params) -> Clock:
    if kind == "lockstep":
        from lcacc_ecu.can.contract import sync_decoder

        return LockstepClock(sync_decoder(), params.timing.T)
    return RealTimeClock(params.timing.T)


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT/SIGTERM, so loops finish their cycle and shut down cleanly."""
    stop = threading.Event()

    def handler(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


@click.command("ecu")
@bus_options
@click.option("--clock", type=click.Choice(CLOCKS), default="realtime", show_default=True,
              help="realtime: 20 Hz on absolute deadlines; lockstep: one cycle per HIL sync frame.")
@click.option("--controller", type=click.Choice(["lcacc", "acc"]), default=None,
              help="LCACC (default) or the paper's conventional-ACC baseline.")
@params_option()
@solver_option
@click.option("--stats-out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the node's timing and frame statistics here as JSON on exit.")
@click.option("--max-cycles", type=click.IntRange(min=1), default=None,
              help="Stop after this many cycles (default: until SIGINT/SIGTERM).")
def ecu_command(bus_opts, clock: str, controller: str | None, params_file: str | None,
                solver: str | None, stats_out: Path | None, max_cycles: int | None) -> None:
    """Run the LCACC ECU on a CAN bus."""
    from lcacc_ecu.node import EcuNode  # heavy imports only for this command

    params = load_ecu_params(params_file, controller, solver)
    try:
        bus = open_bus(bus_opts, consumed=ECU_RECEIVE)  # own TX IDs too: spoof detection
    except BusError as exc:
        raise ConfigError(str(exc)) from exc
    stop = stop_on_signals()
    node = EcuNode(bus, params, make_clock(clock, params))
    click.echo(f"ecu: {params.controller} on {bus.channel_info}, clock {clock}", err=True)
    code = 0
    try:
        node.run(stop, max_cycles)
    except Exception as exc:  # the bus went away: report, keep the stats
        click.echo(f"ecu: bus failure: {type(exc).__name__}: {exc}", err=True)
        code = 3
    finally:
        if stats_out:
            node.write_stats(stats_out)
        bus.shutdown()
    sys.exit(code)


@click.command("bench")
@click.option("--solver", type=click.Choice(["osqp", "daqp"]), default="daqp", show_default=True)
@click.option("--steps", type=click.IntRange(min=2000), default=2000, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Scenario randomness.")
@click.option("--target", type=click.Choice(["controller", "mpc"]), default="controller",
              show_default=True, help="Time the whole Controller.step or Mpc.solve alone.")
@click.option("--compare", is_flag=True,
              help="Replay the recorded QPs through the solver and DAQP (exact): accuracy.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def bench_command(solver: str, steps: int, seed: int, target: str, compare: bool,
                  as_json: bool) -> None:
    """Time closed-loop controller steps (median, p99, max in microseconds)."""
    from lcacc_ecu.bench import main as bench_main

    argv = ["--solver", solver, "--steps", str(steps), "--seed", str(seed), "--target", target]
    argv += ["--compare"] * compare + ["--json"] * as_json
    sys.exit(bench_main(argv))


@click.command("bench-can")
@click.option("--frames", type=click.IntRange(min=1000), default=200_000, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def bench_can_command(frames: int, as_json: bool) -> None:
    """Decode + supervision throughput of the ECU's consumed messages (frames/s)."""
    from lcacc_ecu.can.bench import main as can_bench_main

    sys.exit(can_bench_main(["--frames", str(frames)] + (["--json"] if as_json else [])))


ECU_COMMANDS = (ecu_command, bench_command, bench_can_command)


@click.group()
def main() -> None:
    """The LCACC ECU (Dang et al. 2015) on a CAN bus."""


for _cmd in ECU_COMMANDS:
    main.add_command(_cmd)
