#!/usr/bin/env python3
"""The `lcacc calibrate` demonstration: on a car that is not the ECU's calibration, does the
calibrated ECU track its a_des better than the default one?

    python tools/calibrate_demo.py [--out DIR]

Runs (lock-step, embedded bus): the nominal `cruise` with the default ECU (the floor), the
deviated copy tests/data/calibrate/cruise_deviated.toml (25 % heavier, 20 % less torque, 30 %
weaker brakes) with the default ECU, calibrates from that run's bus log, and runs the deviated
car again with the calibrated parameters. Prints, per run, the RMS of a_host - a_des and of
a_host - the ECU's lag model of a_des (what the MPC expects the car to do), while engaged.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEVIATED = ROOT / "tests" / "data" / "calibrate" / "cruise_deviated.toml"
T, T_G = 0.05, 0.45  # the ECU's step and powertrain.T_g (defaults)


def lcacc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil", *args], capture_output=True, text=True,
                          check=False, timeout=900)


def tracking(trace: Path) -> tuple[float, float]:
    """RMS (m/s^2) of a_host - a_des and a_host - lag model of a_des, engaged cycles."""
    rows = list(csv.DictReader(trace.open()))
    lag = 1.0 - math.exp(-T / T_G)
    a_model = float(rows[0]["a_host_mps2"])
    to_des, to_model = [], []
    for r in rows:
        a = float(r["a_host_mps2"])
        if r["mode"] in ("CC", "ACC", "LCACC"):
            to_des.append(a - float(r["a_des_mps2"]))
            to_model.append(a - a_model)
        a_model += lag * (float(r["a_des_mps2"]) - a_model)

    def rms(x: list[float]) -> float:
        return math.sqrt(sum(v * v for v in x) / len(x))

    return rms(to_des), rms(to_model)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="keep the runs here")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        runs = {"nominal car, default ECU": ("cruise", None, out / "nominal"),
                "deviated car, default ECU": (str(DEVIATED), None, out / "default")}
        for scenario, params, folder in runs.values():
            lcacc("run", scenario, "--quiet", "--out", str(folder),
                  *(["--params", str(params)] if params else []))
        vehicle = out / "vehicle.toml"
        fit = lcacc("calibrate", str(out / "default" / "bus.blf"), "--out", str(vehicle),
                    "--json")
        if fit.returncode != 0:
            print(fit.stderr, file=sys.stderr)
            return 1
        result = json.loads(fit.stdout)
        for name, p in result["parameters"].items():
            lo, hi = p["ci95"]
            how = "fitted" if p["identified"] else "nominal kept (not identifiable)"
            print(f"fit: {name} {p['estimate']:.4g} (95 % {lo:.4g} .. {hi:.4g}) -> "
                  f"{p['written']:.4g} {how}")
        runs["deviated car, calibrated ECU"] = (str(DEVIATED), vehicle, out / "calibrated")
        lcacc("run", str(DEVIATED), "--quiet", "--out", str(out / "calibrated"),
              "--params", str(vehicle))
        print("| run | rms a_host - a_des | rms a_host - lag model | passed |")
        print("| --- | --- | --- | --- |")
        for name, (_, _, folder) in runs.items():
            des, model = tracking(folder / "trace.csv")
            passed = json.loads((folder / "summary.json").read_text())["passed"]
            print(f"| {name} | {des:.3f} m/s^2 | {model:.3f} m/s^2 | {passed} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
