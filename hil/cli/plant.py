"""`lcacc plant`: the plant simulator as a process on a bus (the run starts it)."""

from __future__ import annotations

import errno
import sys
from pathlib import Path

import click

from hil.cli.common import load_scenario_or_exit
from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.cli import CLOCKS
from lcacc_ecu.cli_options import (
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
)
from lcacc_ecu.process import disk_error_text, stop_on_signals
from lcacc_ecu.rt import DEFAULT_PRIORITY


@click.command("plant")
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
    sc = load_scenario_or_exit(scenario)
    if rear_traffic is not None:
        sc = with_rear_traffic(sc, rear_traffic)
    params = load_ecu_params(params_file, None, None, profile)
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
        node = PlantNode(bus, sc, params.modes.lane_done_offset_m, clock=clock, watchdog_s=watchdog,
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
