"""`lcacc`: the HIL rig's command line - run, compare, plant, inject, monitor, scenarios.

A thin layer of subcommands over library calls; the ECU's own commands (`ecu`, `bench`,
`bench-can`) come from :mod:`lcacc_ecu.cli`, the diagnostic tester `diag` from
:mod:`hil.diag_cli`. Exit codes: 0 ok / all checks passed,
1 a check failed or a node died, 2 usage or configuration error.
"""

from __future__ import annotations

import errno
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import click

from hil.diag_cli import diag_command
from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.can.lean_import import skip_mf4_support
from lcacc_ecu.cli import CLOCKS, ECU_COMMANDS
from lcacc_ecu.cli_options import (
    CleanGroup,
    ConfigError,
    FiniteFloatRange,
    bus_options,
    check_rt_clock,
    check_writable,
    open_cli_bus,
    params_file_error,
    params_option,
    profile_option,
    rt_options,
    secoc_from_env,
    solver_option,
)
from lcacc_ecu.process import disk_error_text, stop_on_signals
from lcacc_ecu.rt import DEFAULT_PRIORITY

if TYPE_CHECKING:
    from lcacc_ecu.core.params import Params


def _load(ref: str):
    from hil.scenario.schema import ScenarioError, load_scenario

    try:
        return load_scenario(ref)
    except ScenarioError as exc:
        raise ConfigError(str(exc)) from exc


def _params(params_file: str | None, profile: str = "product") -> Params:
    """The run's parameters; a bad file fails before any process starts (exit 2)."""
    from hil.rig.run_params import run_params
    from lcacc_ecu.core.params import ParamError

    try:
        return run_params(params_file, profile)
    except ParamError as exc:
        raise ConfigError(f"bad parameter file: {exc}") from exc
    except (UnicodeDecodeError, RecursionError, ValueError, OSError) as exc:
        raise ConfigError(params_file_error(params_file, exc)) from exc


def _open(bus_opts: BusOptions, consumed=None):
    return open_cli_bus(bus_opts, consumed=consumed)


@click.group(cls=CleanGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="lcacc-hil")
def main() -> None:
    """HIL CAN ECU emulator of the LCACC controller (Dang et al., IEEE T-ITS 2015)."""


for _cmd in ECU_COMMANDS:
    main.add_command(_cmd)
main.add_command(diag_command)


def entry() -> None:
    """The ``lcacc`` program (console script, ``python -m hil``): :func:`main` in a process
    that loads python-can's MF4 support only when the command line names an .mf4 file."""
    skip_mf4_support(sys.argv[1:])
    main()


@main.command("scenarios")
def scenarios_command() -> None:
    """List the built-in scenarios, one line each."""
    from hil.scenario.schema import builtin_names, load_scenario

    names = builtin_names()
    width = max(len(n) for n in names)
    for name in names:
        sc = load_scenario(name)
        click.echo(f"{name:<{width}} {sc.duration_s:5.0f} s  {headline(sc.description)}")


def headline(description: str) -> str:
    """What a scenario tests, in one line: its description up to the first ': ' or '. ',
    past a one-word label ("Degradation: the Lo radar track is dropped ..." -> "the Lo radar
    track is dropped ...")."""
    text = " ".join(description.split())
    parts = _split_outside_parentheses(text, ": ")
    if len(parts) > 1 and " " not in parts[0]:
        parts = parts[1:]
    head = _split_outside_parentheses(parts[0], ". ")[0].rstrip(".")
    return head[:1].upper() + head[1:]


def _split_outside_parentheses(text: str, sep: str) -> list[str]:
    """``text.split(sep)``, but never inside (...)."""
    parts, depth, start, i = [], 0, 0, 0
    while i < len(text):
        c = text[i]
        depth += (c == "(") - (c == ")")
        if depth == 0 and text.startswith(sep, i):
            parts.append(text[start:i])
            start = i = i + len(sep)
            continue
        i += 1
    return [*parts, text[start:]]


@main.command("run")
@click.argument("scenario")
@bus_options
@click.option("--controller", type=click.Choice(["lcacc", "acc"]), default="lcacc",
              show_default=True, help="LCACC or the paper's conventional-ACC baseline.")
@click.option("--ecu", "ecu_kind", type=click.Choice(("ours", "external")), default="ours",
              show_default=True, help="external: start no ECU; the device on the bus (an "
              "adapter's hardware, another process) drives and is judged, its health too.")
@click.option("--clock", type=click.Choice(CLOCKS), default=None,
              help="lockstep: the plant is time master (deterministic, faster than real "
              "time); realtime: both nodes on the wall clock at 20 Hz. Default: lockstep, "
              "realtime with --ecu external (lockstep when the device answers HIL_SYNC).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Results folder (default: out/SCENARIO-CONTROLLER, "
              "out/SCENARIO-external).")
@params_option("TOML file overriding ECU parameters.")
@profile_option("product")
@solver_option
@click.option("--quiet", "-q", is_flag=True, help="No progress line, only the verdict.")
@click.option("--panel", is_flag=True, help="Serve the live panel (lcacc panel) on the run's "
              "bus; its URL is printed on stderr. Best with --clock realtime.")
@click.option("--no-report", is_flag=True, help="Skip report.html (the verdict and the "
              "plots of the run; drawing it takes ~1 s).")
@click.option("--lockstep-timeout", type=FiniteFloatRange(min=0.1, max=3600.0), default=10.0,
              show_default=True, help="Lock-step: the ECU waits this long for a paused plant "
              "(debugger, SIGSTOP) before taking its safe state.")
@click.option("--state-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="The ECU's DTC memory folder (default: the results folder, dtc.json).")
@rt_options(DEFAULT_PRIORITY, "SCHED_FIFO priority of the ECU; the plant runs one below, "
            "the embedded bus two below", min_priority=3)
@click.option("--inproc", is_flag=True, help="Plant and ECU in this one process on a python-can "
              "virtual bus, lock-step (same trace as two processes, no start-up cost).")
@click.option("--log", "logs", multiple=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Also log the bus to this file (repeatable); format from the extension: "
              ".blf .asc .log .trc .csv (text ones also .gz), .mf4 with the [mf4] extra.")
@click.option("--hold", is_flag=True, help="Keep the rig up after the scenario: the verdict "
              "is taken at its end, then the ECU, the plant (in real time, no more trace "
              "rows) and the bus stay up for a tester (lcacc diag, monitor, inject) until "
              "Ctrl-C.")
@click.option("--secoc", is_flag=True, help="Authenticated frames (AUTOSAR SecOC style, CAN FD): "
              "a key for this run (secoc.key, 0600, in the results folder while it runs); a "
              "forged or replayed frame is dropped and counted (docs/security.md).")
def run_command(scenario: str, bus_opts: BusOptions, controller: str, ecu_kind: str,
                clock: str | None,
                out_dir: Path | None, params_file: str | None, profile: str, solver: str | None,
                quiet: bool, panel: bool, no_report: bool, lockstep_timeout: float,
                state_dir: Path | None,
                rt_request, inproc: bool, logs: tuple[Path, ...], hold: bool,
                secoc: bool) -> None:
    """Run SCENARIO (a built-in name or a TOML file) with the ECU and plant as processes.

    Writes bus.blf, trace.csv and summary.json to the results folder (moved into place at the
    end: the previous results stay until then; --hold: the verdict is the scenario's end's,
    the results move when the hold ends). Bus logs are stamped at the run's start plus
    simulated time in lock-step (HIL_SYNC.SIM_TIME), in wall time in real time. Exit 0 passed,
    1 failed, 2 configuration error, 130/143 interrupted by SIGINT/SIGTERM (summary.json says
    how far it got).
    """
    from hil.rig.launcher import RunConfig, run, wants_embedded_bus
    from lcacc_ecu.rt import FIX_HINT

    if ecu_kind == "external":
        _check_external(click.get_current_context(), bus_opts, wants_embedded_bus(bus_opts))
        if secoc:
            raise click.UsageError("--secoc makes a key for this run's nodes; a device under "
                                   "test cannot be given it (no key provisioning over the bus): "
                                   "drop --secoc")
    clock = clock or ("realtime" if ecu_kind == "external" else "lockstep")
    check_rt_clock(rt_request, clock)
    if hold and inproc:
        raise click.UsageError("--hold keeps the ECU and plant processes up for a tester; "
                               "--inproc has none: drop one of them")
    if panel and inproc:
        raise click.UsageError("--panel watches the run's bus; --inproc has no bus a browser's "
                               "server can join: drop one of them")
    sc = _load(scenario)
    _params(params_file, profile)
    out = out_dir or Path("out") / f"{sc.name}-{controller if ecu_kind == 'ours' else ecu_kind}"
    cfg = RunConfig(sc, scenario, controller, clock, bus_opts, out, params_file, solver,
                    progress=not quiet, lockstep_timeout_s=lockstep_timeout, rt=rt_request,
                    state_dir=state_dir, logs=logs, profile=profile, hold=hold, ecu=ecu_kind,
                    report=not no_report, panel=panel, secoc=secoc)
    if inproc:
        from hil.rig.inproc import run_inproc

        result = run_inproc(cfg, stop_on_signals())
    else:
        result = run(cfg)
    s = result.summary
    if result.error:
        click.echo(f"error: {result.error}", err=True)
    refused = {n: r["fallback_reason"] for n, r in (s.get("rt") or {}).items()
               if r and r.get("fallback_reason")}
    if refused:  # the nodes said so in their logs; the user hears it once, here
        click.echo("warning: --rt not fully applied (" + "; ".join(
            f"{n}: {why}" for n, why in refused.items()) + f"): {FIX_HINT}", err=True)
    if s.get("interrupted"):
        click.echo(f"{s['scenario']} [{controller}, {profile}, {clock}]: interrupted by "
                   f"{s['interrupted']} "
                   f"after {s['sim_time_s']:.1f} s simulated: partial results "
                   f"(completed: false) -> {_written(out / 'summary.json')}", err=True)
        sys.exit(result.exit_code)
    from hil.judge.verdict import check_line

    for check in s["checks"]:
        click.echo(f"  {check_line(check)}")
    ident = (s.get("device") or {}).get("identification")
    if ident is not None:
        said = ", ".join(f"{k} {ident[k]}" for k in ("vin", "software_version", "serial")
                         if ident.get(k)) or "nothing over UDS"
        click.echo(f"  device: {said}")
    who = controller if ecu_kind == "ours" else "external ECU"
    if s.get("report"):
        click.echo(f"  report: {out / s['report']}")
    elif s.get("report_error"):
        click.echo(f"warning: report.html not written: {s['report_error']}", err=True)
    click.echo(f"{s['scenario']} [{who}, {profile}, {clock}]: {s['sim_time_s']:.1f} s "
               f"simulated in "
               f"{s['wall_time_s']:.1f} s ({s['realtime_factor']}x real time), "
               f"{'PASSED' if s['passed'] else 'FAILED'} -> {_written(out / 'summary.json')}")
    if s.get("hold"):
        h = s["hold"]
        click.echo(f"held {h['held_s']:.1f} s after the scenario, ended by {h['ended_by']}"
                   + (f"; {h['error'].splitlines()[0]}" if h["error"] else ""))
    sys.exit(result.exit_code)


def _written(path: Path) -> str:
    """The file the verdict is in, or that there is none (a full disk): never a path to a
    summary that was not written (the results were published without it)."""
    return str(path) if path.exists() else f"{path} NOT WRITTEN"


#: Options that configure our ECU: meaningless with --ecu external, refused when given.
OUR_ECU_OPTIONS = ("controller", "solver", "state_dir", "inproc", "hold",
                   "lockstep_timeout")


def _check_external(ctx: click.Context, bus_opts: BusOptions, embedded: bool) -> None:
    """--ecu external needs a bus the device reaches and none of our ECU's options."""
    from click.core import ParameterSource

    given = [p for p in ctx.command.params if p.name in OUR_ECU_OPTIONS
             and ctx.get_parameter_source(p.name) is not ParameterSource.DEFAULT]
    if given:
        names = ", ".join(p.opts[0] for p in given)
        raise click.UsageError(f"{names}: configure our ECU, and --ecu external starts none "
                               "(the device under test runs as it was built)")
    if embedded:
        raise click.UsageError("--ecu external needs a bus the device is on: -i socketcan -c "
                               "vcan0 or an adapter, or `lcacc bus --url-dir DIR` and "
                               "-i remote --channel-file DIR/bus.url for both (the run's own "
                               "embedded bus has no way in for another device)")


@main.command("sweep")
@click.argument("spec", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              required=True, help="Results folder (results.parquet/.csv, report.md, ...).")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="LocalCluster worker processes (default: CPU count).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Join this Dask cluster (tcp://HOST:PORT) instead of starting one.")
@click.option("--resume", is_flag=True, help="Skip the runs whose rows are already in --out.")
@click.option("--dashboard", default=None, metavar="ADDRESS",
              help="LocalCluster: serve Dask's dashboard here (e.g. 127.0.0.1:8787).")
@click.option("--quiet", "-q", is_flag=True, help="No progress, only the verdict.")
def sweep_command(spec: Path, out_dir: Path, workers: int | None, scheduler: str | None,
                  resume: bool, dashboard: str | None, quiet: bool) -> None:
    """Run every variant of the sweep SPEC (TOML, docs/sweeps.md) on Dask, in-process runs.

    Exit 0 all runs passed, 1 any failed or errored, 2 bad spec or engine error.
    """
    from hil.sweep.engine import EngineError, SweepOptions, run_sweep
    from hil.sweep.spec import SpecError, load_spec
    from lcacc_ecu.entry import interrupt_as_exception

    interrupt_as_exception()  # Ctrl-C: the except below keeps the finished rows and says so

    if scheduler and (workers or dashboard):
        raise click.UsageError("--workers/--dashboard start a LocalCluster; with --scheduler the "
                               "cluster's own workers (and dashboard) serve the sweep")
    try:
        sweep_spec = load_spec(spec)
        opts = SweepOptions(out_dir, workers, scheduler, resume, dashboard, progress=not quiet)
        result = run_sweep(sweep_spec, opts, lambda text: click.echo(text, err=True))
    except (SpecError, EngineError) as exc:
        raise ConfigError(str(exc)) from exc
    except KeyboardInterrupt:
        click.echo(f"sweep: interrupted; the finished runs are kept in {out_dir / 'rows'} "
                   "(--resume goes on with the rest)", err=True)
        sys.exit(130)
    s = result.stats
    click.echo(f"sweep: {s['runs']} runs ({s['variants']} variants): {s['passed']} passed, "
               f"{s['failed']} failed, {s['errors']} errors in {s['wall_s']:.1f} s "
               f"-> {out_dir / 'report.md'}")
    sys.exit(result.exit_code)


@main.command("plant")
@click.argument("scenario")
@bus_options
@click.option("--clock", type=click.Choice(CLOCKS), default="realtime", show_default=True)
@click.option("--trace", "trace_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Write the per-cycle trace CSV here.")
@click.option("--result", "result_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Write the plant's statistics here as JSON.")
@click.option("--watchdog", "--step-timeout", "watchdog", type=FiniteFloatRange(min=0.01),
              default=None, help="Plant watchdog: no ECU command for this many seconds -> "
              "throttle released, ECU brake faded out (lock-step: the wait per step). "
              "Default: the scenario's watchdog_s (0.3 s).")
@params_option("TOML file overriding ECU parameters (the ECU's --params file: the driver "
               "completes a lane change by its modes.lane_done_offset_m).")
@profile_option("product")
@click.option("--rear-traffic", type=click.Choice(("reactive", "scripted")), default=None,
              help="Vehicles behind the host: reactive (IDM, brake for H) or scripted (keep "
              "their scripted speeds, the paper's Ro/Rd). Default: as the scenario file says.")
@click.option("--hold", is_flag=True, help="After the scenario, keep the bus and the world "
              "going in real time (no more trace rows) until stopped: a tester's session "
              "outlives the scenario.")
@rt_options(DEFAULT_PRIORITY - 1, "SCHED_FIFO priority of the plant, one below the ECU's")
def plant_command(scenario: str, bus_opts: BusOptions, clock: str, trace_path: Path | None,
                  result_path: Path | None, watchdog: float | None,
                  params_file: str | None, profile: str, rear_traffic: str | None,
                  hold: bool, rt_request) -> None:
    """Run the plant simulator for SCENARIO on a bus (time master in lock-step).

    In real time the plant starts stepping once the ECU's first ECU_STATUS is on the bus."""
    from hil.rig.plant_node import EcuMissing, PlantNode
    from hil.scenario.schema import with_rear_traffic
    from lcacc_ecu import rt
    from lcacc_ecu.can.contract import PLANT_CONSUMED

    check_rt_clock(rt_request, clock)
    sc = _load(scenario)
    if rear_traffic is not None:
        sc = with_rear_traffic(sc, rear_traffic)
    params = _params(params_file, profile)
    if abs(params.timing.T - sc.step_s) > 1e-9:
        raise ConfigError(f"the ECU's timing.T = {params.timing.T:g} s must equal the "
                          f"scenario's step_s = {sc.step_s:g} s ({sc.source})")
    for path, what in ((trace_path, "--trace"), (result_path, "--result")):
        if path is not None:
            check_writable(path, what)
    secoc = secoc_from_env()
    bus = open_cli_bus(bus_opts, consumed=PLANT_CONSUMED, secoc=secoc)
    stop = stop_on_signals()
    rt_state = rt.apply(rt_request, lambda text: click.echo(text, err=True), "plant")
    try:
        node = PlantNode(bus, sc, params, clock=clock, watchdog_s=watchdog,
                         trace_path=trace_path, result_path=result_path, rt=rt_state,
                         hold=hold, secoc=secoc)
    except OSError as exc:
        bus.shutdown()
        raise ConfigError(f"--trace {trace_path}: {disk_error_text(exc)}") from exc
    code = 0
    try:
        if rt_request.rt:
            rt_state.gc.start()  # start-up done: freeze the heap, collect only in slack
        code = node.run(stop)
    except EcuMissing as exc:
        click.echo(f"plant: {exc}", err=True)
        code = 5
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
            click.echo(f"plant: bus failure: {type(exc).__name__}: {exc}", err=True)
            code = 3
        else:  # the trace keeps every complete row (hil.rig.trace_writer)
            click.echo("plant: disk full writing the trace: stopped", err=True)
            code = 6
    except Exception as exc:  # bus gone: report, keep what we have
        click.echo(f"plant: bus failure: {type(exc).__name__}: {exc}", err=True)
        code = 3
    finally:
        try:
            node.close(result_path)
        except OSError as exc:
            click.echo(f"plant: cannot write its results: {disk_error_text(exc)}", err=True)
            code = code or 6
        bus.shutdown()
    sys.exit(code)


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


@main.command("inject", help=INJECT_HELP)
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
    from hil.rig.injector import InjectError, fault_frames, flood_plan, inject_frames, send_flood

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
    bus = _open(bus_opts)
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


@main.command("monitor")
@bus_options
@click.option("--duration", type=FiniteFloatRange(min=0.1), default=None,
              help="Stop after this many seconds (default: until Ctrl-C).")
@click.option("--interval", type=FiniteFloatRange(min=0.1), default=1.0, show_default=True,
              help="Seconds between table refreshes.")
def monitor_command(bus_opts: BusOptions, duration: float | None, interval: float) -> None:
    """Decode the live bus with the DBC: per-ID rate, age and latest values."""
    from hil.rig.monitor import monitor

    bus = _open(bus_opts)
    try:
        monitor(bus, stop_on_signals(), duration, interval, click.echo,
                clear=sys.stdout.isatty())
    finally:
        bus.shutdown()


@main.command("panel")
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
    from hil.rig.panel.server import Panel

    params = _params(params_file, profile)
    bus = _open(bus_opts)
    panel = Panel(bus, "lcacc panel", params, open_uds_bus=lambda: _open(bus_opts), port=port)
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


@main.command("compare")
@click.argument("scenario")
@bus_options
@click.option("--clock", type=click.Choice(CLOCKS), default="lockstep", show_default=True,
              help="Clock of both runs (see `lcacc run`).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Results folder (default: out/compare-SCENARIO).")
@params_option("TOML file overriding ECU parameters (both runs).")
@profile_option("paper")
@solver_option
@click.option("--quiet", "-q", is_flag=True, help="No progress line, only the claim table.")
@click.option("--rear-traffic", type=click.Choice(("reactive", "scripted")), default=None,
              help="Vehicles behind the host in both runs. Default: the scenario's [compare] "
              "rear_traffic (s1, s2: scripted, as the paper's Ro/Rd keep their speeds).")
def compare_command(scenario: str, bus_opts: BusOptions, clock: str, out_dir: Path | None,
                    params_file: str | None, profile: str, solver: str | None, quiet: bool,
                    rear_traffic: str | None) -> None:
    """Run SCENARIO with LCACC and with conventional ACC and judge the paper's claims.

    Writes DIR/lcacc and DIR/acc (as `lcacc run`), DIR/comparison.json, DIR/report.md and
    PNG figures. Exit 0 when both runs completed (whatever the claims say), 1 when a run
    failed.
    """
    import shlex

    from hil.analysis.report import claims_table
    from hil.rig.compare import CompareConfig, compare

    sc = _load(scenario)
    _params(params_file, profile)
    out = out_dir or Path("out") / f"compare-{sc.name}"
    command = shlex.join(["lcacc", *sys.argv[1:]])
    cfg = CompareConfig(sc, scenario, out, bus_opts, clock, params_file, solver,
                        progress=not quiet, command=command, profile=profile,
                        rear_traffic=rear_traffic or sc.compare_rear_traffic)
    result = compare(cfg)
    for name, error in result.errors.items():
        if error:
            click.echo(f"error ({name}): {error}", err=True)
    click.echo(claims_table(result.comparison["claims"]))
    click.echo(f"{sc.name}: comparison -> {out / 'report.md'}")
    sys.exit(result.exit_code)


@main.command("replay")
@click.argument("log", type=click.Path(path_type=Path))
@click.option("--controller", type=click.Choice(["lcacc", "acc"]), default=None,
              help="The recorded ECU's controller (default: the parameters' own, LCACC).")
@params_option("TOML file of the recorded ECU's parameters.")
@profile_option("product")
@solver_option
@click.option("--tolerance", type=FiniteFloatRange(min=0.0), default=0.0, show_default=True,
              help="Largest |recorded - replayed| of a signal (physical units) that counts as "
              "identical.")
@click.option("--json", "as_json", is_flag=True, help="Print the diff as one JSON object.")
def replay_command(log: Path, controller: str | None, params_file: str | None,
                   profile: str, solver: str | None, tolerance: float, as_json: bool) -> None:
    """Replay LOG's ECU inputs through a fresh ECU and diff its ECU_CMD/ECU_STATUS.

    LOG: a bus log of `lcacc run` (any --log format) or of a foreign peer. Exit 0 identical
    (within --tolerance), 1 divergent, 2 unusable log.
    """
    import json

    from hil.rig.replay import ReplayError, replay_log
    from lcacc_ecu.cli_options import load_ecu_params

    params = load_ecu_params(params_file, controller, solver, profile)
    secoc = secoc_from_env()
    try:
        result = replay_log(log, params, tolerance, secoc.key if secoc else None)
    except ReplayError as exc:
        raise ConfigError(f"cannot replay {exc}") from exc
    if as_json:
        click.echo(json.dumps(result, indent=1))
    else:
        click.echo(f"{log}: {result['cycles']} cycles "
                   f"({'lock-step' if result['lockstep'] else 'real time'}), "
                   f"{result['commands_identical']}/{result['commands_compared']} commands "
                   f"identical, {result['commands_missing']} missing")
        for sig, d in result["max_abs_diff"].items():
            if d:
                click.echo(f"  max |diff| {sig}: {d:g}")
        first = result["first_divergence"]
        if first:
            click.echo(f"  first divergence at t = {first['t_s']} s: {first['signal']} recorded "
                       f"{first['recorded']}, replayed {first['replayed']}")
    sys.exit(0 if result["identical"] else 1)


@main.command("send")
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

    from hil.rig.cansend import FrameSyntaxError, parse_frame

    try:
        msg = parse_frame(frame)
    except FrameSyntaxError as exc:
        raise click.BadParameter(str(exc), param_hint="FRAME") from exc
    bus = _open(bus_opts)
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


@main.command("calibrate")
@click.argument("log", type=click.Path(path_type=Path))
@click.option("--out", "out_path", type=click.Path(dir_okay=False, path_type=Path),
              required=True, help="Parameter file to write ([vehicle] section; lcacc ecu "
              "--params and lcacc run --params read it).")
@params_option("TOML file of the ECU's parameters the drive was recorded with (the start "
               "of the fit and the values kept).")
@click.option("--json", "as_json", is_flag=True, help="Print the fit as one JSON object.")
def calibrate_command(log: Path, out_path: Path, params_file: str | None, as_json: bool) -> None:
    """Fit the ECU's inverse longitudinal model (torque curve scale, engine drag, brake gain,
    rolling resistance, throttle progression) to the drive recorded in LOG (ECU_CMD +
    HOST_STATE) by least squares, with a 95 % interval per parameter. A parameter the drive
    cannot identify keeps its nominal value, with a warning naming the manoeuvre that would.

    Exit 0 fitted, 2 unusable log or nothing identifiable (no file written then).
    """
    import json

    from hil.rig.calibrate import CalibrationError, calibrate_log, params_toml, unidentified_text

    params = _params(params_file)
    check_writable(out_path, "--out")
    try:
        result = calibrate_log(log, params)
    except CalibrationError as exc:
        raise ConfigError(f"cannot calibrate from {exc}") from exc
    for line in unidentified_text(result):
        click.echo(f"warning: {line}", err=True)
    if not result["identified"]:
        raise ConfigError(f"cannot calibrate from {log}: the drive identifies no parameter "
                          f"(see the warnings above); {out_path} not written")
    out_path.write_text(params_toml(result.pop("vehicle"), log.name, result))
    if as_json:
        click.echo(json.dumps(result, indent=1))
        return
    click.echo(f"{log}: {result['samples']} steps; rms acceleration error "
               f"{result['rms_error_before_mps2']} -> {result['rms_error_after_mps2']} m/s^2 "
               f"-> {out_path}")
    click.echo(f"  {'parameter':<22} {'nominal':>10} {'estimate':>10}  {'95 % interval':<22} "
               "written")
    for name, p in result["parameters"].items():
        lo, hi = p["ci95"]
        how = "fitted" if p["identified"] else "nominal kept (not identifiable)"
        click.echo(f"  {name:<22} {p['nominal']:>10.4g} {p['estimate']:>10.4g}  "
                   f"{f'{lo:.4g} .. {hi:.4g}':<22} {p['written']:.4g} {how}")


@main.command("bus")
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

    from hil.rig.bus_log import BusLog, LogFormatError, log_format
    from hil.rig.bus_server import EmbeddedBus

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
