"""The paper's claims (spec section 9), one function each, evaluated on LCACC vs ACC runs.

Every claim function takes the two :class:`~hil.metrics.RunAnalysis` (LCACC first) and the
:class:`Context` of the pair and returns one ``comparison.json`` row::

    {claim, paper, lcacc, acc, decidable, direction_holds, magnitude_ratio, holds, why}

``lcacc``/``acc``: our value per controller (a number rounded for reading, a mode sequence
as text, ``None`` when the event did not happen in the window).

* **Anchor.** Each claim is measured on the phase the paper's sentence names: S1's
  adjustment on the re-acceleration phase ("In the acceleration phase, the adjustment
  moment is earlier"), S2's on the lane-change start ("When the driver begins to change
  lane, LCACC can adjust the acceleration"), the H-Ld rows of S2 from the lane-change start
  ("during the adjusting process"), the H-Ld distance entry from each run's lambda_ld onset
  (when the controller starts to follow Ld), the rear gaps from the lane-change start.
* **decidable.** Lock-step runs are deterministic, so up to the first sample at which the two
  runs' commands or modes differ (:func:`~hil.analysis.metrics.divergence_time`) both runs
  are the same trace. A row whose measurement ends before that cannot differ by construction:
  ``decidable: false``, not counted.
* **direction_holds**: the paper's direction (LCACC earlier / shorter / smaller / higher).
  ``None``: the event happened in neither run. An event that happened only with one
  controller counts for that controller when the claim is "earlier" (never converging is
  the worst convergence).
* **magnitude_ratio**: where the paper gives a number, our LCACC-vs-ACC difference divided by
  the paper's (1.0 = the paper's effect exactly). ``None`` where the paper gives none, or
  when one run's event is outside the window.
* **holds** = direction and, where the paper gives a magnitude, ``magnitude_ratio`` inside
  :data:`MAGNITUDE_TOLERANCE` (one tolerance for all rows). ``None``: cannot tell.
* **why**: the reason when a row does not hold or cannot be decided.

Chosen thresholds (the paper gives none): see the constants below and docs/compare.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.analysis import metrics as m
from hil.analysis.metrics import RunAnalysis
from lcacc_ecu.units import kmh

Claim = dict[str, Any]

ADJUST_BAND_MPS2 = 0.1  # smoothed acceleration must leave this band to count as adjusting
ADJUST_SETTLE_S = 2.0  # ...and stay back inside for this long to count as ended
CONVERGE_FRACTION = 0.1  # convergence band: +-10 % of the desired range's width around 0
#: "converges"/"for good" is a settled state, never a transit: inside the band for at least
#: this long before the window's end, moving slower than the rates below (per s) over it
CONVERGE_SETTLE_S = 2.0
CONVERGE_RATE = {"dd": 0.25, "dv": 0.1}  # m/s of distance error, m/s^2 of relative speed
LO_TURN_RATE_MPS2 = 1.0  # S2: H-Lo relative speed "changes very quickly": d/dt above this
#: ours / paper's difference must lie in here: the paper's numbers come from one human
#: driver in CarSim; within a factor of two the effect is "the same effect", beyond it not.
MAGNITUDE_TOLERANCE = (0.5, 2.0)


@dataclass(frozen=True)
class Context:
    """What both runs share: the first time their commands differ (None: never)."""

    t_diverge_s: float | None


ClaimFn = Callable[[RunAnalysis, RunAnalysis, Context], Claim]


def _r(value: float | None, nd: int = 2) -> float | None:
    return None if value is None else round(float(value), nd)


def _less(a: float | None, b: float | None) -> bool | None:
    return None if a is None or b is None else bool(a < b)


def _earlier(a: float | None, b: float | None) -> bool | None:
    """a before b, where None means 'never in the window'."""
    if a is None and b is None:
        return None
    if a is None or b is None:
        return a is not None
    return bool(a < b)


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


def _rel(t: float | None, ref: float | None) -> float | None:
    return None if t is None or ref is None else t - ref


def _kmh(v: float | None) -> float | None:
    return None if v is None else kmh(v)


def _end(a: RunAnalysis) -> float:
    return a.window[1]


def _support(lc: RunAnalysis, acc: RunAnalysis, *events: float | None) -> float:
    """Last time a pair of event measurements depends on: the later event, or the window end
    when one did not happen (the search ran to the end)."""
    if any(e is None for e in events) or not events:
        return max(_end(lc), _end(acc))
    return max(float(e) for e in events if e is not None)


def _row(claim: str, paper: str, lcacc: Any, acc: Any, direction: bool | None,
         ctx: Context, support_s: float, paper_mag: float | None = None,
         ours_mag: float | None = None) -> Claim:
    """One comparison row with the verdict fields (see the module docstring)."""
    row: Claim = {"claim": claim, "paper": paper, "lcacc": lcacc, "acc": acc,
                  "decidable": True, "direction_holds": direction, "magnitude_ratio": None,
                  "holds": None, "why": None}
    t_div = ctx.t_diverge_s
    if t_div is None or support_s < t_div - 1e-9:
        row.update(decidable=False, direction_holds=None, why=(
            "the two runs' commands never differ" if t_div is None else
            f"measured up to {support_s:.2f} s, before the commands first differ "
            f"({t_div:.2f} s): the same in both runs by construction"))
        return row
    if direction is None:
        row["why"] = "the event happened in neither run inside the window"
        return row
    if paper_mag is not None and ours_mag is not None:
        row["magnitude_ratio"] = round(ours_mag / paper_mag, 2)
    if not direction:
        row.update(holds=False, why="the direction is not the paper's")
        return row
    if paper_mag is None:
        row["holds"] = True
        return row
    ratio = row["magnitude_ratio"]
    if ratio is None:
        row["why"] = "direction holds; magnitude not measurable (an event outside the window)"
        return row
    lo, hi = MAGNITUDE_TOLERANCE
    row["holds"] = bool(lo <= ratio <= hi)
    if not row["holds"]:
        row["why"] = (f"direction holds, magnitude {ratio:g} x the paper's "
                      f"(tolerance {lo:g} to {hi:g})")
    return row


def dd_band(a: RunAnalysis) -> float:
    """Half width of the distance-error convergence band (m)."""
    return CONVERGE_FRACTION * (a.dd_range[1] - a.dd_range[0])


def dv_band(a: RunAnalysis) -> float:
    """Half width of the relative-speed convergence band (m/s)."""
    return CONVERGE_FRACTION * (a.dv_range[1] - a.dv_range[0])


# ---- per-run measurements -----------------------------------------------------------------
def reacceleration(a: RunAnalysis) -> m.Adjustment:
    """S1's acceleration phase: after H has decelerated for Lo (the smoothed acceleration
    below the pre-trigger baseline minus the band), the first time it rises above baseline
    plus band (start) until it stays back inside the band for :data:`ADJUST_SETTLE_S` (end)."""
    t, x, w1 = a.t, a.a_smooth, _end(a)
    base = m.baseline(t, x, a.t_trigger_s)
    dec = np.flatnonzero(m.window_mask(t, a.t_trigger_s, w1) & (x < base - ADJUST_BAND_MPS2))
    if dec.size == 0:
        return m.Adjustment(None, None, base)
    start = m.first_above(t, x, base + ADJUST_BAND_MPS2, float(t[dec[0]]), w1)
    end = None if start is None else m.adjustment_end(t, x, start, base, ADJUST_BAND_MPS2,
                                                      ADJUST_SETTLE_S, w1)
    return m.Adjustment(start, end, base)


def lane_change_adjustment(a: RunAnalysis) -> float | None:
    """S2: first time from the lane-change start at which H eases its braking, i.e. the
    smoothed acceleration rises :data:`ADJUST_BAND_MPS2` above its value at the start."""
    if a.t_lc_s is None:
        return None
    return m.rise_start(a.t, a.a_smooth, a.t_lc_s, ADJUST_BAND_MPS2, _end(a))


def ld_convergence(a: RunAnalysis, which: str, t0: float) -> float | None:
    """When H-Ld distance error (``dd``) or relative speed (``dv``) converged (absolute s)."""
    x, band = (a.dd["ld"], dd_band(a)) if which == "dd" else (a.dv["ld"], dv_band(a))
    return m.convergence_time(a.t, x, -band, band, t0, _end(a), CONVERGE_SETTLE_S,
                              CONVERGE_RATE[which])


def rear_margin(a: RunAnalysis, role: str, t0: float) -> float | None:
    """Smallest gap minus eq. 11 safe distance of a rear vehicle from ``t0`` (m)."""
    return m.peak_min(a.t, a.roles[role].gap_m - a.safe[role], t0, _end(a))


def modes_after_lane_change(a: RunAnalysis) -> list[str]:
    """Collapsed mode sequence from the lane-change start to the window end."""
    if a.t_lc_s is None:
        return []
    return m.mode_sequence(a.t, a.modes, a.t_lc_s, _end(a))


def _lc(a: RunAnalysis) -> float:
    return a.t_lc_s if a.t_lc_s is not None else a.t_trigger_s


# ---- S1 -----------------------------------------------------------------------------------
def s1_adjustment_start(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    ex, ey = reacceleration(lc).start_s, reacceleration(acc).start_s
    x, y = _rel(ex, lc.t_trigger_s), _rel(ey, acc.t_trigger_s)
    return _row("Re-acceleration starts (s after Lo's speed change)", "earlier with LCACC",
                _r(x), _r(y), _earlier(x, y), ctx, _support(lc, acc, ex, ey))


def s1_adjustment_duration(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    rx, ry = reacceleration(lc), reacceleration(acc)
    x, y = rx.duration_s, ry.duration_s
    return _row("Re-acceleration lasts (s)", "about 3 s shorter with LCACC", _r(x), _r(y),
                _less(x, y), ctx, _support(lc, acc, rx.end_s, ry.end_s), 3.0, _diff(y, x))


def s1_peak_acceleration(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (m.peak_max(r.t, r.a_smooth, *r.window) for r in (lc, acc))
    return _row("Peak acceleration (m/s^2)", "0.4 (LCACC) vs 0.9 (ACC)", _r(x), _r(y),
                _less(x, y), ctx, _support(lc, acc), 0.5, _diff(y, x))


def s1_speed_trough(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (m.trough(r.t, r.v_h, *r.window) for r in (lc, acc))
    vx, vy = _kmh(x.v_mps if x else None), _kmh(y.v_mps if y else None)
    return _row("Speed trough (km/h)", "about 1 km/h higher with LCACC", _r(vx, 1), _r(vy, 1),
                _less(vy, vx), ctx, _support(lc, acc), 1.0, _diff(vx, vy))


def common_slope(lc: RunAnalysis, acc: RunAnalysis) -> tuple[float | None, float | None, float]:
    """Mean speed slope of each run over the same phase: from the trigger to the earlier of
    the two troughs (a run that turns earlier is not credited with a shorter, steeper span).
    Returns (LCACC slope, ACC slope, end of the common phase)."""
    troughs = [m.trough(r.t, r.v_h, *r.window) for r in (lc, acc)]
    if any(tr is None for tr in troughs):
        return None, None, max(_end(lc), _end(acc))
    t1 = min(tr.t_s for tr in troughs if tr is not None)
    out = []
    for r in (lc, acc):
        t0 = r.t_trigger_s
        out.append(None if t1 <= t0 else (m.value_at(r.t, r.v_h, t1)
                                          - m.value_at(r.t, r.v_h, t0)) / (t1 - t0))
    return out[0], out[1], t1


def s1_trough_slope(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    sx, sy, t1 = common_slope(lc, acc)
    direction = None if sx is None or sy is None else bool(abs(sx) < abs(sy))
    return _row("Mean speed slope into the trough, same phase in both runs (m/s^2)",
                "smaller with LCACC", _r(sx, 3), _r(sy, 3), direction, ctx, t1)


def s1_ld_distance_outside(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (m.time_outside(r.t, r.dd["ld"], *r.dd_range, *r.window) for r in (lc, acc))
    return _row("H-Ld distance error outside the desired range (s)",
                "better convergence with LCACC", _r(x), _r(y), _less(x, y), ctx,
                _support(lc, acc))


def s1_ld_distance_convergence(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (_rel(ld_convergence(r, "dd", r.window[0]), r.t_trigger_s) for r in (lc, acc))
    return _row(f"H-Ld distance error within +-{dd_band(lc):g} m for good "
                "(s after Lo's speed change)", "converges better with LCACC", _r(x), _r(y),
                _earlier(x, y), ctx, _support(lc, acc))


def s1_ld_speed_convergence(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (_rel(ld_convergence(r, "dv", r.window[0]), r.t_trigger_s) for r in (lc, acc))
    return _row(f"H-Ld relative speed within +-{dv_band(lc):g} m/s for good "
                "(s after Lo's speed change)", "converges better with LCACC", _r(x), _r(y),
                _earlier(x, y), ctx, _support(lc, acc))


# ---- S2 -----------------------------------------------------------------------------------
def s2_adjustment_start(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    ex, ey = lane_change_adjustment(lc), lane_change_adjustment(acc)
    x, y = _rel(ex, lc.t_lc_s), _rel(ey, acc.t_lc_s)
    return _row("Braking eased (s after the lane-change start)", "1.5 s earlier with LCACC",
                _r(x), _r(y), _earlier(x, y), ctx, _support(lc, acc, ex, ey), 1.5,
                _diff(y, x))


def s2_peak_deceleration(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (m.peak_min(r.t, r.a_smooth, *r.window) for r in (lc, acc))
    direction = None if x is None or y is None else bool(abs(x) < abs(y))
    return _row("Peak deceleration (m/s^2)", "smaller with LCACC", _r(x), _r(y), direction,
                ctx, _support(lc, acc))


def s2_min_speed(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (_kmh(m.peak_min(r.t, r.v_h, *r.window)) for r in (lc, acc))
    return _row("Minimum speed (km/h)", "58 (LCACC) vs 55 (ACC)", _r(x, 1), _r(y, 1),
                _less(y, x), ctx, _support(lc, acc), 3.0, _diff(x, y))


def s2_mode_sequence(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = modes_after_lane_change(lc), modes_after_lane_change(acc)
    # straight to ACC, and no CC later in the window either: an LCACC run that also passes
    # through CC shows the baseline's detour, whatever came first
    direct = x[:2] == ["LCACC", "ACC"] and "CC" not in x
    via_cc = "CC" in y and "ACC" in y and y.index("CC") < y.index("ACC")
    return _row("Mode sequence after the lane change",
                "LCACC->ACC (LCACC) vs LCACC->CC->ACC (ACC)", "->".join(x) or None,
                "->".join(y) or None, bool(direct and via_cc), ctx, _support(lc, acc))


def lo_speed_change(a: RunAnalysis) -> float | None:
    """First time from the lane-change start at which the H-Lo relative speed changes "very
    quickly": its rate (0.5 s mean) exceeds :data:`LO_TURN_RATE_MPS2`, i.e. H accelerates
    that much relative to the braking Lo."""
    if a.t_lc_s is None:
        return None
    dv = a.dv["lo"]
    ok = np.isfinite(dv)
    if ok.sum() < 2:
        return None
    rate = np.full_like(dv, np.nan)
    rate[ok] = np.gradient(dv[ok], a.t[ok])
    rate[ok] = m.smooth(rate[ok], a.t[ok], m.ACCEL_SMOOTH_S)
    return m.first_above(a.t, rate, LO_TURN_RATE_MPS2, a.t_lc_s, _end(a))


def s2_lo_speed_change(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    ex, ey = lo_speed_change(lc), lo_speed_change(acc)
    x, y = _rel(ex, _lc(lc)), _rel(ey, _lc(acc))
    return _row(f"H-Lo relative speed starts changing faster than {LO_TURN_RATE_MPS2:g} "
                "m/s^2 (s after the lane-change start)", "about 1 s earlier with LCACC",
                _r(x), _r(y), _earlier(x, y), ctx, _support(lc, acc, ex, ey), 1.0,
                _diff(y, x))


def s2_ld_speed_outside(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (m.time_outside(r.t, r.dv["ld"], *r.dv_range, _lc(r), _end(r)) for r in (lc, acc))
    return _row("H-Ld relative speed outside the desired range from the lane-change start (s)",
                "3 s less with LCACC", _r(x), _r(y), _less(x, y), ctx, _support(lc, acc), 3.0,
                _diff(y, x))


def s2_ld_speed_peak(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (m.peak_abs(r.t, r.dv["ld"], _lc(r), _end(r)) for r in (lc, acc))
    return _row("H-Ld relative speed peak |dv| from the lane-change start (m/s)",
                "2 m/s smaller with LCACC", _r(x), _r(y), _less(x, y), ctx, _support(lc, acc),
                2.0, _diff(y, x))


def s2_ld_speed_convergence(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (_rel(ld_convergence(r, "dv", _lc(r)), _lc(r)) for r in (lc, acc))
    return _row(f"H-Ld relative speed within +-{dv_band(lc):g} m/s for good "
                "(s after the lane-change start)", "about 8 s earlier with LCACC", _r(x),
                _r(y), _earlier(x, y), ctx, _support(lc, acc), 8.0, _diff(y, x))


def ld_entry(a: RunAnalysis) -> float | None:
    """The moment the H-Ld distance error enters the desired range, read literally: from the
    lane-change start, the end of its first stay outside (absolute s). None when it never
    leaves the range in the window (nothing enters) or never comes back. (Before, the first
    inside sample from each run's own lambda_ld onset: an anchor that differs between the
    runs and made the row hold by construction.)"""
    return m.entry_time(a.t, a.dd["ld"], *a.dd_range, _lc(a), _end(a))


def s2_ld_distance_entry(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    ex, ey = ld_entry(lc), ld_entry(acc)
    x, y = _rel(ex, _lc(lc)), _rel(ey, _lc(acc))
    return _row("H-Ld distance error enters the desired range (s after the lane-change "
                "start)", "1 s earlier with LCACC", _r(x), _r(y),
                _earlier(x, y), ctx, _support(lc, acc, ex, ey), 1.0, _diff(y, x))


def s2_ld_distance_convergence(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = (_rel(ld_convergence(r, "dd", _lc(r)), _lc(r)) for r in (lc, acc))
    return _row(f"H-Ld distance error within +-{dd_band(lc):g} m for good "
                "(s after the lane-change start)", "about 8 s earlier with LCACC", _r(x),
                _r(y), _earlier(x, y), ctx, _support(lc, acc), 8.0, _diff(y, x))


def ld_limit_margin(a: RunAnalysis) -> float | None:
    """How far the H-Ld distance error's peak (from the lane-change start) stays below the
    upper limit of the desired range (m; negative: beyond it). The paper: "the maximum of
    the distance error is quite smaller than the limit ... with LCACC"."""
    peak = m.peak_max(a.t, a.dd["ld"], _lc(a), _end(a))
    return None if peak is None else a.dd_range[1] - peak


def s2_ld_distance_margin(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
    x, y = ld_limit_margin(lc), ld_limit_margin(acc)
    direction = None if x is None or y is None else bool(x > 0 and x > y)
    return _row("H-Ld distance error: upper desired-range limit minus its peak from the "
                "lane-change start (m)", "well inside with LCACC, ACC almost reaches it",
                _r(x), _r(y), direction, ctx, _support(lc, acc))


def _rear_claim(role: str) -> ClaimFn:
    name = {"ro": "Ro", "rd": "Rd"}[role]

    def claim(lc: RunAnalysis, acc: RunAnalysis, ctx: Context) -> Claim:
        x, y = rear_margin(lc, role, _lc(lc)), rear_margin(acc, role, _lc(acc))
        direction = None if x is None or y is None else bool(x >= 0 > y)
        return _row(f"Gap to {name} minus eq. 11 safe distance, minimum from the lane-change "
                    "start (m)", ">= 0 with LCACC, < 0 with ACC", _r(x), _r(y), direction,
                    ctx, _support(lc, acc))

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


def context(lcacc: RunAnalysis, acc: RunAnalysis) -> Context:
    """The pair's shared facts (the first time the two runs' commands differ)."""
    return Context(m.divergence_time(lcacc.t, lcacc.a_des, lcacc.modes, acc.t, acc.a_des,
                                     acc.modes))


def evaluate_claims(scenario: str, lcacc: RunAnalysis, acc: RunAnalysis) -> list[Claim]:
    """All claim rows of ``scenario`` (the paper's for s1/s2, measurements only otherwise)."""
    ctx = context(lcacc, acc)
    fns = PAPER_CLAIMS.get(scenario)
    if fns is not None:
        return [fn(lcacc, acc, ctx) for fn in fns]
    rows = [fn(lcacc, acc, ctx) for fn in GENERIC_CLAIMS]
    return [{**r, "paper": "(not in the paper)", "direction_holds": None,
             "magnitude_ratio": None, "holds": None, "why": "not in the paper"} for r in rows]
