"""Metrics of the paper's comparison (spec section 9): pure functions over trace arrays.

Everything here works on plain numpy arrays sampled at the ECU period (``t`` strictly
increasing) and on trace rows as :func:`hil.launcher.read_trace` returns them; no files, no
plotting. Times are absolute trace times in seconds unless a docstring says otherwise.
``None`` means "did not happen inside the window".

Two conventions used throughout:

* A sample stands for the interval ``[t_k, t_k + dt)`` with ``dt`` the median sample spacing,
  so durations are counts of samples times ``dt`` (10 samples at 0.05 s = 0.5 s).
* NaN marks a vehicle that is absent (no such role, or its identity was lost, see
  :func:`manoeuvre_roles`). NaN samples carry no information: they are neither inside nor
  outside a range and are skipped by every metric.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.ndimage import uniform_filter1d

from hil.scenario.schema import Scenario
from hil.trace import Row
from lcacc_ecu.core.params import Params

ROLES = ("lo", "ld", "ro", "rd")
LEADERS = frozenset({"lo", "ld"})
# After the lane change the plant names roles relative to the new lane: the old Ld is now
# "lo", the old Rd "ro", and vice versa.
SWAPPED = {"lo": "ld", "ld": "lo", "ro": "rd", "rd": "ro"}
MOVING_PHASES = frozenset({"steering", "crossed", "done"})


# ---- basic helpers ----------------------------------------------------------------------
def column(rows: Sequence[Row], key: str) -> np.ndarray:
    """One numeric trace column as a float array."""
    return np.array([float(r[key]) for r in rows], dtype=float)


def sample_period(t: np.ndarray) -> float:
    """Median spacing of ``t`` (0.0 for fewer than two samples)."""
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.0


def window_mask(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Samples with ``t0 <= t <= t1`` (a small tolerance absorbs float drift of 0.05 steps)."""
    eps = 1e-9
    return (t >= t0 - eps) & (t <= t1 + eps)


def smooth(x: np.ndarray, t: np.ndarray, width_s: float) -> np.ndarray:
    """Centred moving average over ``width_s`` (edges repeat the end values).

    The plant's acceleration shows a 4-sample throttle/gear limit cycle of about +-0.3 m/s^2
    in steady cruise; averaging over 0.5 s removes it without shifting events in time.
    """
    dt = sample_period(t)
    n = max(1, round(width_s / dt)) if dt > 0 else 1
    return uniform_filter1d(np.asarray(x, dtype=float), size=n, mode="nearest")


def _inside(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return (x >= lo) & (x <= hi)


# ---- adjustment ------------------------------------------------------------------------
def baseline(t: np.ndarray, x: np.ndarray, t_trigger: float, span_s: float = 1.0) -> float:
    """Mean of ``x`` over ``[t_trigger - span_s, t_trigger)``: the pre-trigger value.

    Falls back to the first sample at or after the trigger when nothing precedes it.
    """
    m = (t >= t_trigger - span_s - 1e-9) & (t < t_trigger - 1e-9) & np.isfinite(x)
    if m.any():
        return float(np.mean(x[m]))
    after = np.flatnonzero((t >= t_trigger - 1e-9) & np.isfinite(x))
    return float(x[after[0]]) if after.size else float("nan")


def adjustment_start(
    t: np.ndarray, x: np.ndarray, t_trigger: float, band: float, t_end: float = np.inf,
    span_s: float = 1.0,
) -> float | None:
    """First time in ``[t_trigger, t_end]`` at which ``|x - baseline| > band``.

    ``baseline`` is :func:`baseline` over the ``span_s`` before the trigger. Used on the
    smoothed host acceleration with ``band = 0.1 m/s^2``: the moment H visibly starts to
    react after Lo's speed change.
    """
    base = baseline(t, x, t_trigger, span_s)
    m = window_mask(t, t_trigger, t_end) & (np.abs(x - base) > band)
    idx = np.flatnonzero(m)
    return float(t[idx[0]]) if idx.size else None


def adjustment_end(
    t: np.ndarray, x: np.ndarray, t_start: float, base: float, band: float, settle_s: float,
    t_end: float = np.inf,
) -> float | None:
    """First time after ``t_start`` from which ``|x - base| <= band`` for ``settle_s``.

    The settling run may be cut short by ``t_end`` only if it reaches ``t_end`` (a run of
    inside samples touching the window end counts as settled). ``None``: never settles.
    """
    m = window_mask(t, t_start, t_end)
    idx = np.flatnonzero(m)
    if idx.size == 0:
        return None
    tt, inside = t[idx], np.abs(x[idx] - base) <= band
    dt = sample_period(t)
    run_start: int | None = None
    for k in range(len(tt)):
        if not inside[k]:
            run_start = None
            continue
        if run_start is None:
            run_start = k
        if tt[k] - tt[run_start] + dt >= settle_s - 1e-9 or k == len(tt) - 1:
            return float(tt[run_start])
    return None


@dataclass(frozen=True)
class Adjustment:
    """H's acceleration response to a trigger; times absolute, ``None`` if absent."""

    start_s: float | None
    end_s: float | None
    baseline: float

    @property
    def duration_s(self) -> float | None:
        if self.start_s is None or self.end_s is None:
            return None
        return self.end_s - self.start_s


def adjustment(
    t: np.ndarray, x: np.ndarray, t_trigger: float, band: float, settle_s: float,
    t_end: float = np.inf,
) -> Adjustment:
    """Start (:func:`adjustment_start`) and end (:func:`adjustment_end`) of one response."""
    base = baseline(t, x, t_trigger)
    start = adjustment_start(t, x, t_trigger, band, t_end)
    end = None if start is None else adjustment_end(t, x, start, base, band, settle_s, t_end)
    return Adjustment(start, end, base)


# ---- peaks, trough -----------------------------------------------------------------------
def peak_max(t: np.ndarray, x: np.ndarray, t0: float, t1: float) -> float | None:
    """Largest finite ``x`` in the window."""
    v = x[window_mask(t, t0, t1) & np.isfinite(x)]
    return float(v.max()) if v.size else None


def peak_min(t: np.ndarray, x: np.ndarray, t0: float, t1: float) -> float | None:
    """Smallest finite ``x`` in the window."""
    v = x[window_mask(t, t0, t1) & np.isfinite(x)]
    return float(v.min()) if v.size else None


def peak_abs(t: np.ndarray, x: np.ndarray, t0: float, t1: float) -> float | None:
    """Largest finite ``|x|`` in the window."""
    v = x[window_mask(t, t0, t1) & np.isfinite(x)]
    return float(np.abs(v).max()) if v.size else None


@dataclass(frozen=True)
class Trough:
    """The speed minimum in a window and the mean slope leading into it."""

    t_s: float
    v_mps: float
    slope_mps2: float  # (v_min - v(t0)) / (t_min - t0); 0 when the minimum is at t0


def trough(t: np.ndarray, v: np.ndarray, t0: float, t1: float) -> Trough | None:
    """Minimum of ``v`` in ``[t0, t1]`` and its mean slope from the window start.

    The slope is the paper's "smaller slope" of the speed dip: the average deceleration from
    the trigger down to the trough (negative while slowing).
    """
    idx = np.flatnonzero(window_mask(t, t0, t1) & np.isfinite(v))
    if idx.size == 0:
        return None
    k = idx[int(np.argmin(v[idx]))]
    k0 = idx[0]
    span = t[k] - t[k0]
    slope = (v[k] - v[k0]) / span if span > 0 else 0.0
    return Trough(float(t[k]), float(v[k]), float(slope))


# ---- ranges ------------------------------------------------------------------------------
def time_outside(t: np.ndarray, x: np.ndarray, lo: float, hi: float, t0: float, t1: float
                 ) -> float:
    """Seconds in ``[t0, t1]`` with ``x`` outside ``[lo, hi]`` (samples x period; NaN skipped)."""
    m = window_mask(t, t0, t1) & np.isfinite(x)
    return float(np.count_nonzero(m & ~_inside(x, lo, hi))) * sample_period(t)


def convergence_time(t: np.ndarray, x: np.ndarray, lo: float, hi: float, t0: float, t1: float,
                     settle_s: float = 0.0, rate_tol: float = math.inf) -> float | None:
    """First time in ``[t0, t1]`` after which ``x`` stays inside ``[lo, hi]`` to ``t1`` - and
    has settled there: inside for at least ``settle_s`` before ``t1``, its mean rate over that
    last stretch within ``rate_tol`` (per s). A transit through the band that the window's end
    cuts off is not convergence.

    Only finite samples count. ``None`` when the last finite sample is outside, the stay is
    shorter than ``settle_s`` or still moving faster than ``rate_tol``, or there is no sample;
    the first sample's time when it is always inside.
    """
    idx = np.flatnonzero(window_mask(t, t0, t1) & np.isfinite(x))
    if idx.size == 0:
        return None
    inside = _inside(x[idx], lo, hi)
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else outside[-1] + 1
    start, end = float(t[idx[first]]), float(t[idx[-1]])
    if end - start < settle_s - 1e-9:
        return None
    if settle_s > 0.0 and math.isfinite(rate_tol):
        tail = idx[t[idx] >= end - settle_s - 1e-9]
        span = float(t[tail[-1]] - t[tail[0]])
        if span > 0.0 and abs(float(x[tail[-1]] - x[tail[0]])) / span > rate_tol + 1e-12:
            return None
    return start


def entry_time(t: np.ndarray, x: np.ndarray, lo: float, hi: float, t0: float, t1: float
               ) -> float | None:
    """End of the first excursion: the first inside sample after the first outside one.

    ``None`` when ``x`` never leaves ``[lo, hi]`` in the window (nothing to enter) or never
    comes back.
    """
    idx = np.flatnonzero(window_mask(t, t0, t1) & np.isfinite(x))
    inside = _inside(x[idx], lo, hi)
    out = np.flatnonzero(~inside)
    if out.size == 0:
        return None
    back = np.flatnonzero(inside[out[0]:])
    return float(t[idx[out[0] + back[0]]]) if back.size else None


def limit_margin(t: np.ndarray, x: np.ndarray, lo: float, hi: float, t0: float, t1: float
                 ) -> float | None:
    """Smallest distance of ``x`` to the nearer limit of ``[lo, hi]`` (negative: outside)."""
    m = window_mask(t, t0, t1) & np.isfinite(x)
    if not m.any():
        return None
    return float(np.min(np.minimum(hi - x[m], x[m] - lo)))


# ---- car-following quantities (eq. 6, 8, 11) ---------------------------------------------
def desired_distance(v_h: np.ndarray, time_gap_s: float, d_safe_m: float,
                     gap_model: str = "eq6") -> np.ndarray:
    """d_des the profile's own controller targets (``following.gap_model``): eq. 6 as written,
    tau * v_h + d_safe (the paper profile), or ISO 15622's time gap, max(tau v_h, d_safe)
    (the product). Each claim is measured against the d_des of the run's own profile: the
    product held tau v against a band centred on tau v + 5 m converges 5 m outside it."""
    v = np.asarray(v_h, dtype=float)
    if gap_model == "eq6":
        return time_gap_s * v + d_safe_m
    return np.maximum(time_gap_s * v, d_safe_m)


def distance_error(gap: np.ndarray, v_h: np.ndarray, time_gap_s: float, d_safe_m: float,
                   gap_model: str = "eq6") -> np.ndarray:
    """delta_d = gap - d_des (eq. 8): positive when H is farther back than it wants."""
    return np.asarray(gap, dtype=float) - desired_distance(v_h, time_gap_s, d_safe_m,
                                                           gap_model)


def relative_speed(v_h: np.ndarray, v_l: np.ndarray) -> np.ndarray:
    """delta_v = v_h - v_l (eq. 8): positive while H closes in on the leader."""
    return np.asarray(v_h, dtype=float) - np.asarray(v_l, dtype=float)


#: Speeds of a trace (arrays) or of one sample (floats, the live panel): eq. 11 takes both.
Speeds = np.ndarray | float


def leader_safe_distance(v_h: Speeds, v_l: Speeds, thw_s: float, ttc_s: float) -> Any:
    """Eq. 11 for a leader: max(THW * v_h, TTC * (v_h - v_l))."""
    v_h = np.asarray(v_h, dtype=float)
    return np.maximum(thw_s * v_h, ttc_s * (v_h - np.asarray(v_l, dtype=float)))


def rear_safe_distance(v_r: Speeds, v_h: Speeds, thw_s: float, ttc_s: float) -> Any:
    """Eq. 11 for a rear vehicle: max(THW * v_r, TTC * (v_r - v_h))."""
    v_r = np.asarray(v_r, dtype=float)
    return np.maximum(thw_s * v_r, ttc_s * (v_r - np.asarray(v_h, dtype=float)))


# ---- modes, lane change, roles -------------------------------------------------------------
def mode_sequence(t: np.ndarray, modes: Sequence[str], t0: float, t1: float) -> list[str]:
    """Modes in ``[t0, t1]`` with consecutive repeats collapsed (["LCACC", "CC", "ACC"])."""
    out: list[str] = []
    for tk, mode in zip(t, modes, strict=True):
        if t0 - 1e-9 <= tk <= t1 + 1e-9 and (not out or out[-1] != mode):
            out.append(mode)
    return out


def lane_change_start(rows: Sequence[Row]) -> float | None:
    """First time the driver model steers (``lc_phase`` steering, crossed or done)."""
    return next((float(r["t_s"]) for r in rows if r["lc_phase"] in MOVING_PHASES), None)


@dataclass(frozen=True)
class RoleTrack:
    """Gap (m, bumper to bumper) and speed (m/s) of one physical vehicle; NaN when unseen."""

    gap_m: np.ndarray
    v_mps: np.ndarray


def _continuous(gap: np.ndarray, v: np.ndarray, v_h: np.ndarray, t: np.ndarray, sign: float,
                gap_tol_m: float, dv_tol_mps: float) -> np.ndarray:
    """True between k and k+1 when the same vehicle plausibly holds the role at both."""
    dt = np.diff(t)
    predicted = sign * (0.5 * (v[1:] + v[:-1]) - 0.5 * (v_h[1:] + v_h[:-1])) * dt
    ok = (np.abs(np.diff(gap) - predicted) <= gap_tol_m) & (np.abs(np.diff(v)) <= dv_tol_mps)
    return ok & np.isfinite(gap[1:]) & np.isfinite(gap[:-1])


def manoeuvre_roles(
    rows: Sequence[Row], t_ref: float, gap_tol_m: float = 1.0, dv_tol_mps: float = 0.5,
) -> dict[str, RoleTrack]:
    """Follow the vehicles that hold Lo, Ld, Ro, Rd at ``t_ref`` through the whole trace.

    The plant names roles relative to H's current origin lane, so when the lane change
    completes (``origin_lane`` changes) the old Ld appears as ``lo`` and so on; this maps
    them back with :data:`SWAPPED`. A vehicle keeps its track only while it is continuous:
    from one sample to the next its gap must change by its relative speed times dt (within
    ``gap_tol_m``) and its speed by at most ``dv_tol_mps`` (10 m/s^2 at 20 Hz). A break (the
    role went to another vehicle, e.g. H passed the old Lo) ends the track: NaN beyond it, in
    both directions from ``t_ref``.
    """
    t = column(rows, "t_s")
    v_h = column(rows, "v_host_mps")
    origin = column(rows, "origin_lane")
    k_ref = int(np.argmin(np.abs(t - t_ref)))
    swapped = origin != origin[k_ref]
    out: dict[str, RoleTrack] = {}
    for role in ROLES:
        own = (column(rows, f"gap_{role}_m"), column(rows, f"v_{role}_mps"))
        other = (column(rows, f"gap_{SWAPPED[role]}_m"), column(rows, f"v_{SWAPPED[role]}_mps"))
        gap = np.where(swapped, other[0], own[0])
        v = np.where(swapped, other[1], own[1])
        sign = 1.0 if role in LEADERS else -1.0
        ok = _continuous(gap, v, v_h, t, sign, gap_tol_m, dv_tol_mps)
        keep = np.zeros(len(t), dtype=bool)
        if np.isfinite(gap[k_ref]):
            keep[k_ref] = True
            k = k_ref
            while k + 1 < len(t) and ok[k]:
                k += 1
                keep[k] = True
            k = k_ref
            while k > 0 and ok[k - 1]:
                k -= 1
                keep[k] = True
        out[role] = RoleTrack(np.where(keep, gap, np.nan), np.where(keep, v, np.nan))
    return out


def effective_weights(rows: Sequence[Row]) -> dict[str, np.ndarray]:
    """The weights the MPC's tracking cost used in the applied plan (``w_lo_eff``,
    ``w_ld_eff``, ``w_cc_eff``: ECU_WEIGHTS, after the ACC arbitration), where ``lambda_lo`` /
    ``lambda_ld`` are the weight system's outputs. NaN for a trace without them."""
    if not rows or "w_lo_eff" not in rows[0]:
        nan = np.full(len(rows), np.nan)
        return {"lo": nan, "ld": nan, "cc": nan}
    return {k: column(rows, f"w_{k}_eff") for k in ("lo", "ld", "cc")}


def divergence_time(a_t: np.ndarray, a_cmd: np.ndarray, a_modes: Sequence[str],
                    b_t: np.ndarray, b_cmd: np.ndarray, b_modes: Sequence[str],
                    tol: float = 1e-6) -> float | None:
    """First common sample time at which two runs' commands (a_x_des) or modes differ.

    Lock-step runs of the same scenario are deterministic: up to this time the plant saw the
    same commands in both runs, so every signal is the same and no metric measured before it
    can tell the controllers apart. ``None``: they never differ.
    """
    common, ia, ib = np.intersect1d(np.round(a_t, 6), np.round(b_t, 6), return_indices=True)
    if common.size == 0:
        return None
    ma, mb = np.asarray(a_modes)[ia], np.asarray(b_modes)[ib]
    differ = (np.abs(a_cmd[ia] - b_cmd[ib]) > tol) | (ma != mb)
    idx = np.flatnonzero(differ)
    return float(common[idx[0]]) if idx.size else None


def rise_start(t: np.ndarray, x: np.ndarray, t0: float, band: float, t1: float = np.inf
               ) -> float | None:
    """First time in ``[t0, t1]`` at which ``x`` is more than ``band`` above ``x(t0)``."""
    idx = np.flatnonzero(window_mask(t, t0, t1) & np.isfinite(x))
    if idx.size == 0:
        return None
    up = np.flatnonzero(x[idx] > x[idx[0]] + band)
    return float(t[idx[up[0]]]) if up.size else None


def first_above(t: np.ndarray, x: np.ndarray, level: float, t0: float, t1: float
                ) -> float | None:
    """First time in ``[t0, t1]`` at which ``x > level`` (NaN skipped)."""
    idx = np.flatnonzero(window_mask(t, t0, t1) & np.isfinite(x) & (x > level))
    return float(t[idx[0]]) if idx.size else None


def first_inside(t: np.ndarray, x: np.ndarray, lo: float, hi: float, t0: float, t1: float
                 ) -> float | None:
    """First time in ``[t0, t1]`` at which ``x`` is inside ``[lo, hi]`` (NaN skipped)."""
    idx = np.flatnonzero(window_mask(t, t0, t1) & np.isfinite(x) & _inside(x, lo, hi))
    return float(t[idx[0]]) if idx.size else None


def value_at(t: np.ndarray, x: np.ndarray, t0: float) -> float:
    """``x`` at the sample nearest ``t0``."""
    return float(x[int(np.argmin(np.abs(t - t0)))])


# ---- one run, prepared for the comparison ------------------------------------------------
# The paper's windows (spec section 9): S1 from Lo's speed change to 30 s after; S2 from 10 s
# before the lane change to 20 s after. Other scenarios: from the trigger to the end.
PAPER_WINDOWS: dict[str, tuple[str, float, float]] = {
    "s1": ("trigger", 0.0, 30.0),
    "s2": ("lane_change", -10.0, 20.0),
}
ACCEL_SMOOTH_S = 0.5  # see smooth(): removes the plant's 4-sample limit cycle


@dataclass(frozen=True)
class RunAnalysis:
    """The signals the claims and figures need, derived once from one run's trace.

    Roles are the physical vehicles holding them at the lane-change start (``t_ref_s``), see
    :func:`manoeuvre_roles`. ``dd``/``dv`` are the distance error and relative speed to Lo
    and Ld (eq. 8, with the driver's time gap); ``safe`` the eq. 11 safe distance of every
    role with the Table II means of the run's ``params.safety``.
    """

    t: np.ndarray
    v_h: np.ndarray
    a_h: np.ndarray
    a_smooth: np.ndarray
    a_des: np.ndarray
    modes: list[str]
    lambda_lo: np.ndarray
    lambda_ld: np.ndarray
    t_trigger_s: float
    t_lc_s: float | None
    t_cross_s: float | None
    t_done_s: float | None
    t_ref_s: float
    window: tuple[float, float]
    roles: dict[str, RoleTrack]
    dd: dict[str, np.ndarray]
    dv: dict[str, np.ndarray]
    d_des: np.ndarray
    safe: dict[str, np.ndarray]
    dd_range: tuple[float, float]
    dv_range: tuple[float, float]
    weights_eff: dict[str, np.ndarray]  # "lo", "ld", "cc": see effective_weights()


def lo_trigger_time(scenario: Scenario) -> float | None:
    """First scripted event time of the vehicle starting as Lo (nearest ahead in H's lane)."""
    ahead = [v for v in scenario.vehicles if v.lane == scenario.host_lane and v.x_m > 0]
    if not ahead:
        return None
    lo = min(ahead, key=lambda v: v.x_m)
    times = [e.at_s for e in lo.events]
    return min(times) if times else None


def analyse_run(rows: Sequence[Row], scenario: Scenario, params: Params) -> RunAnalysis:
    """Derive a :class:`RunAnalysis` from trace rows, the scenario and the ECU parameters."""
    t = column(rows, "t_s")
    v_h = column(rows, "v_host_mps")
    a_h = column(rows, "a_host_mps2")
    t_lc = lane_change_start(rows)
    t_done = next((float(r["t_s"]) for r in rows if r["lc_phase"] == "done"), None)
    t_cross = next((float(r["t_s"]) for r in rows if r["lc_phase"] in ("crossed", "done")),
                   None)
    trigger = lo_trigger_time(scenario)
    if trigger is None:
        trigger = t_lc if t_lc is not None else float(t[0])
    anchor, before, after = PAPER_WINDOWS.get(scenario.name, ("trigger", 0.0, np.inf))
    ref = t_lc if anchor == "lane_change" and t_lc is not None else trigger
    window = (max(float(t[0]), ref + before), min(float(t[-1]), ref + after))
    t_ref = t_lc if t_lc is not None else trigger
    roles = manoeuvre_roles(rows, t_ref)
    tau = scenario.driver.time_gap_s
    d_safe = params.following.d_safe
    tr, sf = params.tracking, params.safety
    model = params.following.gap_model
    dd = {r: distance_error(roles[r].gap_m, v_h, tau, d_safe, model) for r in ("lo", "ld")}
    dv = {r: relative_speed(v_h, roles[r].v_mps) for r in ("lo", "ld")}
    safe = {
        "lo": leader_safe_distance(v_h, roles["lo"].v_mps, sf.thw_lo, sf.ttc_lo),
        "ld": leader_safe_distance(v_h, roles["ld"].v_mps, sf.thw_ld, sf.ttc_ld),
        "ro": rear_safe_distance(roles["ro"].v_mps, v_h, sf.thw_ro, sf.ttc_ro),
        "rd": rear_safe_distance(roles["rd"].v_mps, v_h, sf.thw_rd, sf.ttc_rd),
    }
    return RunAnalysis(
        t=t, v_h=v_h, a_h=a_h, a_smooth=smooth(a_h, t, ACCEL_SMOOTH_S),
        a_des=column(rows, "a_des_mps2"), modes=[str(r["mode"]) for r in rows],
        lambda_lo=column(rows, "lambda_lo"), lambda_ld=column(rows, "lambda_ld"),
        t_trigger_s=float(trigger), t_lc_s=t_lc, t_cross_s=t_cross, t_done_s=t_done,
        t_ref_s=float(t_ref),
        window=window, roles=roles, dd=dd, dv=dv, d_des=desired_distance(v_h, tau, d_safe, model),
        safe=safe, dd_range=(tr.dd_min / tr.S_DE, tr.dd_max / tr.S_DE),
        dv_range=(tr.dv_min / tr.S_VE, tr.dv_max / tr.S_VE),
        weights_eff=effective_weights(rows),
    )
