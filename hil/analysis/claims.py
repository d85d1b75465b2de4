"""The paper's claims (spec section 9), one function each, evaluated on LCACC vs ACC runs.

Every claim function takes the two :class:`~hil.metrics.RunAnalysis` (LCACC first) and
returns ``{"claim", "paper", "lcacc", "acc", "holds"}``: the claim in words with its unit,
what the paper reports, our value for each controller (a number rounded for reading, a mode
sequence as text, or ``None`` when the event did not happen in the window) and ``holds``.

``holds`` tests the paper's *direction* (LCACC earlier / shorter / smaller / higher than
ACC); the paper's magnitudes stand next to ours for the reader to weigh, because they come
from a human driver in CarSim and cannot be expected to the tenth. ``None``: cannot tell
(the event happened in neither run). An event that happened only with one controller
counts for that controller when the claim is "earlier" (never converging is the worst
convergence).

Chosen thresholds (the paper gives none):

* adjustment: the 0.5 s-smoothed host acceleration leaves ``+-0.1 m/s^2`` around its mean
  over the second before the trigger; it has ended when it stays back inside for 2 s;
* convergence: inside ``+-10 %`` of the width of the driver's desired range, centred on 0
  (``+-2.5 m`` and ``+-0.6 m/s`` with the default parameter set's ``tracking``), until the window
  ends.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from hil.analysis import metrics as m
from hil.analysis.metrics import RunAnalysis

Claim = dict[str, Any]
ClaimFn = Callable[[RunAnalysis, RunAnalysis], Claim]

ADJUST_BAND_MPS2 = 0.1
ADJUST_SETTLE_S = 2.0
CONVERGE_FRACTION = 0.1


def _r(value: float | None, nd: int = 2) -> float | None:
    return None if value is None else round(float(value), nd)


def _claim(claim: str, paper: str, lcacc: Any, acc: Any, holds: bool | None) -> Claim:
    return {"claim": claim, "paper": paper, "lcacc": lcacc, "acc": acc, "holds": holds}


def _less(a: float | None, b: float | None) -> bool | None:
    return None if a is None or b is None else bool(a < b)


def _earlier(a: float | None, b: float | None) -> bool | None:
    """a before b, where None means 'never in the window'."""
    if a is None and b is None:
        return None
    if a is None or b is None:
        return a is not None
    return bool(a < b)


def _rel(t: float | None, ref: float) -> float | None:
    return None if t is None else t - ref


def _win(a: RunAnalysis) -> tuple[float, float]:
    return a.window


def _kmh(v: float | None) -> float | None:
    return None if v is None else v * 3.6


def dd_band(a: RunAnalysis) -> float:
    """Half width of the distance-error convergence band (m)."""
    return CONVERGE_FRACTION * (a.dd_range[1] - a.dd_range[0])


def dv_band(a: RunAnalysis) -> float:
    """Half width of the relative-speed convergence band (m/s)."""
    return CONVERGE_FRACTION * (a.dv_range[1] - a.dv_range[0])


# ---- per-run measurements -----------------------------------------------------------------
def adjustment_of(a: RunAnalysis) -> m.Adjustment:
    """H's acceleration response to the trigger, within the paper's window."""
    return m.adjustment(a.t, a.a_smooth, a.t_trigger_s, ADJUST_BAND_MPS2, ADJUST_SETTLE_S,
                        _win(a)[1])


def ld_convergence(a: RunAnalysis, which: str) -> float | None:
    """When H-Ld distance error (``dd``) or relative speed (``dv``) converged (absolute s)."""
    x, band = (a.dd["ld"], dd_band(a)) if which == "dd" else (a.dv["ld"], dv_band(a))
    return m.convergence_time(a.t, x, -band, band, *_win(a))


def rear_margin(a: RunAnalysis, role: str) -> float | None:
    """Smallest gap minus eq. 11 safe distance of a rear vehicle in the window (m)."""
    return m.peak_min(a.t, a.roles[role].gap_m - a.safe[role], *_win(a))


def modes_after_lane_change(a: RunAnalysis) -> list[str]:
    """Collapsed mode sequence from the lane-change start to the window end."""
    if a.t_lc_s is None:
        return []
    return m.mode_sequence(a.t, a.modes, a.t_lc_s, _win(a)[1])


# ---- S1 -----------------------------------------------------------------------------------
def s1_adjustment_start(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (_rel(adjustment_of(r).start_s, r.t_trigger_s) for r in (lc, acc))
    return _claim("Acceleration adjustment starts (s after Lo's speed change)",
                  "earlier with LCACC", _r(x), _r(y), _earlier(x, y))


def s1_adjustment_duration(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (adjustment_of(r).duration_s for r in (lc, acc))
    return _claim("Acceleration adjustment lasts (s)", "about 3 s shorter with LCACC",
                  _r(x), _r(y), _less(x, y))


def s1_peak_acceleration(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (m.peak_max(r.t, r.a_smooth, *_win(r)) for r in (lc, acc))
    return _claim("Peak acceleration (m/s^2)", "0.4 (LCACC) vs 0.9 (ACC)", _r(x), _r(y),
                  _less(x, y))


def s1_speed_trough(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (m.trough(r.t, r.v_h, *_win(r)) for r in (lc, acc))
    vx, vy = _kmh(x.v_mps if x else None), _kmh(y.v_mps if y else None)
    return _claim("Speed trough (km/h)", "about 1 km/h higher with LCACC", _r(vx, 1),
                  _r(vy, 1), _less(vy, vx))


def s1_trough_slope(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (m.trough(r.t, r.v_h, *_win(r)) for r in (lc, acc))
    sx, sy = (None if s is None else s.slope_mps2 for s in (x, y))
    holds = None if sx is None or sy is None else bool(abs(sx) < abs(sy))
    return _claim("Mean speed slope into the trough (m/s^2)", "smaller with LCACC", _r(sx),
                  _r(sy), holds)


def s1_ld_distance_outside(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (m.time_outside(r.t, r.dd["ld"], *r.dd_range, *_win(r)) for r in (lc, acc))
    return _claim("H-Ld distance error outside the desired range (s)",
                  "better convergence with LCACC", _r(x), _r(y), _less(x, y))


def s1_ld_distance_convergence(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (_rel(ld_convergence(r, "dd"), r.t_trigger_s) for r in (lc, acc))
    return _claim(f"H-Ld distance error within +-{dd_band(lc):g} m for good "
                  "(s after Lo's speed change)", "converges better with LCACC", _r(x), _r(y),
                  _earlier(x, y))


def s1_ld_speed_convergence(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (_rel(ld_convergence(r, "dv"), r.t_trigger_s) for r in (lc, acc))
    return _claim(f"H-Ld relative speed within +-{dv_band(lc):g} m/s for good "
                  "(s after Lo's speed change)", "converges better with LCACC", _r(x), _r(y),
                  _earlier(x, y))


# ---- S2 -----------------------------------------------------------------------------------
def s2_adjustment_start(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (_rel(adjustment_of(r).start_s, r.t_trigger_s) for r in (lc, acc))
    return _claim("Acceleration adjustment starts (s after Lo starts braking)",
                  "1.5 s earlier with LCACC", _r(x), _r(y), _earlier(x, y))


def s2_peak_deceleration(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (m.peak_min(r.t, r.a_smooth, *_win(r)) for r in (lc, acc))
    holds = None if x is None or y is None else bool(abs(x) < abs(y))
    return _claim("Peak deceleration (m/s^2)", "smaller with LCACC", _r(x), _r(y), holds)


def s2_min_speed(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (_kmh(m.peak_min(r.t, r.v_h, *_win(r))) for r in (lc, acc))
    return _claim("Minimum speed (km/h)", "58 (LCACC) vs 55 (ACC)", _r(x, 1), _r(y, 1),
                  _less(y, x))


def s2_mode_sequence(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = modes_after_lane_change(lc), modes_after_lane_change(acc)
    direct = x[:2] == ["LCACC", "ACC"]
    via_cc = "CC" in y and "ACC" in y and y.index("CC") < y.index("ACC")
    return _claim("Mode sequence after the lane change",
                  "LCACC->ACC (LCACC) vs LCACC->CC->ACC (ACC)", "->".join(x) or None,
                  "->".join(y) or None, bool(direct and via_cc))


def lo_speed_turn(a: RunAnalysis) -> float | None:
    """Time (absolute) the H-Lo relative speed peaks between the trigger and the lane change end.

    The reading of "H-Lo relative speed changes earlier": Lo's braking opens the relative
    speed until H's own deceleration turns it back; the turning point marks H's response.
    """
    end = a.t_done_s if a.t_done_s is not None else a.window[1]
    sel = m.window_mask(a.t, a.t_trigger_s, end) & np.isfinite(a.dv["lo"])
    idx = np.flatnonzero(sel)
    if idx.size == 0:
        return None
    return float(a.t[idx[int(np.argmax(a.dv["lo"][idx]))]])


def _lc_ref(a: RunAnalysis) -> float:
    return a.t_lc_s if a.t_lc_s is not None else a.t_trigger_s


def s2_lo_speed_change(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (_rel(lo_speed_turn(r), _lc_ref(r)) for r in (lc, acc))
    return _claim("H-Lo relative speed turns (peak; s after the lane-change start)",
                  "about 1 s earlier with LCACC", _r(x), _r(y), _earlier(x, y))


def s2_ld_speed_outside(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (m.time_outside(r.t, r.dv["ld"], *r.dv_range, *_win(r)) for r in (lc, acc))
    return _claim("H-Ld relative speed outside the desired range (s)",
                  "3 s less with LCACC", _r(x), _r(y), _less(x, y))


def s2_ld_speed_peak(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (m.peak_abs(r.t, r.dv["ld"], *_win(r)) for r in (lc, acc))
    return _claim("H-Ld relative speed peak |dv| (m/s)", "2 m/s smaller with LCACC", _r(x),
                  _r(y), _less(x, y))


def s2_ld_speed_convergence(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (_rel(ld_convergence(r, "dv"), _lc_ref(r)) for r in (lc, acc))
    return _claim(f"H-Ld relative speed within +-{dv_band(lc):g} m/s for good "
                  "(s after the lane-change start)", "about 8 s earlier with LCACC", _r(x),
                  _r(y), _earlier(x, y))


def ld_entry(a: RunAnalysis) -> float | None:
    """When the H-Ld distance error enters the driver's desired range (absolute s)."""
    return m.entry_time(a.t, a.dd["ld"], *a.dd_range, *_win(a))


def s2_ld_distance_entry(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (_rel(ld_entry(r), _lc_ref(r)) for r in (lc, acc))
    return _claim("H-Ld distance error enters the desired range (s after the lane-change "
                  "start)", "1 s earlier with LCACC", _r(x), _r(y), _earlier(x, y))


def s2_ld_distance_convergence(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = (_rel(ld_convergence(r, "dd"), _lc_ref(r)) for r in (lc, acc))
    return _claim(f"H-Ld distance error within +-{dd_band(lc):g} m for good "
                  "(s after the lane-change start)", "about 8 s earlier with LCACC", _r(x),
                  _r(y), _earlier(x, y))


def ld_limit_margin(a: RunAnalysis) -> float | None:
    """Closest approach of the H-Ld distance error to a range limit after it entered (m)."""
    entry = ld_entry(a)
    if entry is None:
        return None
    return m.limit_margin(a.t, a.dd["ld"], *a.dd_range, entry, _win(a)[1])


def s2_ld_distance_margin(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
    x, y = ld_limit_margin(lc), ld_limit_margin(acc)
    holds = None if x is None or y is None else bool(x > 0 and x > y)
    return _claim("H-Ld distance error: smallest margin to the desired-range limit after "
                  "entering it (m)", "well inside with LCACC, ACC almost reaches it", _r(x),
                  _r(y), holds)


def _rear_claim(role: str) -> ClaimFn:
    name = {"ro": "Ro", "rd": "Rd"}[role]

    def claim(lc: RunAnalysis, acc: RunAnalysis) -> Claim:
        x, y = rear_margin(lc, role), rear_margin(acc, role)
        holds = None if x is None or y is None else bool(x >= 0 > y)
        return _claim(f"Gap to {name} minus eq. 11 safe distance, minimum (m)",
                      ">= 0 with LCACC, < 0 with ACC", _r(x), _r(y), holds)

    claim.__name__ = f"s2_{role}_gap"
    return claim


s2_ro_gap = _rear_claim("ro")
s2_rd_gap = _rear_claim("rd")

S1_CLAIMS: tuple[ClaimFn, ...] = (
    s1_adjustment_start, s1_adjustment_duration, s1_peak_acceleration, s1_speed_trough,
    s1_trough_slope, s1_ld_distance_outside, s1_ld_distance_convergence,
    s1_ld_speed_convergence,
)
S2_CLAIMS: tuple[ClaimFn, ...] = (
    s2_adjustment_start, s2_peak_deceleration, s2_min_speed, s2_mode_sequence,
    s2_lo_speed_change, s2_ld_speed_outside, s2_ld_speed_peak, s2_ld_speed_convergence,
    s2_ld_distance_entry, s2_ld_distance_convergence, s2_ld_distance_margin, s2_ro_gap,
    s2_rd_gap,
)
# A scenario the paper did not run: the same measurements, no paper value, nothing to hold.
GENERIC_CLAIMS: tuple[ClaimFn, ...] = (
    s2_adjustment_start, s1_peak_acceleration, s2_peak_deceleration, s2_min_speed,
    s2_mode_sequence, s2_ro_gap, s2_rd_gap,
)
PAPER_CLAIMS: dict[str, tuple[ClaimFn, ...]] = {"s1": S1_CLAIMS, "s2": S2_CLAIMS}


def evaluate_claims(scenario: str, lcacc: RunAnalysis, acc: RunAnalysis) -> list[Claim]:
    """All claim rows of ``scenario`` (the paper's for s1/s2, measurements only otherwise)."""
    fns = PAPER_CLAIMS.get(scenario)
    if fns is not None:
        return [fn(lcacc, acc) for fn in fns]
    rows = [fn(lcacc, acc) for fn in GENERIC_CLAIMS]
    return [{**r, "paper": "(not in the paper)", "holds": None} for r in rows]
