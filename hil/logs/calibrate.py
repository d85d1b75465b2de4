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
or across a gear change are left out. The fit's model is the drag model in every gear: first
gear's creep line (``vehicle.creep_line``) is a measured table (tools/coastdown.py), written
back as it was. The result is a parameter file ``lcacc ecu --params``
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

from hil.logs.replay import ReplayError, read_log
from lcacc_ecu.can.codec import signals_of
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
            new = signals_of(host, m.data, decode_choices=False)
            if pending is not None:
                s, c = pending
                speed = s["HOST_STATE_SPEED"]
                if s["GEAR"] == new["GEAR"] and speed >= MIN_SPEED_MPS:
                    rows.append((c["THROTTLE_ANGLE"], c["BRAKE_PRESSURE"], speed, s["GEAR"],
                                 s["ENGINE_SPEED"], s["HOST_STATE_ACCEL"],
                                 new["HOST_STATE_ACCEL"]))
            state, pending = new, None
        elif m.arbitration_id == cmd.frame_id and state is not None and pending is None:
            pending = (state, signals_of(cmd, m.data, decode_choices=False))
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


#: A parameter is identified when its 95 % interval lies within this fraction of its nominal
#: value on either side; a wider interval means the drive cannot tell it, and the nominal is
#: kept. 0.3: the spread of such values between cars of one class (f_roll 0.008-0.016,
#: drag torque 15-35 N m), so a narrower interval says more than the class does.
MAX_RELATIVE_HALF_WIDTH = 0.3
Z95 = 1.959964  # two-sided 95 % quantile of the normal distribution
COLLINEAR = 1e-9  # eigenvalue of the normalised J'WJ below which a direction is not seen
LOSS_SCALE = 0.1  # soft-L1 loss: residuals beyond 0.1 m/s^2 count linearly (outliers)
_SCALES = np.array([1.0, 10.0, 1e-3, 0.01, 1.0])  # the solver works on order-one unknowns
_LOWER = np.array([0.2, 0.0, 0.1, 0.0, 0.3])  # in scaled units
_UPPER = np.array([5.0, 20.0, 10.0, 5.0, 4.0])


@dataclass(frozen=True)
class Excitation:
    """What in a drive pins a parameter: the steps that show it, and how many it needs."""

    steps: int
    needed: int
    manoeuvre: str


def excitation(s: Samples) -> dict[str, Excitation]:
    """Per fitted parameter, the drive's steps that carry information on it."""
    coast = (s.throttle_deg <= 0.0) & (s.brake_pa <= 0.0)
    opening_bins = {int(th // 10) for th in s.throttle_deg[(s.throttle_deg > 5.0)]}
    return {
        "torque_scale": Excitation(int(np.sum(s.throttle_deg >= 45.0)), 40,
                                   "accelerate at more than half throttle (45 deg and up)"),
        "engine_drag_torque_nm": Excitation(int(np.sum(coast)), 40,
                                            "coast in gear, throttle and brake released"),
        "brake_gain_n_per_pa": Excitation(int(np.sum(s.brake_pa > 0.0)), 40,
                                          "brake at several pressures"),
        "f_roll": Excitation(int(np.sum(coast & (s.speed_mps < 15.0))), 40,
                             "coast below 15 m/s, where rolling resistance outweighs air drag"),
        "throttle_exponent": Excitation(len(opening_bins), 5,
                                        "accelerate at part throttle over several openings "
                                        "(5 of the 10-degree bands)"),
    }


def hac_covariance(jac: np.ndarray, residual: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Newey-West covariance of a robust (IRLS-weighted) least-squares fit.

    The residuals of a drive are correlated over seconds (the plant is not the ECU's model),
    which makes the textbook ``s^2 (J'J)^-1`` far too narrow. The sandwich ``A^-1 B A^-1``
    with ``A = J'WJ`` and ``B`` the Bartlett-weighted autocovariances of the scores
    ``w_t r_t J_t`` up to a lag twice where the residuals' autocorrelation falls below 0.1.
    A parameter no step responds to (a zero column: no braking in the drive), or one the
    drive cannot tell from another, gets an infinite variance.
    """
    k = jac.shape[1]
    cov = np.full((k, k), np.inf)
    seen = np.flatnonzero(np.abs(jac).max(axis=0) > 0.0)
    if not len(seen):
        return cov
    j = jac[:, seen]
    scores = j * (weights * residual)[:, None]
    u = weights * residual - np.mean(weights * residual)
    acf = np.correlate(u, u, "full")[len(u) - 1:] / max(float(u @ u), 1e-300)
    below = np.flatnonzero(np.abs(acf) < 0.1)
    lags = int(min(len(u) // 4, 2 * (below[0] if len(below) else len(u))))
    meat = scores.T @ scores
    for lag in range(1, lags + 1):
        g = scores[lag:].T @ scores[:-lag]
        meat += (1.0 - lag / (lags + 1)) * (g + g.T)
    # A^-1 by eigenvalues of the unit-diagonal A: a direction the drive cannot see (one
    # parameter's effect copying another's) gets an infinite variance, not rounding noise
    a = (j * weights[:, None]).T @ j
    d = np.sqrt(np.diag(a))
    lam, vec = np.linalg.eigh(a / np.outer(d, d))
    null = lam <= COLLINEAR * lam.max()
    vis = vec[:, ~null]
    bread = (vis / lam[~null]) @ vis.T / np.outer(d, d)
    block = bread @ meat @ bread
    unseen = np.any(np.abs(vec[:, null]) > 1e-6, axis=1)
    block[unseen, :] = np.inf
    block[:, unseen] = np.inf
    cov[np.ix_(seen, seen)] = block
    return cov


def _jacobian(residual, z: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Finite-difference Jacobian of the raw residuals, one-sided at a bound."""
    columns = []
    for j in range(len(z)):
        h = 1e-4 * max(1.0, abs(z[j]))
        up, down = min(h, upper[j] - z[j]), min(h, z[j] - lower[j])
        a, b = z.copy(), z.copy()
        a[j] += up
        b[j] -= down
        columns.append((residual(a) - residual(b)) / (up + down))
    return np.column_stack(columns)


def _fit(s: Samples, base: Vehicle, lag: float, nominal: np.ndarray,
         free: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Least squares over the ``free`` parameters, the others held at ``nominal``: the full
    parameter vector and the 95 % half-width of every parameter.

    The half-widths of the free parameters include what the held ones do to them ("consider"
    covariance, as orbit determination treats parameters it does not solve for): each held
    parameter is taken as known to its class spread, :data:`MAX_RELATIVE_HALF_WIDTH` of its
    nominal at 95 %, and its effect on the free estimates is added. Held parameters get the
    class spread itself."""
    z0 = nominal / _SCALES
    everything = list(range(len(nominal)))

    def residual_all(z: np.ndarray) -> np.ndarray:
        return predicted(vehicle_with(base, z * _SCALES), s, lag) - s.accel_next_mps2

    def residual(zf: np.ndarray) -> np.ndarray:
        z = z0.copy()
        z[free] = zf
        return residual_all(z)

    lower, upper = _LOWER[free], _UPPER[free]
    fit = least_squares(residual, np.clip(z0[free], lower, upper), bounds=(lower, upper),
                        loss="soft_l1", f_scale=LOSS_SCALE)
    z = z0.copy()
    z[free] = fit.x
    weights = 1.0 / np.sqrt(1.0 + (fit.fun / LOSS_SCALE) ** 2)  # soft-L1's IRLS weights
    jac = _jacobian(residual_all, z, _LOWER, _UPPER)
    held = [j for j in everything if j not in free]
    class_sd = MAX_RELATIVE_HALF_WIDTH * np.abs(z0) / Z95
    var = class_sd**2
    if free:
        jf, jh = jac[:, free], jac[:, held]
        cov = hac_covariance(jf, fit.fun, weights)
        if held:  # d(free estimate)/d(held value), by the normal equations
            sens = -np.linalg.pinv((jf * weights[:, None]).T @ jf) @ (jf * weights[:, None]).T @ jh
            cov = cov + sens @ np.diag(var[held]) @ sens.T
        var[free] = np.nan_to_num(np.clip(np.diag(cov), 0.0, None), nan=np.inf)
    return z * _SCALES, Z95 * np.sqrt(var) * _SCALES


def calibrate(s: Samples, params: Params) -> dict[str, Any]:
    """Fit :data:`FITTED` with a 95 % interval each. A parameter whose interval is wider
    than :data:`MAX_RELATIVE_HALF_WIDTH` of its nominal is not identifiable from the drive:
    the least identifiable of those is held at its nominal and the rest fitted again, until
    every fitted one is identified. Returns the Vehicle to write, the per-parameter report
    and the one-step prediction errors before and after."""
    base = params.vehicle
    model = dataclasses.replace(base, creep_line=False)  # what the fit's parameters shape
    lag = 1.0 - math.exp(-params.timing.T / params.powertrain.T_g)
    nominal = np.array([1.0, base.engine_drag_torque_nm, base.brake_gain_n_per_pa, base.f_roll,
                        base.throttle_exponent])
    free = list(range(len(FITTED)))
    joint, joint_half = _fit(s, model, lag, nominal, free)
    value, half = joint, joint_half
    while free:
        ratio = half[free] / (MAX_RELATIVE_HALF_WIDTH * np.abs(nominal[free]))
        if ratio.max() <= 1.0:
            break
        free.pop(int(np.argmax(ratio)))
        value, half = _fit(s, model, lag, nominal, free)
    fitted = vehicle_with(base, value)
    before = predicted(model, s, lag) - s.accel_next_mps2
    after = predicted(vehicle_with(model, value), s, lag) - s.accel_next_mps2
    evidence = excitation(s)
    lowest, highest = _LOWER * _SCALES, _UPPER * _SCALES  # an interval ends at a bound
    report = {}
    for j, name in enumerate(FITTED):
        ok = j in free
        v, h = (value[j], half[j]) if ok else (joint[j], joint_half[j])  # held: what the
        e = evidence[name]  # drive alone said, the interval that made it unidentifiable
        report[name] = {
            "nominal": _round(nominal[j]), "estimate": _round(v),
            "ci95": [_round(max(v - h, lowest[j])), _round(min(v + h, highest[j]))],
            "identified": ok,
            "written": _round(value[j]), "evidence_steps": e.steps,
            "evidence_needed": e.needed, "manoeuvre": e.manoeuvre,
        }
    return {
        "vehicle": fitted,
        "samples": len(s),
        "rms_error_before_mps2": round(rms(before), 4),
        "rms_error_after_mps2": round(rms(after), 4),
        "median_abs_error_after_mps2": round(float(np.median(np.abs(after))), 4),
        "fitted": {name: report[name]["written"] for name in FITTED},
        "parameters": report,
        "identified": [FITTED[j] for j in free],
    }


def _round(x: float) -> float:
    return float(f"{float(x):.5g}")


def unidentified_text(result: dict[str, Any]) -> list[str]:
    """One line per parameter the drive could not identify: its interval, the nominal kept,
    and the manoeuvre that would pin it (with how much of it the drive had)."""
    lines = []
    for name, p in result["parameters"].items():
        if p["identified"]:
            continue
        lo, hi = p["ci95"]
        lines.append(f"{name}: not identifiable from this drive (95 % interval {lo:g} .. "
                     f"{hi:g}); kept {p['nominal']:g}. To identify it: {p['manoeuvre']} "
                     f"({p['evidence_steps']} of {p['evidence_needed']} steps/bands here)")
    return lines


def params_toml(v: Vehicle, source: str, result: dict[str, Any]) -> str:
    """The ``[vehicle]`` section of a parameter file with the fitted values."""
    torque = ", ".join(str(round(t)) for t in v.engine_max_torque_nm)  # whole N m: the type
    kept = [n for n, p in result.get("parameters", {}).items() if not p["identified"]]
    note = f"# nominal kept (not identifiable from the drive): {', '.join(kept)}\n" if kept else ""
    return (f"# lcacc calibrate {source}: {result['samples']} steps, rms acceleration error "
            f"{result['rms_error_before_mps2']} -> {result['rms_error_after_mps2']} m/s^2\n"
            f"{note}"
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
