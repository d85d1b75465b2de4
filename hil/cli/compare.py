"""`lcacc compare`: LCACC against conventional ACC on a paper scenario."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from hil.cli.common import load_scenario_or_exit
from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.cli import CLOCKS
from lcacc_ecu.cli_options import (
    bus_options,
    load_ecu_params,
    params_option,
    profile_option,
    solver_option,
)


@click.command("compare")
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

    sc = load_scenario_or_exit(scenario)
    load_ecu_params(params_file, None, None, profile)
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
