"""`lcacc calibrate`: the inverse longitudinal model fitted to a recorded drive."""

from __future__ import annotations

from pathlib import Path

import click

from lcacc_ecu.cli_options import ConfigError, check_writable, load_ecu_params, params_option


@click.command("calibrate")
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

    from hil.logs.calibrate import CalibrationError, calibrate_log, params_toml, unidentified_text

    params = load_ecu_params(params_file, None, None)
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
