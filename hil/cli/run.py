"""`lcacc run`: one scenario with the ECU and the plant (processes, or --inproc)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from hil.cli.common import load_scenario_or_exit
from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.cli import CLOCKS
from lcacc_ecu.cli_options import (
    FiniteFloatRange,
    bus_options,
    check_rt_clock,
    load_ecu_params,
    params_option,
    profile_option,
    rt_options,
    solver_option,
)
from lcacc_ecu.process import stop_on_signals
from lcacc_ecu.rt import DEFAULT_PRIORITY


@click.command("run")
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
    sc = load_scenario_or_exit(scenario)
    load_ecu_params(params_file, None, None, profile)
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
    if report := s.get("report"):
        click.echo(f"  report: {out / report}")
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
