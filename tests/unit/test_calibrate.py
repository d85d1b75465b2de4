"""`lcacc calibrate`: the least-squares fit recovers a known car with intervals that hold it,
keeps what a drive cannot identify (the nominal car's own log), and writes a file the ECU
accepts."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.logs.calibrate import (
    FITTED,
    CalibrationError,
    Samples,
    calibrate,
    calibrate_log,
    hac_covariance,
    params_toml,
    predicted,
    samples_from_log,
    unidentified_text,
    vehicle_with,
)
from lcacc_ecu.config import load_params
from lcacc_ecu.core.params import Params, Vehicle

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden"


def drag_model(base: Params) -> Vehicle:
    """The model the fit shapes: the drag model in every gear (first gear's creep line is
    measured, not fitted)."""
    return dataclasses.replace(base.vehicle, creep_line=False)


def synthetic_drive(truth, n: int = 600, seed: int = 1, coast: bool = True) -> Samples:
    """Random throttle/brake steps on a car that is exactly ``truth`` behind the ECU's lag
    model, with 0.02 m/s^2 of measurement noise; ``coast`` False: never both released."""
    rng = np.random.default_rng(seed)
    lag = 1.0 - math.exp(-0.05 / Params().powertrain.T_g)
    throttle = np.where(rng.random(n) < 0.6, rng.uniform(0, 90, n), 0.0)
    brake = np.where(throttle == 0, rng.uniform(0 if coast else 2e5, 3e6, n), 0.0)
    speed = rng.uniform(5, 35, n)
    gear = np.clip(np.round(speed / 6), 1, 6)
    rpm = np.full(n, -1.0)  # from speed and gear
    accel = rng.uniform(-2, 1.5, n)
    s = Samples(throttle, brake, speed, gear, rpm, accel, np.zeros(n))
    nxt = predicted(truth, s, lag) + rng.normal(0, 0.02, n)
    return dataclasses.replace(s, accel_next_mps2=nxt)


def test_the_fit_recovers_a_deviated_car():
    base = Params()
    truth = vehicle_with(drag_model(base), np.array([0.75, 35.0, 1.1e-3, 0.016, 1.2]))
    result = calibrate(synthetic_drive(truth), base)
    fit = result["fitted"]
    assert fit["torque_scale"] == pytest.approx(0.75, rel=0.03)
    assert fit["engine_drag_torque_nm"] == pytest.approx(35.0, rel=0.1)
    assert fit["brake_gain_n_per_pa"] == pytest.approx(1.1e-3, rel=0.03)
    assert fit["f_roll"] == pytest.approx(0.016, abs=0.003)
    assert fit["throttle_exponent"] == pytest.approx(1.2, rel=0.05)
    assert result["rms_error_after_mps2"] < 0.025 < result["rms_error_before_mps2"]
    assert result["identified"] == list(FITTED)
    truth_values = dict(zip(FITTED, [0.75, 35.0, 1.1e-3, 0.016, 1.2], strict=True))
    for name, p in result["parameters"].items():  # each 95 % interval holds the truth
        lo, hi = p["ci95"]
        assert lo <= truth_values[name] <= hi, (name, p)


def test_a_drive_without_braking_keeps_the_brake_gain():
    """No step brakes: the brake gain has no effect on any step, so its interval is the whole
    allowed range, it keeps its nominal value, and the warning asks for braking."""
    base = Params()
    truth = vehicle_with(drag_model(base), np.array([0.75, 35.0, 1.1e-3, 0.016, 1.2]))
    lag = 1.0 - math.exp(-0.05 / base.powertrain.T_g)
    drive = dataclasses.replace(synthetic_drive(truth), brake_pa=np.zeros(600))
    drive = dataclasses.replace(drive, accel_next_mps2=predicted(truth, drive, lag))
    result = calibrate(drive, base)
    brake = result["parameters"]["brake_gain_n_per_pa"]
    assert not brake["identified"] and brake["written"] == base.vehicle.brake_gain_n_per_pa
    assert brake["evidence_steps"] == 0 and "brake" in brake["manoeuvre"]
    assert brake["ci95"] == [1e-4, 1e-2]  # the fit's bounds: the drive says nothing
    assert result["identified"] == [n for n in FITTED if n != "brake_gain_n_per_pa"]
    assert any(line.startswith("brake_gain_n_per_pa: not identifiable")
               for line in unidentified_text(result))


def test_the_nominal_cars_own_log_changes_nothing_it_cannot_identify():
    """The s1 reference drive: 22 m/s cruise and one lane change. Before, the fit moved the
    torque curve by +37 % and the drag torque by +112 % with no warning. Now those, and the
    rolling resistance, are not identifiable and keep the nominal; what is fitted holds the
    plant's own car in its interval: the brake gain (plant 1.55e-3 N/Pa) and the throttle
    progression (the plant's throttle-flow map is an exponent of 0.77-1.08 over the 15-25 deg
    the drive used, hil/plant/powertrain.py, against the ECU's nominal 1.5)."""
    result = calibrate(samples_from_log(GOLDEN / "s1.bus.log.gz"), Params())
    params = result["parameters"]
    for name in ("torque_scale", "engine_drag_torque_nm", "f_roll"):
        p = params[name]
        assert not p["identified"] and p["written"] == p["nominal"], name
        assert p["ci95"][0] <= p["nominal"] <= p["ci95"][1], name  # no sign of a change
    lo, hi = params["brake_gain_n_per_pa"]["ci95"]
    assert lo <= 1.55e-3 <= hi
    lo, hi = params["throttle_exponent"]["ci95"]
    assert lo <= 1.08 and hi >= 0.77
    assert result["rms_error_after_mps2"] < result["rms_error_before_mps2"]


def test_the_interval_widens_with_correlated_residuals():
    """Newey-West on the mean of a series: white noise gives the textbook variance
    sigma^2 / n, AR(1) noise with rho 0.9 about (1 + rho) / (1 - rho) = 19 times that (the
    textbook formula would say 1x: why a drive's naive intervals were far too narrow)."""
    rng = np.random.default_rng(3)
    n = 4000
    ones = np.ones((n, 1))
    white = rng.normal(0.0, 1.0, n)
    var_white = float(hac_covariance(ones, white, np.ones(n))[0, 0])
    assert var_white == pytest.approx(1.0 / n, rel=0.15)
    ar = np.empty(n)
    ar[0] = 0.0
    for k in range(1, n):
        ar[k] = 0.9 * ar[k - 1] + rng.normal(0.0, math.sqrt(1 - 0.81))  # unit variance
    var_ar = float(hac_covariance(ones, ar, np.ones(n))[0, 0])
    assert 10.0 / n < var_ar < 28.0 / n


def test_cli_writes_a_params_file_the_ecu_accepts(tmp_path):
    out = tmp_path / "vehicle.toml"
    proc = subprocess.run([sys.executable, "-m", "hil", "calibrate",
                           str(GOLDEN / "s1.bus.log.gz"), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "rms acceleration error" in proc.stdout
    assert "nominal kept (not identifiable)" in proc.stdout
    assert "warning: torque_scale: not identifiable from this drive" in proc.stderr
    assert "accelerate at more than half throttle" in proc.stderr
    params = load_params(out)
    assert params.vehicle != Params().vehicle
    assert params.vehicle.engine_max_torque_nm == Params().vehicle.engine_max_torque_nm
    assert params.timing == Params().timing  # only [vehicle] is written
    assert "# nominal kept (not identifiable from the drive): torque_scale" in out.read_text()


def test_cli_refuses_a_drive_that_identifies_nothing(tmp_path):
    """A log of 20 s at one speed, one gear and one throttle angle (every step the same
    equation): exit 2, the manoeuvres named, no file written."""
    import can

    from lcacc_ecu.can.codec import Encoder
    from lcacc_ecu.can.contract import Contract
    from lcacc_ecu.core.types import HostState

    contract, enc = Contract(), Encoder()
    log = tmp_path / "cruise.asc"
    rng = np.random.default_rng(4)
    with can.ASCWriter(str(log)) as writer:
        for k in range(400):
            host = contract.encode_host(HostState(True, 0.0, 22.0, float(rng.normal(0, 0.02)),
                                                  2100.0, 5))
            cmd = enc.encode("ECU_CMD", {"THROTTLE_ANGLE": 20.0, "BRAKE_PRESSURE": 0.0,
                                         "A_DES": 0.0, "STEP": k})
            for i, frame in enumerate((host, cmd)):
                frame.timestamp = 0.05 * k + 0.001 * i
                writer.on_message_received(frame)
    out = tmp_path / "vehicle.toml"
    proc = subprocess.run([sys.executable, "-m", "hil", "calibrate", str(log), "--out",
                           str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "identifies no parameter" in proc.stderr and "brake at several pressures" in proc.stderr
    assert not out.exists()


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
