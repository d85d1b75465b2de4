"""`lcacc-ecu`: the ECU's own commands (also part of `lcacc`): run the ECU node, benchmarks.

This module never imports `hil`: the ECU ships and runs without the test equipment.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import click

from lcacc_ecu.can.bus import open_bus, redact
from lcacc_ecu.can.lean_import import skip_mf4_support
from lcacc_ecu.cli_options import (
    CleanGroup,
    ConfigError,
    FiniteFloatRange,
    bus_options,
    check_rt_clock,
    check_writable,
    load_ecu_params,
    open_cli_bus,
    params_option,
    profile_option,
    rt_options,
    secoc_from_env,
    solver_option,
)
from lcacc_ecu.core.params import Params
from lcacc_ecu.process import disk_error_text, stop_on_signals
from lcacc_ecu.rt import DEFAULT_PRIORITY

if TYPE_CHECKING:
    from lcacc_ecu.clock import Clock

CLOCKS = ("realtime", "lockstep")


def make_clock(kind: str, params: Params, lockstep_timeout_s: float = 10.0,
               on_slack: Callable[[float], None] | None = None) -> Clock:
    from lcacc_ecu.clock import LockstepClock, RealTimeClock

    if kind == "lockstep":
        from lcacc_ecu.can.contract import sync_decoder

        def lost(silent_s: float) -> None:
            click.echo(f"ecu: lock-step master silent for {silent_s:.1f} s (> --lockstep-timeout "
                       f"{lockstep_timeout_s:g} s): taking the safe state", err=True)

        return LockstepClock(sync_decoder(), params.timing.T,
                             master_timeout_s=lockstep_timeout_s, on_master_lost=lost)
    return RealTimeClock(params.timing.T, on_slack=on_slack)


@click.command("ecu")
@bus_options
@click.option("--clock", type=click.Choice(CLOCKS), default="realtime", show_default=True,
              help="realtime: 20 Hz on absolute deadlines; lockstep: one cycle per HIL sync frame.")
@click.option("--controller", type=click.Choice(["lcacc", "acc"]), default=None,
              help="LCACC (default) or the paper's conventional-ACC baseline.")
@params_option()
@profile_option("product")
@solver_option
@click.option("--stats-out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the node's timing and frame statistics here as JSON on exit.")
@click.option("--max-cycles", type=click.IntRange(min=1), default=None,
              help="Stop after this many cycles (default: until SIGINT/SIGTERM).")
@click.option("--lockstep-timeout", type=FiniteFloatRange(min=0.1, max=3600.0), default=10.0,
              show_default=True,
              help="Lock-step: wait this long for a paused time master (debugger, SIGSTOP) "
              "before taking the safe state; shorter pauses leave the run unchanged.")
@click.option("--reconnect/--no-reconnect", default=True, show_default=True,
              help="When the bus fails, keep the safe state and reopen it with backoff.")
@click.option("--state-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder of the DTC memory and calibration (dtc.json, calibration.json); "
              "default $XDG_STATE_HOME/lcacc (~/.local/state/lcacc).")
@click.option("--vin", default=None, help="Vehicle identification number (DID F190, 17 "
              "characters A-Z 0-9 without I, O, Q).")
@click.option("--serial", default=None, help="ECU serial number (DID F18C, up to 16 "
              "ASCII characters).")
@rt_options(DEFAULT_PRIORITY, "SCHED_FIFO priority of the ECU")
def ecu_command(bus_opts, clock: str, controller: str | None, params_file: str | None,
                profile: str, solver: str | None, stats_out: Path | None, max_cycles: int | None,
                lockstep_timeout: float, reconnect: bool, state_dir: Path | None,
                vin: str | None, serial: str | None, rt_request) -> None:
    """Run the LCACC ECU on a CAN bus, with its UDS diagnostic server (docs/diagnostics.md)."""
    from lcacc_ecu import rt
    from lcacc_ecu.can.contract import ECU_RECEIVE
    from lcacc_ecu.diag import ecu as diag_ecu  # heavy imports only for this command
    from lcacc_ecu.diag.addressing import SERVER_RX_IDS
    from lcacc_ecu.diag.security import secret_from_env
    from lcacc_ecu.node import BusLost, EcuNode

    check_rt_clock(rt_request, clock)
    try:
        uds_secret = secret_from_env(os.environ)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    params = load_ecu_params(params_file, controller, solver, profile)
    vin, serial = check_identity(vin or diag_ecu.DEFAULT_VIN, serial or diag_ecu.DEFAULT_SERIAL)
    if stats_out:
        check_writable(stats_out, "--stats-out")
    store_dir = open_state_dir(state_dir)
    # own TX IDs too (spoof detection) and the diagnostic requests (the UDS server)
    secoc = secoc_from_env()  # one verifier for the process: its freshness outlives a reopen
    bus = open_cli_bus(bus_opts, consumed=ECU_RECEIVE, ids=SERVER_RX_IDS, secoc=secoc)
    stop = stop_on_signals()

    def reopen():
        return open_bus(bus_opts, consumed=ECU_RECEIVE, ids=SERVER_RX_IDS, secoc=secoc)

    def log(text: str) -> None:
        click.echo(text, err=True)

    rt_state = rt.apply(rt_request, log, "ecu")
    params, link, tap, writer = diag_ecu.setup(params, store_dir, vin, serial, log, uds_secret)
    node = EcuNode(bus, params, make_clock(clock, params, lockstep_timeout, rt_state.gc.slack),
                   reopen=reopen if reconnect else None, stats_path=stats_out, diag=link,
                   wrap_bus=tap, secoc=secoc)
    node.stats.rt = rt_state
    click.echo(f"ecu: {params.controller} on {redact(bus.channel_info)}, profile "
               f"{params.profile}, clock {clock}"
               f"{', SecOC-authenticated frames (CAN FD)' if secoc else ''}"
               f"{rt_banner(rt_state)}, diagnostics 0x7E0/0x7E8, state "
               f"{store_dir or 'in memory only'}", err=True)
    writer.start()
    code = 0
    try:
        if rt_request.rt:
            rt_state.gc.start()  # start-up done: freeze the heap, collect only in slack
        node.run(stop, max_cycles)
    except BusLost as exc:  # the bus went away (--no-reconnect): report, keep the stats
        click.echo(f"ecu: bus failure: {exc}", err=True)
        code = 3
    finally:
        writer.stop()
        if stats_out:
            try:
                node.write_stats(stats_out)
            except OSError as exc:
                click.echo(f"ecu: cannot write --stats-out {stats_out}: "
                           f"{disk_error_text(exc)}", err=True)
                code = code or 1
        node.bus.shutdown()
    sys.exit(code)


def rt_banner(state) -> str:
    """The start-up line's note of the node's real-time settings ('' when none)."""
    bits = [f"{state.policy} {state.priority}"] if state.policy == "SCHED_FIFO" else []
    bits += ["memory locked"] * state.memory_locked
    bits += [f"CPU {state.cpu}"] if state.cpu is not None else []
    return f", {', '.join(bits)}" if bits else ""


def check_identity(vin: str, serial: str) -> tuple[str, str]:
    """--vin (ISO 3779: 17 of A-Z 0-9 but I, O, Q) and --serial (1..16 printable ASCII)."""
    import re

    if not re.fullmatch(r"[A-HJ-NPR-Z0-9]{17}", vin):
        raise ConfigError(f"--vin {vin!r}: a VIN is 17 characters of A-Z and 0-9 without I, O, "
                          "Q (e.g. WLCACC00000000001)")
    if not (1 <= len(serial) <= 16 and serial.isascii() and serial.isprintable()):
        raise ConfigError(f"--serial {serial!r}: 1 to 16 printable ASCII characters")
    return vin, serial


def open_state_dir(state_dir: Path | None) -> Path | None:
    """The DTC memory's folder, created if missing: an explicit --state-dir that cannot be
    used exits 2; the default one falls back to memory only, with a warning."""
    import os

    from lcacc_ecu.diag.store import default_state_dir

    folder = state_dir or default_state_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise PermissionError(f"{folder}: not writable")
    except OSError as exc:
        why = exc.strerror or str(exc)
        if state_dir is not None:
            raise ConfigError(f"--state-dir {folder}: cannot use it ({why})") from exc
        click.echo(f"ecu: state folder {folder} unusable ({why}): DTC memory in RAM only",
                   err=True)
        return None
    return folder


@click.command("bench")
@click.option("--solver", type=click.Choice(["osqp", "daqp"]), default="daqp", show_default=True)
@click.option("--steps", type=click.IntRange(min=2000), default=2000, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Scenario randomness.")
@click.option("--target", type=click.Choice(["controller", "mpc"]), default="controller",
              show_default=True, help="Time the whole Controller.step or Mpc.solve alone.")
@click.option("--compare", is_flag=True,
              help="Replay the recorded QPs through the solver and DAQP (exact): accuracy.")
@click.option("--breakdown", is_flag=True,
              help="Time the phases of Controller.step instead (mean per step).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def bench_command(solver: str, steps: int, seed: int, target: str, compare: bool,
                  breakdown: bool, as_json: bool) -> None:
    """Time closed-loop controller steps (median, p99, max in microseconds)."""
    from lcacc_ecu.bench import main as bench_main

    if compare and breakdown:
        raise click.UsageError("--compare and --breakdown are two different benchmarks: "
                               "choose one")
    argv = ["--solver", solver, "--steps", str(steps), "--seed", str(seed), "--target", target]
    argv += ["--compare"] * compare + ["--breakdown"] * breakdown + ["--json"] * as_json
    sys.exit(bench_main(argv))


@click.command("bench-can")
@click.option("--frames", type=click.IntRange(min=1000), default=200_000, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def bench_can_command(frames: int, as_json: bool) -> None:
    """Decode + supervision throughput of the ECU's consumed messages (frames/s)."""
    from lcacc_ecu.can.bench import main as can_bench_main

    sys.exit(can_bench_main(["--frames", str(frames)] + (["--json"] if as_json else [])))


@click.command("rt-check")
@click.option("--duration", type=FiniteFloatRange(min=0.1, max=3600.0), default=5.0,
              show_default=True, help="Seconds of the loop per mode (normal, then --rt).")
@click.option("--period", type=FiniteFloatRange(min=0.1, max=1000.0), default=10.0,
              show_default=True, help="Loop period in milliseconds.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def rt_check_command(duration: float, period: float, as_json: bool) -> None:
    """This machine's timing floor: an absolute-deadline loop with and without --rt.

    Wake-up lateness p50/p99/max of each and a one-line verdict: fit for 20 Hz HIL when
    p99 <= 1 ms and max <= 5 ms. Exit 0 fit, 1 not fit."""
    import json

    from lcacc_ecu.rtcheck import rt_check, text_report

    result = rt_check(duration, period / 1e3)
    click.echo(json.dumps(result, indent=1) if as_json else text_report(result))
    sys.exit(0 if result["fit"] else 1)


ECU_COMMANDS = (ecu_command, bench_command, bench_can_command, rt_check_command)


@click.group(cls=CleanGroup)
def main() -> None:
    """The LCACC ECU (Dang et al. 2015) on a CAN bus."""


for _cmd in ECU_COMMANDS:
    main.add_command(_cmd)


def entry() -> None:
    """The ``lcacc-ecu`` program (console script, ``python -m lcacc_ecu``, the launcher's ECU
    process): :func:`main` without python-can's MF4 support, which the ECU never uses."""
    skip_mf4_support(sys.argv[1:])
    main()
