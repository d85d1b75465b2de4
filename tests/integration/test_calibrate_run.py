"""`lcacc calibrate` on a real run of a car that is not the ECU's: the plant's deviated car
(tests/data/calibrate/cruise_deviated.toml), ECU and plant as separate processes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lcacc_ecu.core.params import Params

DEVIATED = Path(__file__).resolve().parents[1] / "data" / "calibrate" / "cruise_deviated.toml"
#: the deviated car in the ECU's model terms: 0.8 x the plant's full-load torque (0.92 of the
#: ECU's curve at 2500 rpm, hil/plant/powertrain.py), 0.7 x its brake gain (1.55e-3 N/Pa),
#: both over 1.25 x its 1650 kg against the ECU's 1600 kg
TORQUE_SCALE = 0.8 * 230.0 / 250.0 / (1.25 * 1650.0 / 1600.0)
BRAKE_GAIN = 0.7 * 1.55e-3 / (1.25 * 1650.0 / 1600.0)


def test_calibration_finds_the_weaker_engine_and_brakes_and_keeps_the_rest(tmp_path):
    run = subprocess.run([sys.executable, "-m", "hil", "run", str(DEVIATED), "--quiet",
                          "--out", str(tmp_path / "run")], capture_output=True, text=True,
                         timeout=300)
    assert (tmp_path / "run" / "bus.blf").is_file(), run.stderr
    fit = subprocess.run([sys.executable, "-m", "hil", "calibrate",
                          str(tmp_path / "run" / "bus.blf"), "--out", str(tmp_path / "v.toml"),
                          "--json"], capture_output=True, text=True, timeout=120)
    assert fit.returncode == 0, fit.stderr
    result = json.loads(fit.stdout)
    params = result["parameters"]
    nominal = Params().vehicle
    for name, truth in (("torque_scale", TORQUE_SCALE), ("brake_gain_n_per_pa", BRAKE_GAIN)):
        p = params[name]
        assert p["identified"], (name, p)
        assert p["ci95"][1] < p["nominal"], (name, p)  # a deviation, told with confidence
        assert p["written"] == pytest.approx(truth, rel=0.15), (name, p)
    for name in ("engine_drag_torque_nm", "f_roll"):  # ~10 coasting steps, all above 19 m/s
        p = params[name]
        assert not p["identified"] and p["written"] == p["nominal"], (name, p)
        assert f"warning: {name}: not identifiable" in fit.stderr
    assert result["fitted"]["f_roll"] == nominal.f_roll
    assert result["rms_error_after_mps2"] < result["rms_error_before_mps2"]
