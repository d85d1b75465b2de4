"""`lcacc replay`: a bus log's ECU inputs through a fresh ECU, diffed."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from lcacc_ecu.cli_options import (
    ConfigError,
    FiniteFloatRange,
    params_option,
    profile_option,
    secoc_from_env,
    solver_option,
)


@click.command("replay")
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

    from hil.logs.replay import ReplayError, replay_log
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
