"""Product kinds judged on every run: ISO 15622 following limits, comfort, time gap, no FAULT.

They are ``default`` kinds (:mod:`hil.judge.registry`): every scenario gets them with the
limits below unless it tightens them or opts out with a written reason. Definitions (the
whole text: docs/scenarios.md):

- Automatic modes: CC, ACC, LCACC. ISO 15622 is judged on the ECU's command ``a_des_mps2``
  and on the host's measured ``a_host_mps2`` (no pedal pressed).
- Chatter is counted over all automatic driving, as the most events in any
  ``EVENT_WINDOW_S``: a controller that hunts is judged wherever it hunts.
- Steady window (:func:`steady_windows`): a stretch of rows where the situation is constant
  (CC or ACC engaged; no lane change in progress; the same Lo throughout, driving at constant
  speed and on one side of far (``FAR_BEYOND_GAP_M`` beyond the held gap), or no Lo within the
  ACC range; set speed and time-gap setting unchanged; no takeover
  request, pedal, longitudinal Degraded flag or FAULT), taken from ``SETTLE_S`` after its start
  (the last change) and from the moment the host has settled (averaged over ``SETTLED_AVG_S``,
  its speed within ``SETTLED_DV_MPS`` of its reference - the slower of Lo and the set speed,
  or the set speed without a Lo - and its acceleration within ``SETTLED_ACCEL_MPS2`` of 0),
  and kept when what remains lasts at least ``STEADY_MIN_S``. Once a window has started it is
  judged to its end. A situation in which the host reached its reference and never settled
  is "unsettled" (:func:`unsettled`) and fails on its own.
- A part that found nothing to measure is "not judged" (value None), never a pass.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from itertools import pairwise
from typing import Any

import numpy as np

from hil.judge.registry import Field, Kind, Part, Reading, Report, register
from hil.trace import Row, number, text
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import AebStage, Degraded
from lcacc_ecu.units import kmh

AUTOMATIC = frozenset({"CC", "ACC", "LCACC"})
STEADY_MODES = frozenset({"CC", "ACC"})
IN_LANE_CHANGE = frozenset({"intent", "steering", "crossed"})
#: Degraded bits that change how the car drives along its lane; LD/REAR/CAMERA only forbid a
#: lane change, so a follow stays steady while one of them flickers
LONGITUDINAL_DEGRADED = Degraded.LO | Degraded.HOST | Degraded.DRIVER | Degraded.HOLD
V_LOW_MPS, V_HIGH_MPS = 5.0, 20.0  # ISO 15622 speed breakpoints
AVG_ACCEL_S, AVG_JERK_S = 2.0, 1.0  # ISO 15622 averaging windows
SETTLE_S = 5.0  # a steady window starts this long after the last change ...
STEADY_MIN_S = 5.0  # ... and lasts at least this long
SETTLED_AVG_S = 2.0  # the host's speed error is averaged over this ...
SETTLED_DV_MPS = 0.5  # ... and must be within this of its reference for the window to start
SETTLED_ACCEL_MPS2 = 0.1  # ... with the mean acceleration within this of 0 (not still closing in)
FAR_BEYOND_GAP_M = 15.0  # Lo this far beyond the held gap is still far (tracking.dd_max)
LO_ACCEL_STEADY_MPS2 = 0.1  # |a_lo| below this: Lo drives at constant speed
LO_JUMP_M = 3.0  # gap change per row beyond the relative motion: another vehicle became Lo
LAT_VEL_STEADY_MPS = 0.1  # lateral speed above this: a lane change (or its abort) is moving
SWITCH_IDLE_S = 0.5  # throttle <-> brake with at most this long of neither: a direct switch
EVENT_WINDOW_S = 10.0  # chatter over all automatic driving: events in any this long ...
STEADY_SPAN_S = 60.0  # ... and in steady windows: events in any minute (not a rate)
REVERSAL_SWING_MPS2 = 0.5  # an a_des reversal turns back by more than this
FOLLOW_BELOW_SET_MPS = 1.0  # steady following: host at least this far below v_set ...
FOLLOW_MIN_SPEED_MPS = 5.0  # ... and this fast (a THW means nothing at standstill)
TIME_GAP_TOL_S = 0.05  # half the 0.1 s resolution of ECU_STATUS_TIME_GAP
TIME_GAP_SETTLE_S = 0.5  # effective gap checked once the setting is this old


_f = number  # a numeric column; a missing one raises (hil.trace.MissingColumn)


def _dt(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.05


def speed_limit(v_mps: float, low: float, high: float) -> float:
    """ISO 15622 speed-dependent limit: ``low`` below 5 m/s, ``high`` above 20 m/s, linear."""
    if v_mps <= V_LOW_MPS:
        return low
    if v_mps >= V_HIGH_MPS:
        return high
    return low + (high - low) * (v_mps - V_LOW_MPS) / (V_HIGH_MPS - V_LOW_MPS)


def _round(x: float | None, nd: int = 3) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


# ---------------------------------------------------------------------------- ISO 15622
ISO_FIGURES = (("decel", "decel_2s"), ("accel", "accel_2s"), ("jerk", "jerk_1s"),
               ("decel_measured", "decel_2s_measured"), ("accel_measured", "accel_2s_measured"))
_NO_AUTO = "no automatic driving (CC/ACC/LCACC) to judge"
_NO_HANDS_OFF = "no automatic driving without a pedal pressed to judge"
ISO_READINGS = {
    "decel": Reading("worst excess over the 2 s deceleration limit", "m/s^2", absent=_NO_AUTO),
    "accel": Reading("worst excess over the 2 s acceleration limit", "m/s^2", absent=_NO_AUTO),
    "jerk": Reading("worst excess over the 1 s jerk limit", "m/s^3", absent=_NO_AUTO),
    "decel_measured": Reading("worst excess of the measured deceleration", "m/s^2",
                              absent=_NO_HANDS_OFF),
    "accel_measured": Reading("worst excess of the measured acceleration", "m/s^2",
                              absent=_NO_HANDS_OFF),
}


def _trailing_2s(x: np.ndarray, ok: np.ndarray, i: int, k: int) -> float | None:
    """Mean of ``x`` over the judged samples of the ``k`` rows up to ``i`` (None: none)."""
    lo = max(0, i - k + 1)
    win = x[lo:i + 1][ok[lo:i + 1]]
    return float(win.mean()) if win.size else None


def iso15622(rows: Sequence[Row], p: Mapping[str, Any], ctx: Any = None) -> Report:
    """Speed-dependent limits on the 2 s average of ``a_des`` (deceleration, acceleration)
    and on its 1 s jerk |a(t) - a(t - 1 s)| / 1 s, at each automatic-mode sample whose window
    holds no emergency braking (``aeb_stage`` >= 2: beyond the ACC, judged by the ``aeb``
    kind; a takeover request alone is no exemption); the same 2 s limits on the host's
    measured acceleration ``a_host`` where no pedal is pressed either (what the occupants
    feel, whatever the command). Window samples outside automatic modes are left out of the
    averages; a jerk sample needs both ends automatic."""
    t = np.array([_f(r, "t_s") for r in rows])
    a = np.array([_f(r, "a_des_mps2") for r in rows])
    a_host = np.array([_f(r, "a_host_mps2") for r in rows])
    v = np.array([_f(r, "v_host_mps") for r in rows])
    auto = np.array([str(r["mode"]) in AUTOMATIC for r in rows])
    hands_off = auto & np.array([_f(r, "pedal_brake") == 0 and _f(r, "pedal_gas") == 0
                                 for r in rows])
    take = np.array([_f(r, "aeb_stage") >= AebStage.PARTIAL for r in rows])
    dt = _dt(t)
    k_avg, k_jerk = max(1, round(AVG_ACCEL_S / dt)), max(1, round(AVG_JERK_S / dt))
    names = [name for name, _ in ISO_FIGURES]
    worst = dict.fromkeys(names, -math.inf)
    excess = dict(worst)
    worst_at: dict[str, float] = {}  # when each figure's worst excess was
    count = dict.fromkeys(names, 0)
    exempt = 0
    for i in range(len(rows)):
        if not auto[i]:
            continue
        if take[max(0, i - k_avg + 1):i + 1].any():
            exempt += 1
            continue
        decel = speed_limit(v[i], p["decel_low_mps2"], p["decel_high_mps2"])
        accel = speed_limit(v[i], p["accel_low_mps2"], p["accel_high_mps2"])
        mean = _trailing_2s(a, auto, i, k_avg)
        assert mean is not None  # row i itself is automatic
        figures = {"decel": (-mean, decel), "accel": (mean, accel)}
        measured = _trailing_2s(a_host, hands_off, i, k_avg) if hands_off[i] else None
        if measured is not None:
            figures["decel_measured"] = (-measured, decel)
            figures["accel_measured"] = (measured, accel)
        j = i - k_jerk
        if j >= 0 and auto[j] and not take[j:i + 1].any():
            jerk = abs(a[i] - a[j]) / (t[i] - t[j])
            figures["jerk"] = (jerk, speed_limit(v[i], p["jerk_low_mps3"], p["jerk_high_mps3"]))
        for name, (value, limit) in figures.items():
            worst[name] = max(worst[name], value)
            if value - limit > excess[name]:
                excess[name], worst_at[name] = value - limit, float(t[i])
            if value > limit + 1e-9:
                count[name] += 1
    parts = [Part(label, count[name] == 0, excess[name] if math.isfinite(excess[name]) else None,
                  0.0, ISO_READINGS[name], worst_at.get(name)) for name, label in ISO_FIGURES]
    total = sum(count.values())

    def peak(name: str) -> float | None:
        w = worst[name]
        return _round(max(0.0, w) if name != "jerk" else w) if math.isfinite(w) else None

    detail = {
        **{f"{label}_max_{'mps3' if name == 'jerk' else 'mps2'}": peak(name)
           for name, label in ISO_FIGURES},
        "violations": total,
        "violations_by_limit": count,
        "exempt_aeb_samples": exempt,
        "passed": total == 0,
    }
    return Report(parts, detail)


def _limit(name: str, default: float, unit: str, doc: str) -> Field:
    return Field(name, "number", doc, default=default, unit=unit, gt=0.0, tighten="le")


register(Kind(
    "iso15622",
    "ISO 15622:2018 following limits in CC/ACC/LCACC, each sample against its host speed's "
    "limit (the value below 5 m/s, the value above 20 m/s, linear between): on the ECU's "
    "command `a_des` 2 s average deceleration and acceleration, 1 s jerk abs(a(t) - "
    "a(t - 1 s)) / 1 s; on the host's measured `a_host` (no pedal pressed) the same 2 s "
    "averages; samples with emergency braking (`aeb_stage` >= 2, the `aeb` kind) in their "
    "window are exempt. Parts "
    "`.decel_2s`, `.accel_2s`, `.jerk_1s`, `.decel_2s_measured`, `.accel_2s_measured` (value: "
    "worst excess over the limit, <= 0 passes)",
    (
        _limit("decel_low_mps2", 5.0, "m/s^2", "2 s average deceleration below 5 m/s"),
        _limit("decel_high_mps2", 3.5, "m/s^2", "2 s average deceleration above 20 m/s"),
        _limit("accel_low_mps2", 4.0, "m/s^2", "2 s average acceleration below 5 m/s"),
        _limit("accel_high_mps2", 2.0, "m/s^2", "2 s average acceleration above 20 m/s"),
        _limit("jerk_low_mps3", 5.0, "m/s^3", "1 s jerk below 5 m/s"),
        _limit("jerk_high_mps3", 2.5, "m/s^3", "1 s jerk above 20 m/s"),
    ),
    iso15622, default=True,
))


# ---------------------------------------------------------------------------- steady windows
def _lo_present(r: Row, acc_range_m: float) -> bool:
    gap = _f(r, "gap_lo_m")
    return math.isfinite(gap) and gap <= acc_range_m


def _calm(r: Row, acc_range_m: float) -> bool:
    """No reason in this row alone why the situation would not be steady."""
    return (str(r["mode"]) in STEADY_MODES
            and text(r, "lc_phase") not in IN_LANE_CHANGE
            and _f(r, "turn_signal") == 0
            and abs(_f(r, "lat_vel_mps")) <= LAT_VEL_STEADY_MPS
            and _f(r, "takeover") == 0 and _f(r, "pedal_brake") == 0
            and _f(r, "pedal_gas") == 0
            and int(_f(r, "degraded")) & LONGITUDINAL_DEGRADED == 0
            and (not _lo_present(r, acc_range_m)
                 or abs(_f(r, "a_lo_mps2")) <= LO_ACCEL_STEADY_MPS2))


def _same_situation(prev: Row, r: Row, acc_range_m: float) -> bool:
    """Nothing changed from ``prev`` to ``r``: mode, lane, settings and the Lo, including
    whether it is far (:func:`_lo_far`): a Lo closed in on from far is an approach, and the
    reference the host settles to changes from the set speed to Lo's speed."""
    if (str(prev["mode"]) != str(r["mode"])
            or _f(prev, "lane_index") != _f(r, "lane_index")
            or abs(_f(prev, "set_speed_mps") - _f(r, "set_speed_mps")) > 1e-6
            or abs(_f(prev, "time_gap_set_s") - _f(r, "time_gap_set_s")) > 1e-6):
        return False
    had, has = _lo_present(prev, acc_range_m), _lo_present(r, acc_range_m)
    if had != has:
        return False
    if has:
        dt = _f(r, "t_s") - _f(prev, "t_s")
        expected = (_f(r, "v_lo_mps") - _f(r, "v_host_mps")) * dt
        if abs(_f(r, "gap_lo_m") - _f(prev, "gap_lo_m") - expected) > LO_JUMP_M:
            return False
        if _lo_far(prev) != _lo_far(r):
            return False
    return True


def _lo_far(r: Row) -> bool:
    """Lo beyond the gap the ECU holds plus ``FAR_BEYOND_GAP_M``: still to be closed on, so
    the set speed, not Lo's, is what the host may hold meanwhile."""
    held = _f(r, "time_gap_eff_s") * _f(r, "v_host_mps")
    return _f(r, "gap_lo_m") > held + FAR_BEYOND_GAP_M


def _speed_error(r: Row, acc_range_m: float) -> float:
    """Host speed minus its reference: the slower of Lo and the set speed, or the set speed
    (no Lo in range, or Lo still far ahead)."""
    ref = _f(r, "set_speed_mps")
    if _lo_present(r, acc_range_m) and not _lo_far(r):
        ref = min(ref, _f(r, "v_lo_mps"))
    return _f(r, "v_host_mps") - ref


def _trailing_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Mean of the last ``n`` samples up to each one (fewer at the start)."""
    c = np.cumsum(np.concatenate(([0.0], x)))
    i = np.arange(1, len(x) + 1)
    lo = np.maximum(i - n, 0)
    return (c[i] - c[lo]) / (i - lo)


def _settled_from(win: Sequence[Row], acc_range_m: float) -> int:
    """Index of the first row whose trailing ``SETTLED_AVG_S`` means of the speed error and of
    the acceleration are within ``SETTLED_DV_MPS`` and ``SETTLED_ACCEL_MPS2`` (len(win) if the
    host never settles)."""
    if not win:
        return 0
    err = np.array([_speed_error(r, acc_range_m) for r in win])
    acc = np.array([_f(r, "a_host_mps2") for r in win])
    n = max(1, round(SETTLED_AVG_S / _dt(np.array([_f(r, "t_s") for r in win]))))
    ok = np.flatnonzero((np.abs(_trailing_mean(err, n)) <= SETTLED_DV_MPS)
                        & (np.abs(_trailing_mean(acc, n)) <= SETTLED_ACCEL_MPS2))
    return int(ok[0]) if ok.size else len(win)


def _steady_window(seg: Sequence[Row], acc_range_m: float) -> list[Row] | None:
    """The steady window of one constant situation (``_segments``), or None."""
    start = _f(seg[0], "t_s") + SETTLE_S
    win = [r for r in seg if _f(r, "t_s") >= start - 1e-9]
    win = win[_settled_from(win, acc_range_m):]
    if win and _f(win[-1], "t_s") - _f(win[0], "t_s") >= STEADY_MIN_S - 1e-9:
        return win
    return None


def steady_windows(rows: Sequence[Row], acc_range_m: float) -> list[list[Row]]:
    """The steady windows of the rows (definition: module docstring)."""
    return [w for seg in _segments(rows, acc_range_m)
            if (w := _steady_window(seg, acc_range_m)) is not None]


def most_within(times: Sequence[float], span_s: float) -> int:
    """The largest number of events inside any interval of ``span_s`` seconds."""
    ts = sorted(times)
    best, j = 0, 0
    for i, t in enumerate(ts):
        while ts[j] < t - span_s + 1e-9:
            j += 1
        best = max(best, i - j + 1)
    return best


def _stretches(rows: Sequence[Row]) -> list[list[Row]]:
    """Runs of consecutive rows of automatic driving without a pedal: what chatter is
    counted over (a driver on a pedal commands the car himself)."""
    out: list[list[Row]] = [[]]
    for r in rows:
        if str(r["mode"]) in AUTOMATIC and _f(r, "pedal_brake") == 0 and _f(r, "pedal_gas") == 0:
            out[-1].append(r)
        elif out[-1]:
            out.append([])
    return [s for s in out if s]


def switch_times(win: Sequence[Row]) -> list[float]:
    """Times of direct throttle > 0 -> brake > 0 switches (or back) with at most
    ``SWITCH_IDLE_S`` of neither between, on the ECU's commands as the plant received them
    (``throttle_deg``, ``brake_pa``)."""
    dt = _dt(np.array([_f(r, "t_s") for r in win]))
    last: str | None = None
    last_t = -math.inf
    out = []
    for r in win:
        t = _f(r, "t_s")
        now = ("throttle" if _f(r, "throttle_deg") > 0 else
               "brake" if _f(r, "brake_pa") > 0 else None)
        if now is None:
            continue
        if last is not None and now != last and t - last_t - dt <= SWITCH_IDLE_S + 1e-6:
            out.append(t)  # the rows strictly between the two commands had neither
        last, last_t = now, t
    return out


def direct_switches(win: Sequence[Row]) -> int:
    return len(switch_times(win))


def gear_shift_times(win: Sequence[Row]) -> list[float]:
    return [_f(b, "t_s") for a, b in pairwise(win) if _f(a, "gear") != _f(b, "gear")]


def gear_reversal_times(win: Sequence[Row]) -> list[float]:
    """Times of shifts against the previous one's direction (up after down or down after up):
    a run of up- or downshifts is ordinary, a reversal is the gearbox turning back."""
    out, last = [], 0
    for a, b in pairwise(win):
        step = _f(b, "gear") - _f(a, "gear")
        if step:
            direction = 1 if step > 0 else -1
            if last and direction != last:
                out.append(_f(b, "t_s"))
            last = direction
    return out


def reversal_times(win: Sequence[Row], key: str = "a_des_mps2",
                   swing: float = REVERSAL_SWING_MPS2) -> list[float]:
    """Times at which ``key`` turns back by more than ``swing`` from its last extreme after
    having moved by more than ``swing`` the other way: the turning points of a sawtooth,
    not the ripple of a command that settles."""
    out: list[float] = []
    if not win:
        return out
    ext, direction = _f(win[0], key), 0
    for r in win[1:]:
        x = _f(r, key)
        if direction >= 0 and x > ext + (swing if direction == 0 else 0.0):
            ext, direction = x, 1
        elif direction <= 0 and x < ext - (swing if direction == 0 else 0.0):
            ext, direction = x, -1
        elif direction == 1 and x < ext - swing:
            out.append(_f(r, "t_s"))
            ext, direction = x, -1
        elif direction == -1 and x > ext + swing:
            out.append(_f(r, "t_s"))
            ext, direction = x, 1
    return out


def set_speed_overshoot_kmh(rows: Sequence[Row]) -> float | None:
    """Largest v_host - v_set (km/h) after the host reached v_set from below, in CC/ACC/LCACC.

    Armed once the host is below v_set since the last set-speed change, engagement or gas
    pedal (so coming down from above after v_set was lowered does not count until the host
    has been below it). None when never engaged."""
    worst: float | None = None
    armed = False
    prev_set: float | None = None
    for r in rows:
        if str(r["mode"]) not in AUTOMATIC or _f(r, "pedal_gas") != 0:
            armed, prev_set = False, None
            continue
        v, v_set = _f(r, "v_host_mps"), _f(r, "set_speed_mps")
        if prev_set is None or abs(v_set - prev_set) > 1e-6:
            armed = False
        prev_set = v_set
        worst = 0.0 if worst is None else worst
        if v < v_set:
            armed = True
        elif armed:
            worst = max(worst, kmh(v - v_set))
    return worst


def _chatter(stretches: Sequence[Sequence[Row]]) -> dict[str, list[float]]:
    """Event times over the stretches of automatic driving (each counted on its own)."""
    events: dict[str, list[float]] = {"switches": [], "gear_reversals": [], "reversals": []}
    for s in stretches:
        events["switches"] += switch_times(s)
        events["gear_reversals"] += gear_reversal_times(s)
        events["reversals"] += reversal_times(s)
    return events


def _segments(rows: Sequence[Row], acc_range_m: float) -> list[list[Row]]:
    """Maximal runs of calm rows in the same situation."""
    segments: list[list[Row]] = []
    for i, r in enumerate(rows):
        if not _calm(r, acc_range_m):
            segments.append([])
            continue
        if not segments or not segments[-1] or not _same_situation(rows[i - 1], r, acc_range_m):
            segments.append([])
        segments[-1].append(r)
    return [s for s in segments if s]


def unsettled(rows: Sequence[Row], acc_range_m: float) -> list[tuple[float, float]]:
    """(from, to) of each constant situation in which the host reached its reference (speed
    error within ``SETTLED_DV_MPS``, from ``SETTLE_S`` after the change) and yet yielded no
    steady window: it got there and did not stay, the signature of a controller that hunts.
    A situation the host never reached (still closing, still recovering a gap) is left out."""
    out = []
    for seg in _segments(rows, acc_range_m):
        if _steady_window(seg, acc_range_m) is not None:
            continue
        start = _f(seg[0], "t_s") + SETTLE_S
        reached = next((_f(r, "t_s") for r in seg if _f(r, "t_s") >= start - 1e-9
                        and abs(_speed_error(r, acc_range_m)) <= SETTLED_DV_MPS), None)
        if reached is not None:
            out.append((reached, _f(seg[-1], "t_s")))
    return out


def comfort(rows: Sequence[Row], p: Mapping[str, Any], ctx: Any) -> Report:
    acc_range = ctx.params.modes.acc_range_m
    wins = steady_windows(rows, acc_range)
    steady_s = sum(len(w) * _dt(np.array([_f(r, "t_s") for r in w])) for w in wins)
    overshoot = set_speed_overshoot_kmh(rows)
    driving = _stretches(rows)
    events = _chatter(driving)

    def most(key: str) -> int | None:
        return most_within(events[key], EVENT_WINDOW_S) if driving else None

    switches: int | None = None
    shifts: int | None = None
    std: float | None = None
    if wins:
        switches = most_within([t for w in wins for t in switch_times(w)], STEADY_SPAN_S)
        shifts = most_within([t for w in wins for t in gear_shift_times(w)], STEADY_SPAN_S)
        std = max(float(np.std([_f(r, "a_des_mps2") for r in w])) for w in wins)
    hunting = unsettled(rows, acc_range)
    longest = max((b - a for a, b in hunting), default=0.0) if driving else None

    def part(name: str, value: float | None, limit: float, reading: Reading) -> Part:
        return Part(name, value is None or value <= limit + 1e-9, value, limit, reading)

    no_steady = "no steady window"
    parts = [
        part("throttle_brake_switches_10s", most("switches"), p["switches_per_10s"],
             Reading("most throttle/brake switches in 10 s", absent=_NO_AUTO)),
        part("gear_reversals_10s", most("gear_reversals"), p["gear_reversals_per_10s"],
             Reading("most gear reversals in 10 s", absent=_NO_AUTO)),
        part("a_des_reversals_10s", most("reversals"), p["a_des_reversals_per_10s"],
             Reading("most a_des reversals in 10 s", absent=_NO_AUTO)),
        part("unsettled_s", longest, p["unsettled_s"],
             Reading("longest stretch that never settled", "s", absent=_NO_AUTO)),
        part("throttle_brake_switches_per_min", switches, p["switches_per_min"],
             Reading("most throttle/brake switches in 60 s steady", absent=no_steady)),
        part("gear_shifts_per_min", shifts, p["gear_shifts_per_min"],
             Reading("most gear shifts in 60 s steady", absent=no_steady)),
        part("a_des_std_steady_mps2", std, p["a_des_std_mps2"],
             Reading("worst steady window's a_des std", "m/s^2", absent=no_steady)),
        part("set_speed_overshoot_kmh", overshoot, p["overshoot_kmh"],
             Reading("set-speed overshoot", "km/h",
                     absent="the host never reached its set speed from below")),
    ]
    detail: dict[str, Any] = {
        **{x.part: _round(x.value, 4) for x in parts},
        "throttle_brake_switches": len(events["switches"]),
        "gear_reversals": len(events["gear_reversals"]),
        "a_des_reversals": len(events["reversals"]),
        "unsettled": [[_round(a), _round(b)] for a, b in hunting],
        "steady_windows": [[_round(_f(w[0], "t_s")), _round(_f(w[-1], "t_s"))] for w in wins],
        "steady_s": _round(steady_s),
        "passed": all(x.passed for x in parts),
    }
    if not wins:
        detail["note"] = "no steady window: the steady parts are not judged"
    return Report(parts, detail)


def _per(name: str, default: float, unit: str, doc: str) -> Field:
    return Field(name, "number", doc, default=default, unit=unit, ge=0.0, tighten="le")


register(Kind(
    "comfort",
    "over all automatic driving (CC/ACC/LCACC, no pedal): the most direct throttle<->brake "
    "switches, gear reversals (a shift against the previous one's direction) and `a_des` "
    "reversals (turning back by > 0.5 m/s^2 after moving > 0.5 m/s^2) in any 10 s "
    "(`.throttle_brake_switches_10s`, `.gear_reversals_10s`, `.a_des_reversals_10s`); the "
    "longest constant situation in which the host reached its reference speed and yet never "
    "settled into a steady window (`.unsettled_s`, s); in steady windows (constant situation, "
    "from 5 s after the last change and the host settled, >= 5 s; docs below): the most "
    "direct switches and gear shifts in any 60 s and the worst window's standard deviation of "
    "`a_des`; over the run: set-speed overshoot after reaching v_set from below. Without a "
    "steady window the steady parts are not judged",
    (
        _per("switches_per_10s", 4.0, "1/10 s",
             "direct throttle<->brake switches in any 10 s of automatic driving (two "
             "brake-and-release cycles)"),
        _per("gear_reversals_per_10s", 4.0, "1/10 s",
             "gear reversals in any 10 s of automatic driving"),
        _per("a_des_reversals_per_10s", 6.0, "1/10 s",
             "a_des reversals in any 10 s of automatic driving (a sawtooth faster than "
             "one period in 3.3 s)"),
        _per("unsettled_s", 10.0, "s", "time at the reference without settling"),
        _per("switches_per_min", 0.0, "1/60 s", "direct throttle<->brake switches in any "
             "60 s of steady windows"),
        _per("gear_shifts_per_min", 2.0, "1/60 s", "gear changes in any 60 s of steady "
             "windows"),
        _per("a_des_std_mps2", 0.05, "m/s^2", "std of the command in a steady window"),
        _per("overshoot_kmh", 2.0, "km/h", "host speed above v_set after reaching it"),
    ),
    comfort, default=True,
))


# ---------------------------------------------------------------------------- time gap
def tau_range(params: Params) -> tuple[float, float]:
    """The supported time-gap range: ``following.tau_min_s/tau_max_s`` of the run's
    parameter set (its one owner; the ECU clamps a driver's setting to it)."""
    return params.following.tau_min_s, params.following.tau_max_s


def follow_windows(rows: Sequence[Row], acc_range_m: float
                   ) -> tuple[list[list[Row]], list[list[Row]]]:
    """The steady windows in which the host follows a Lo in range in ACC, moving (>= 5 m/s)
    throughout: (clearly below v_set, judged both ways; at v_set within 1 m/s behind a Lo
    that is not far - a leader at or above v_set: the host cannot close a longer gap there,
    but must not sit closer than its time gap, judged on that side only)."""
    below: list[list[Row]] = []
    at_set: list[list[Row]] = []
    for w in steady_windows(rows, acc_range_m):
        if not all(str(r["mode"]) == "ACC" and _lo_present(r, acc_range_m)
                   and _f(r, "v_host_mps") >= FOLLOW_MIN_SPEED_MPS for r in w):
            continue
        margin = [_f(r, "set_speed_mps") - _f(r, "v_host_mps") for r in w]
        if all(m >= FOLLOW_BELOW_SET_MPS for m in margin):
            below.append(w)
        elif all(m < FOLLOW_BELOW_SET_MPS for m in margin) and not any(map(_lo_far, w)):
            at_set.append(w)
    return below, at_set


def time_gap(rows: Sequence[Row], p: Mapping[str, Any], ctx: Any) -> Report:
    params = ctx.params
    tau_min, tau_max = tau_range(params)
    # effective == clamp(selected) in automatic modes once the setting is TIME_GAP_SETTLE_S old
    eff_err: float | None = None
    changed_at, prev_sel = -math.inf, None
    for r in rows:
        sel, t = _f(r, "time_gap_set_s"), _f(r, "t_s")
        if prev_sel is None or sel != prev_sel:
            changed_at, prev_sel = t, sel
        if str(r["mode"]) not in AUTOMATIC or t - changed_at < TIME_GAP_SETTLE_S - 1e-9:
            continue
        eff = _f(r, "time_gap_eff_s")
        err = abs(eff - min(max(sel, tau_min), tau_max)) if math.isfinite(eff) else math.inf
        eff_err = err if eff_err is None else max(eff_err, err)
    wins, at_set = follow_windows(rows, params.modes.acc_range_m)
    worst: tuple[float, float, float, float] | None = None  # rel error, sel, eff, actual
    for w, closer_only in [(w, False) for w in wins] + [(w, True) for w in at_set]:
        actual = float(np.mean([_f(r, "gap_lo_m") / _f(r, "v_host_mps") for r in w]))
        eff = float(np.mean([_f(r, "time_gap_eff_s") for r in w]))
        sel = _f(w[-1], "time_gap_set_s")
        error = max(eff - actual, 0.0) if closer_only else abs(actual - eff)
        rel = error / eff if math.isfinite(eff) and eff > 0 else math.inf
        if worst is None or rel > worst[0]:
            worst = (rel, sel, eff, actual)
    last = rows[-1]
    parts = [
        Part("effective", eff_err is None or eff_err <= TIME_GAP_TOL_S + 1e-9, eff_err,
             TIME_GAP_TOL_S, Reading("worst error of the targeted time gap", "s",
                                     absent="no automatic driving with a settled setting")),
        Part("steady_actual", worst is None or worst[0] <= p["tol_rel"] + 1e-9,
             None if worst is None else worst[0], p["tol_rel"],
             Reading("worst relative error of the measured time gap",
                     absent="no steady following window")),
    ]
    detail: dict[str, Any] = {
        "selected_s": _round(worst[1] if worst else _f(last, "time_gap_set_s")),
        "effective_s": _round(worst[2] if worst else _f(last, "time_gap_eff_s")),
        "steady_actual_s": _round(worst[3]) if worst else None,
        "steady_rel_error": _round(worst[0], 4) if worst else None,
        "supported_range_s": [tau_min, tau_max],
        "effective_max_error_s": _round(eff_err, 4),
        "following_windows": [[_round(_f(w[0], "t_s")), _round(_f(w[-1], "t_s"))]
                              for w in wins],
        "at_set_speed_windows": [[_round(_f(w[0], "t_s")), _round(_f(w[-1], "t_s"))]
                                 for w in at_set],
        "passed": all(x.passed for x in parts),
    }
    if worst is None:
        detail["note"] = "no steady following window: steady_actual is not judged"
    return Report(parts, detail)


register(Kind(
    "time_gap",
    "the gap the ECU targets (`time_gap_eff_s`) equals the driver's setting clamped to the "
    "supported range (`following.tau_min_s/tau_max_s` of the run's parameters, else "
    "0.8-2.2 s) within 0.05 s, in CC/ACC/LCACC once the setting is 0.5 s old (part "
    "`.effective`, value: worst error, s); the measured THW gap_lo / v_host, averaged over "
    "each steady following window (ACC, Lo in range, host >= 1 m/s below v_set and >= 5 m/s), "
    "is within `tol_rel` of the effective gap, and in a steady window at the set speed behind "
    "a Lo that is not far, not shorter than it by more than `tol_rel` (part `.steady_actual`, "
    "value: worst relative error; not judged without such a window)",
    (Field("tol_rel", "number", "relative tolerance of the steady THW", default=0.10,
           gt=0.0, tighten="le"),),
    time_gap, default=True,
))


# ---------------------------------------------------------------------------- no FAULT
def _fault_expected(p: dict[str, Any], ctx: Any) -> dict[str, Any]:
    """FAULT is an expected outcome when the scenario injects ``[[faults]]``."""
    return {**p, "expected": bool(getattr(ctx, "faults", ()))}


def no_fault_mode(rows: Sequence[Row], p: Mapping[str, Any], ctx: Any = None) -> Any:
    """Seconds the ECU reported FAULT (rows in FAULT x the trace step)."""
    t = [_f(r, "t_s") for r in rows[:2]]
    dt = t[1] - t[0] if len(t) == 2 and t[1] > t[0] else 0.05
    faults = [r for r in rows if str(r["mode"]) == "FAULT"]
    fault_s = round(len(faults) * dt, 3)
    if p.get("expected"):
        return True, fault_s, None, False  # reported, not judged: the scenario injects faults
    ok = fault_s <= p["max_s"] + 1e-9
    return ok, fault_s, p["max_s"], True, None if ok else _f(faults[0], "t_s")


register(Kind(
    "no_fault_mode",
    "the ECU spends at most `max_s` in FAULT (value: seconds in FAULT); a scenario with "
    "`[[faults]]` expects FAULT: the value is reported and not judged. A run whose ECU sat in "
    "its safe state (lost inputs, a time master silent past `--lockstep-timeout`) fails here",
    (Field("max_s", "number", "longest accepted time in FAULT", default=0.0, unit="s",
           ge=0.0, tighten="le"),),
    no_fault_mode, default=True, resolve=_fault_expected,
    reading=Reading("time in FAULT", "s", absent="the scenario injects faults: FAULT is "
                    "expected, the time is reported"),
))
