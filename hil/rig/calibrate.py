"""`lcacc calibrate`: fit the ECU's inverse longitudinal model to a recorded drive.

From a bus log: each ECU_CMD (throttle, brake) with the HOST_STATE before it (speed, gear,
engine speed, acceleration) and the acceleration measured in the next HOST_STATE. The ECU
assumes the car realises an acceleration through the lag a' = (f(u, x) - a) / T_g
(``powertrain.T_g``), f being its calibration forward (:func:`lcacc_ecu.core.inverse.
forward_accel`). Per step that is

    a_next = a + lag * (f(theta; u, x) - a),   lag = 1 - exp(-T / T_g)

and scipy's least squares (soft-L1 loss: gear shifts and the brake's dead time are outliers,
not signal) fits theta = (scale of the full-load torque curve, engine drag torque, brake gain,
rolling-resistance coefficient, throttle progression exponent) with the vehicle's mass, ratios
and CdA kept: the forces are only known relative to the mass. Samples at standstill (< 1 m/s)
or across a gear change are left out. The result is a parameter file ``lcacc ecu --params``
reads (section ``vehicle``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from hil.rig.replay import ReplayError, read_log
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.core.inverse import forward_accel
from lcacc_ecu.core.params import Params, Vehicle

MIN_SPEED_MPS = 1.0
MIN_SAMPLES = 50
FITTED = ("torque_scale", "engine_drag_torque_nm", "brake_gain_n_per_pa", "f_roll",
          "throttle_exponent")


class CalibrationError(ValueError):
    """The log cannot be fitted (no drive in it, too few usable samples)."""


@dataclass(frozen=True)
class Samples:
    """Per usable step: command, state and the accelerations now and one step later."""

    throttle_deg: np.ndarray
    brake_pa: np.ndarray
    speed_mps: np.ndarray
    gear: np.ndarray
    engine_rpm: np.ndarray
    accel_mps2: np.ndarray
    accel_next_mps2: np.ndarray

    def __len__(self) -> int:
        return len(self.speed_mps)


def samples_from_log(path: Path) -> Samples:
    """Each ECU_CMD with the HOST_STATE before it and the next HOST_STATE's acceleration."""
    db = load_database()
    host, cmd = db.get_message_by_name("HOST_STATE"), db.get_message_by_name("ECU_CMD")
    rows: list[tuple[float, ...]] = []
    state: dict[str, float] | None = None
    pending: tuple[dict[str, float], dict[str, float]] | None = None
    for m in read_log(path):
        if m.is_extended_id or len(m.data) != 8:
            continue
        if m.arbitration_id == host.frame_id:
            new = host.decode(bytes(m.data), decode_choices=False)
            if pending is not None:
                s, c = pending
                speed = s["HOST_STATE_SPEED"]
                if s["GEAR"] == new["GEAR"] and speed >= MIN_SPEED_MPS:
                    rows.append((c["THROTTLE_ANGLE"], c["BRAKE_PRESSURE"], speed, s["GEAR"],
                                 s["ENGINE_SPEED"], s["HOST_STATE_ACCEL"],
                                 new["HOST_STATE_ACCEL"]))
            state, pending = new, None
        elif m.arbitration_id == cmd.frame_id and state is not None and pending is None:
            pending = (state, cmd.decode(bytes(m.data), decode_choices=False))
    if len(rows) < MIN_SAMPLES:
        raise CalibrationError(f"{path}: {len(rows)} usable steps (moving, no gear change), "
                               f"need {MIN_SAMPLES}: record a drive with ECU_CMD and HOST_STATE")
    cols = np.array(rows, dtype=float).T
    return Samples(*cols)


def vehicle_with(base: Vehicle, theta: np.ndarray) -> Vehicle:
    """``base`` with the fitted values ``theta`` (order of :data:`FITTED`)."""
    scale, drag, brake, f_roll, exponent = (float(x) for x in theta)
    return dataclasses.replace(
        base, engine_max_torque_nm=tuple(t * scale for t in base.engine_max_torque_nm),
        engine_drag_torque_nm=drag, brake_gain_n_per_pa=brake, f_roll=f_roll,
        throttle_exponent=exponent)


def predicted(v: Vehicle, s: Samples, lag: float) -> np.ndarray:
    """The next acceleration the lag model predicts from the calibration ``v``."""
    f = np.array([forward_accel(v, th, br, sp, int(g), rpm) for th, br, sp, g, rpm
                  in zip(s.throttle_deg, s.brake_pa, s.speed_mps, s.gear, s.engine_rpm,
                         strict=True)])
    return s.accel_mps2 + lag * (f - s.accel_mps2)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def calibrate(s: Samples, params: Params) -> dict[str, Any]:
    """Fit :data:`FITTED`; returns the fitted Vehicle and the fit errors before and after."""
    base = params.vehicle
    lag = 1.0 - math.exp(-params.timing.T / params.powertrain.T_g)
    x0 = np.array([1.0, base.engine_drag_torque_nm, base.brake_gain_n_per_pa, base.f_roll,
                   base.throttle_exponent])
    scales = np.array([1.0, 10.0, 1e-3, 0.01, 1.0])  # the solver works on order-one unknowns

    def residual(z: np.ndarray) -> np.ndarray:
        return predicted(vehicle_with(base, z * scales), s, lag) - s.accel_next_mps2

    bounds = ([0.2, 0.0, 0.1, 0.0, 0.3], [5.0, 20.0, 10.0, 5.0, 4.0])
    fit = least_squares(residual, x0 / scales, bounds=bounds,
                        loss="soft_l1", f_scale=0.1)
    fitted = vehicle_with(base, fit.x * scales)
    before = predicted(base, s, lag) - s.accel_next_mps2
    after = fit.fun
    return {
        "vehicle": fitted,
        "samples": len(s),
        "rms_error_before_mps2": round(rms(before), 4),
        "rms_error_after_mps2": round(rms(after), 4),
        "median_abs_error_after_mps2": round(float(np.median(np.abs(after))), 4),
        "fitted": {"torque_scale": round(float(fit.x[0]), 4),
                   "engine_drag_torque_nm": round(fitted.engine_drag_torque_nm, 3),
                   "brake_gain_n_per_pa": float(f"{fitted.brake_gain_n_per_pa:.5g}"),
                   "f_roll": round(fitted.f_roll, 5),
                   "throttle_exponent": round(fitted.throttle_exponent, 4)},
        "converged": bool(fit.success),
    }


def params_toml(v: Vehicle, source: str, result: dict[str, Any]) -> str:
    """The ``[vehicle]`` section of a parameter file with the fitted values."""
    torque = ", ".join(str(round(t)) for t in v.engine_max_torque_nm)  # whole N m: the type
    return (f"# lcacc calibrate {source}: {result['samples']} steps, rms acceleration error "
            f"{result['rms_error_before_mps2']} -> {result['rms_error_after_mps2']} m/s^2\n"
            "[vehicle]\n"
            f"engine_max_torque_nm = [{torque}]\n"
            f"engine_drag_torque_nm = {v.engine_drag_torque_nm:.6g}\n"
            f"brake_gain_n_per_pa = {v.brake_gain_n_per_pa:.6g}\n"
            f"f_roll = {v.f_roll:.6g}\n"
            f"throttle_exponent = {v.throttle_exponent:.6g}\n")


def calibrate_log(path: Path, params: Params) -> dict[str, Any]:
    """Read ``path`` and fit; raises :class:`CalibrationError` / ReplayError for a bad log."""
    try:
        samples = samples_from_log(path)
    except ReplayError as exc:
        raise CalibrationError(str(exc)) from exc
    return calibrate(samples, params)
