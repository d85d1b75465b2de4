"""`lcacc calibrate`: the least-squares fit recovers a known car, and writes a file the ECU
accepts."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.rig.calibrate import (
    CalibrationError,
    Samples,
    calibrate,
    calibrate_log,
    params_toml,
    predicted,
    vehicle_with,
)
from lcacc_ecu.config import load_params
from lcacc_ecu.core.params import Params

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden"


def synthetic_drive(truth, n: int = 600, seed: int = 1) -> Samples:
    """Random throttle/brake steps on a car that is exactly ``truth`` behind the ECU's lag
    model, with 0.02 m/s^2 of measurement noise."""
    rng = np.random.default_rng(seed)
    lag = 1.0 - math.exp(-0.05 / Params().powertrain.T_g)
    throttle = np.where(rng.random(n) < 0.6, rng.uniform(0, 90, n), 0.0)
    brake = np.where(throttle == 0, rng.uniform(0, 3e6, n), 0.0)
    speed = rng.uniform(5, 35, n)
    gear = np.clip(np.round(speed / 6), 1, 6)
    rpm = np.full(n, -1.0)  # from speed and gear
    accel = rng.uniform(-2, 1.5, n)
    s = Samples(throttle, brake, speed, gear, rpm, accel, np.zeros(n))
    nxt = predicted(truth, s, lag) + rng.normal(0, 0.02, n)
    return dataclasses.replace(s, accel_next_mps2=nxt)


def test_the_fit_recovers_a_deviated_car():
    base = Params()
    truth = vehicle_with(base.vehicle, np.array([0.75, 35.0, 1.1e-3, 0.016, 1.2]))
    result = calibrate(synthetic_drive(truth), base)
    fit = result["fitted"]
    assert fit["torque_scale"] == pytest.approx(0.75, rel=0.03)
    assert fit["engine_drag_torque_nm"] == pytest.approx(35.0, rel=0.1)
    assert fit["brake_gain_n_per_pa"] == pytest.approx(1.1e-3, rel=0.03)
    assert fit["f_roll"] == pytest.approx(0.016, abs=0.003)
    assert fit["throttle_exponent"] == pytest.approx(1.2, rel=0.05)
    assert result["rms_error_after_mps2"] < 0.025 < result["rms_error_before_mps2"]
    assert result["converged"]


def test_cli_writes_a_params_file_the_ecu_accepts(tmp_path):
    out = tmp_path / "vehicle.toml"
    proc = subprocess.run([sys.executable, "-m", "hil", "calibrate",
                           str(GOLDEN / "s1.bus.log.gz"), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "rms acceleration error" in proc.stdout
    params = load_params(out)
    assert params.vehicle != Params().vehicle
    assert params.timing == Params().timing  # only [vehicle] is written


def test_unusable_logs(tmp_path):
    empty = tmp_path / "empty.log"
    empty.write_text("")
    with pytest.raises(CalibrationError, match="usable steps"):
        calibrate_log(empty, Params())
    with pytest.raises(CalibrationError, match="no such file"):
        calibrate_log(tmp_path / "missing.blf", Params())


def test_params_toml_round_trips(tmp_path):
    base = Params()
    v = vehicle_with(base.vehicle, np.array([0.9, 20.0, 1.4e-3, 0.011, 1.3]))
    path = tmp_path / "v.toml"
    path.write_text(params_toml(v, "x.blf", {"samples": 1, "rms_error_before_mps2": 0.1,
                                             "rms_error_after_mps2": 0.05}))
    got = load_params(path).vehicle
    assert got.engine_drag_torque_nm == pytest.approx(20.0)
    assert got.brake_gain_n_per_pa == pytest.approx(1.4e-3)
    assert got.throttle_exponent == pytest.approx(1.3)
    want = tuple(round(0.9 * t) for t in base.vehicle.engine_max_torque_nm)
    assert got.engine_max_torque_nm == want
