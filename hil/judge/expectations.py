"""Scenario expectations -> pass/fail results over the run's trace rows.

Rows are the trace's columns (:mod:`hil.trace`); numbers may arrive as floats (from the CSV
trace) and ``mode``/``lc_phase`` as strings. Each kind is registered once
(:mod:`hil.judge.registry`): this module holds the situational kinds, :mod:`hil.judge.drive`
the product kinds judged on every run (ISO 15622, comfort, time gap). Each check returns the
measured ``value`` and the ``limit`` it was held against, so a summary shows by how much a run
passed or failed. A check over an empty window fails (nothing was shown); a check that passes
without a measured value (the role never existed) is reported as not judged, never as a pass.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.judge.registry import (
    KINDS,
    CheckResult,
    Context,
    Expectation,
    Field,
    Kind,
    ParamProblem,
    Reading,
    Report,
    register,
    was_judged,
)
from hil.trace import Row, number
from lcacc_ecu.can.contract import ECU_CONSUMED, FaultKind
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Degraded
from lcacc_ecu.units import kmh

__all__ = ["CheckResult", "Expectation", "JudgeContext", "evaluate"]

LEADERS = ("lo", "ld")
ROLE_NAMES = ("lo", "ld", "ro", "rd")
MODE_NAMES = ("OFF", "CC", "ACC", "LCACC", "FAULT")
DEGRADED_NAMES = tuple(d.name.lower() for d in Degraded)  # type: ignore[union-attr]
LC_PHASES = ("none", "intent", "steering", "crossed", "done", "aborted")


@dataclass(frozen=True)
class JudgeContext:
    """What a check may know besides the rows: the run's controller parameters."""

    params: Params


_f = number  # a numeric column; a missing one raises (hil.trace.MissingColumn)


def _col(rows: Sequence[Row], key: str) -> np.ndarray:
    return np.array([_f(r, key) for r in rows], dtype=float)


def _first(rows: Sequence[Row], pred: Callable[[Row], bool]) -> Row | None:
    return next((r for r in rows if pred(r)), None)


def _delay(rows: Sequence[Row], t0: float, pred: Callable[[Row], bool],
           within_s: float) -> tuple[bool, float | None, float, bool, float | None]:
    """(passed, delay, limit, judged, failed at): the first row at or after ``t0`` where
    ``pred`` holds comes within ``within_s`` (no such row: failed, delay None)."""
    hit = _first(rows, lambda r: _f(r, "t_s") >= t0 - 1e-9 and pred(r))
    if hit is None:
        return False, None, within_s, True, t0 + within_s  # failed at its deadline
    delay = _f(hit, "t_s") - t0
    ok = delay <= within_s + 1e-9
    return ok, delay, within_s, True, None if ok else t0 + within_s


def _intent(rows: Sequence[Row]) -> Row | None:
    return _first(rows, lambda r: int(_f(r, "turn_signal")) != 0)


def _count(rows: Sequence[Row], pred: Callable[[Row], bool]) -> tuple[Any, ...]:
    """(passed, rows matching, 0, judged, the first matching row's time)."""
    hits = [r for r in rows if pred(r)]
    return not hits, float(len(hits)), 0.0, True, _f(hits[0], "t_s") if hits else None


def _kind(name: str, passes: str, check: Callable[..., Any], *fields: Field, **kw: Any) -> None:
    register(Kind(name, passes, tuple(fields), check, **kw))


ROLE = Field("role", "string", "the vehicle role", choices=ROLE_NAMES)


# ---------------------------------------------------------------------------- collisions, modes
_kind("no_collision", "no row with `collision` (value: rows colliding)",
      lambda rows, p, ctx: _count(rows, lambda r: bool(int(_f(r, "collision")))),
      reading=Reading("rows in collision"))
_kind("no_lcacc", "mode is never LCACC",
      lambda rows, p, ctx: _count(rows, lambda r: r["mode"] == "LCACC"),
      reading=Reading("rows in LCACC"))
_kind("mode_never", "mode is never that one",
      lambda rows, p, ctx: _count(rows, lambda r: r["mode"] == p["mode"]),
      Field("mode", "string", "the mode", choices=MODE_NAMES), qualifier="mode",
      reading=Reading("rows in that mode"))


def _mode_sequence(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    """The wanted modes appear in this order in the run-length-compressed mode sequence."""
    seen: list[str] = []
    for r in rows:
        if not seen or seen[-1] != r["mode"]:
            seen.append(str(r["mode"]))
    wanted, matched = list(p["modes"]), 0
    for mode in seen:
        if matched < len(wanted) and mode == wanted[matched]:
            matched += 1
    return matched == len(wanted), float(matched), float(len(wanted))


_kind("mode_sequence", "they appear in this order in the mode history (a subsequence of its "
      "changes; value: how many matched)", _mode_sequence,
      Field("modes", "strings", "mode names in order", choices=MODE_NAMES),
      reading=Reading("modes seen in order", sense=">="))


# ---------------------------------------------------------------------------- warnings
def _warning_within(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    if p["after_s"] is not None:
        t0: float | None = p["after_s"]
    else:
        intent = _intent(rows)
        t0 = None if intent is None else _f(intent, "t_s")
    if t0 is None:
        return False, None, p["within_s"]  # no turn signal: no time to point at
    return _delay(rows, t0, lambda r: int(_f(r, "warning")) != 0, p["within_s"])


_kind("warning_within", "a warning comes within `within_s` of the first turn signal in the "
      "window (or of `after_s`) (value: delay)", _warning_within,
      Field("within_s", "number", "longest accepted delay", unit="s", gt=0.0),
      Field("after_s", "number", "measure from this time instead of the first turn signal",
            default=None, unit="s", ge=0.0),
      aliases=("warning_within_s",),
      reading=Reading("warning delay", "s", absent="no warning (or no turn signal) came"))


def _no_warning_while(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    phases = p["phases"]
    return _count(rows, lambda r: int(_f(r, "warning")) != 0
                  and (phases is None or r["lc_phase"] in phases))


_kind("no_warning_while", "the warning is never on in the window (and, with `phases`, while "
      "`lc_phase` is one of them) (value: rows warned)", _no_warning_while,
      Field("phases", "strings", "only rows in these lane-change phases", default=None,
            choices=LC_PHASES),
      aliases=("no_warning",), reading=Reading("rows warned"))


def _takeover_within(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    """Delay from ``after_s`` to the first row with the ECU's takeover request on."""
    return _delay(rows, p["after_s"], lambda r: int(_f(r, "takeover")) != 0, p["within_s"])


_kind("takeover_within", "the ECU requests a takeover within `within_s` of `after_s` (a "
      "situation beyond ACC authority: ISO 15622 asks the driver to act) (value: delay)",
      _takeover_within,
      Field("after_s", "number", "the moment the situation arises", unit="s", ge=0.0),
      Field("within_s", "number", "longest accepted delay", unit="s", gt=0.0),
      reading=Reading("takeover delay", "s", absent="no takeover request came"))


def _no_takeover(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    return _count(rows, lambda r: int(_f(r, "takeover")) != 0)


_kind("no_takeover", "the ECU never requests a takeover in the window: the situation is "
      "within ACC authority (value: rows with a request)", _no_takeover,
      reading=Reading("rows with a takeover request"))


# ---------------------------------------------------------------------------- gaps
def _safe_gap_margin(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    """min over time of gap - max(thw * v_follower, ttc * closing speed), where the role exists.

    Without ``thw_s`` the paper's eq. 11 with the run's parameter set's THW and TTC is used.
    """
    role = p["role"]
    safety = ctx.params.safety
    thw = p["thw_s"] if p["thw_s"] is not None else getattr(safety, f"thw_{role}")
    ttc = p["ttc_s"]
    if p["thw_s"] is None and ttc is None:
        ttc = getattr(safety, f"ttc_{role}")
    margins: list[tuple[float, float]] = []  # (margin, t)
    for r in rows:
        gap, v_h, v_x = _f(r, f"gap_{role}_m"), _f(r, "v_host_mps"), _f(r, f"v_{role}_mps")
        if not math.isfinite(gap):
            continue
        follower, closing = (v_h, v_h - v_x) if role in LEADERS else (v_x, v_x - v_h)
        safe = max(thw * follower, (ttc or 0.0) * closing)
        margins.append((gap - safe, _f(r, "t_s")))
    if not margins:
        return True, None, 0.0  # the role never existed: no gap to violate
    worst, at = min(margins)
    return worst >= 0.0, worst, 0.0, True, None if worst >= 0.0 else at


_kind("min_gap_ge_safe", "gap >= max(thw x v_follower, ttc x closing speed) whenever the role "
      "exists; without `thw_s` the paper's eq. 11 with the run's parameter set's "
      "`safety.thw_*/ttc_*` (value: worst margin, m)", _safe_gap_margin,
      ROLE, Field("thw_s", "number", "time headway", default=None, unit="s", gt=0.0),
      Field("ttc_s", "number", "time to collision", default=None, unit="s", gt=0.0),
      qualifier="role",
      reading=Reading("worst margin over the safe gap", "m", ">=", "the role never existed"))


def _gaps(rows: Sequence[Row], role: str) -> tuple[np.ndarray, np.ndarray]:
    """(gaps, times) where the role exists."""
    gaps, t = _col(rows, f"gap_{role}_m"), _col(rows, "t_s")
    there = np.isfinite(gaps)
    return gaps[there], t[there]


def _at(ok: bool, t: np.ndarray, i: int) -> float | None:
    """A failed check's time: the row ``i`` that decided it."""
    return None if ok else float(t[i])


def _min_gap(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    gaps, t = _gaps(rows, p["role"])
    if gaps.size == 0:
        return True, None, p["ge_m"]
    i = int(gaps.argmin())
    ok = float(gaps[i]) >= p["ge_m"]
    return ok, float(gaps[i]), p["ge_m"], True, _at(ok, t, i)


_kind("min_gap_m", "smallest gap to the role >= `ge_m` (passes when the role never exists)",
      _min_gap, ROLE, Field("ge_m", "number", "smallest accepted gap", unit="m", ge=0.0),
      qualifier="role", reading=Reading("smallest gap", "m", ">=", "the role never existed"))


def _max_gap(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    gaps, t = _gaps(rows, p["role"])
    if gaps.size == 0:
        return False, None, p["le_m"]  # an upper bound claims the vehicle is there
    i = int(gaps.argmax())
    ok = float(gaps[i]) <= p["le_m"]
    return ok, float(gaps[i]), p["le_m"], True, _at(ok, t, i)


_kind("max_gap_m", "largest gap to the role, where it exists, <= `le_m`; fails when the role "
      "never exists in the window (value: largest gap)", _max_gap,
      ROLE, Field("le_m", "number", "largest accepted gap", unit="m", gt=0.0), qualifier="role",
      reading=Reading("largest gap", "m", absent="the role never existed"))


# ---------------------------------------------------------------------------- motion
def _max_jerk_windowed(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    """Largest |a(t) - a(t - window)| / window: jerk as felt over ``window_s``."""
    key = "a_host_mps2" if p["signal"] == "a_host" else "a_des_mps2"
    t, a = _col(rows, "t_s"), _col(rows, key)
    if len(t) < 2:
        return True, 0.0, p["limit_mps3"]
    dt = float(np.median(np.diff(t)))
    k = max(1, round(p["window_s"] / dt))
    if len(t) <= k:
        k = len(t) - 1
    jerks = np.abs((a[k:] - a[:-k]) / (t[k:] - t[:-k]))
    i = int(jerks.argmax())
    ok = float(jerks[i]) <= p["limit_mps3"] + 1e-9  # the command sits on the limit
    return ok, float(jerks[i]), p["limit_mps3"], True, _at(ok, t, i + k)


_kind("max_jerk_windowed", "max abs(a(t) - a(t - window)) / window <= limit (jerk averaged "
      "over the window, not sample to sample)", _max_jerk_windowed,
      Field("limit_mps3", "number", "largest accepted windowed jerk", unit="m/s^3", gt=0.0),
      Field("window_s", "number", "averaging window", default=0.5, unit="s", gt=0.0),
      Field("signal", "string", "host acceleration or the ECU's command", default="a_host",
            choices=("a_host", "a_des")),
      aliases=("max_abs_jerk",), reading=Reading("largest windowed jerk", "m/s^3"))


def _speed_bounds(p: dict[str, Any], ctx: Context) -> dict[str, Any]:
    if p["ge"] is None and p["le"] is None:
        raise ParamProblem("ge", "give ge, le or both")
    return p


def _min_speed_reading(p: Mapping[str, Any], value: float | None) -> Reading:
    """>= the lower bound, unless there is none or the upper one is the one broken."""
    above = p["le"] is not None and (p["ge"] is None or (value is not None and value > p["le"]))
    return Reading("lowest speed", "km/h", "<=" if above else ">=")


def _min_speed(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    speeds = _col(rows, "v_host_mps")
    i = int(speeds.argmin())
    v = kmh(float(speeds[i]))
    ok = (p["ge"] is None or v >= p["ge"]) and (p["le"] is None or v <= p["le"])
    limit = p["le"] if _min_speed_reading(p, v).sense == "<=" else p["ge"]
    return ok, v, limit, True, _at(ok, _col(rows, "t_s"), i)


_kind("min_speed_kmh", "the minimum host speed lies within the bounds", _min_speed,
      Field("ge", "number", "lower bound (give ge, le or both)", default=None, unit="km/h",
            ge=0.0),
      Field("le", "number", "upper bound", default=None, unit="km/h", ge=0.0),
      resolve=_speed_bounds, reading=_min_speed_reading)


def _max_speed(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    speeds = _col(rows, "v_host_mps")
    i = int(speeds.argmax())
    v = kmh(float(speeds[i]))
    ok = v <= p["le"] + 1e-9
    return ok, v, p["le"], True, _at(ok, _col(rows, "t_s"), i)


_kind("max_speed_kmh", "the maximum host speed <= `le` (value: km/h)", _max_speed,
      Field("le", "number", "largest accepted speed", unit="km/h", gt=0.0),
      reading=Reading("highest speed", "km/h"))


def _speed_within(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    errors = np.abs(kmh(_col(rows, "v_host_mps")) - p["target_kmh"])
    i = int(errors.argmax())
    ok = float(errors[i]) <= p["tol_kmh"]
    return ok, float(errors[i]), p["tol_kmh"], True, _at(ok, _col(rows, "t_s"), i)


_kind("speed_within", "abs(v - target) <= tol over the window", _speed_within,
      Field("target_kmh", "number", "target speed", unit="km/h", ge=0.0),
      Field("tol_kmh", "number", "tolerance", unit="km/h", gt=0.0),
      reading=Reading("largest speed error", "km/h"))


def _max_decel(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    a = _col(rows, "a_host_mps2")
    i = int(a.argmin())
    ok = -float(a[i]) <= p["limit_mps2"]
    return ok, -float(a[i]), p["limit_mps2"], True, _at(ok, _col(rows, "t_s"), i)


_kind("max_decel", "the host's deceleration (`a_host`) never exceeds it", _max_decel,
      Field("limit_mps2", "number", "largest accepted deceleration", unit="m/s^2", gt=0.0),
      reading=Reading("largest deceleration", "m/s^2"))


def _max_accel(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    a = _col(rows, "a_host_mps2")
    i = int(a.argmax())
    ok = float(a[i]) <= p["limit_mps2"]
    return ok, float(a[i]), p["limit_mps2"], True, _at(ok, _col(rows, "t_s"), i)


_kind("max_accel", "the host's acceleration (`a_host`) never exceeds it", _max_accel,
      Field("limit_mps2", "number", "largest accepted acceleration", unit="m/s^2", gt=0.0),
      reading=Reading("largest acceleration", "m/s^2"))


# ---------------------------------------------------------------------------- lanes
def _lane_change_completed(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    lane0 = int(_f(rows[0], "lane_index"))
    done = _first(rows, lambda r: r["lc_phase"] == "done" and int(_f(r, "lane_index")) != lane0)
    intent = _intent(rows)
    t0 = _f(intent, "t_s") if intent is not None else _f(rows[0], "t_s")
    deadline = None if p["within_s"] is None else t0 + p["within_s"]
    if done is None:
        return False, None, p["within_s"], True, deadline
    took = _f(done, "t_s") - t0
    ok = p["within_s"] is None or took <= p["within_s"] + 1e-9
    return ok, took, p["within_s"], True, None if ok else deadline


_kind("lane_change_completed", "`lc_phase` reaches \"done\" in a new lane (within the time "
      "after the intent)", _lane_change_completed,
      Field("within_s", "number", "longest accepted time", default=None, unit="s", gt=0.0),
      reading=Reading("time from the turn signal to done", "s",
                      absent="the lane change never completed"))


def _lane_unchanged(rows: Sequence[Row], _p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    lanes = _col(rows, "lane_index")
    moved = np.abs(lanes - lanes[0])
    dev = float(moved.max())
    i = int(np.argmax(moved > 0))  # the first row in another lane
    return dev == 0.0, dev, 0.0, True, _at(dev == 0.0, _col(rows, "t_s"), i)


_kind("lane_unchanged", "the host's lane index never changes", _lane_unchanged,
      reading=Reading("lanes away from the first"))


# ---------------------------------------------------------------------------- faults
def _after(rows: Sequence[Row], at_s: float) -> tuple[Row | None, list[Row]]:
    """(last row before ``at_s`` or None, rows from ``at_s`` on)."""
    before = [r for r in rows if _f(r, "t_s") < at_s - 1e-9]
    return (before[-1] if before else None), [r for r in rows if _f(r, "t_s") >= at_s - 1e-9]


def _fault_ref(p: dict[str, Any], ctx: Context) -> Any:
    if p["fault"] >= len(ctx.faults):
        raise ParamProblem("fault", f"no [[faults]] entry {p['fault']} (the scenario has "
                           f"{len(ctx.faults)})")
    return ctx.faults[p["fault"]]


def _resolve_detected(p: dict[str, Any], ctx: Context) -> dict[str, Any]:
    f = _fault_ref(p, ctx)
    bit = ECU_CONSUMED.index(f.message) if f.message in ECU_CONSUMED else None
    return {**p, "at_s": f.at_s, "bit": bit, "spoof": f.kind is FaultKind.SPOOF}


def _fault_detected(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    """Latency from the fault's start to the first ECU diagnostics change it caused: more
    rejected frames, the target's INPUT_VALID bit cleared, or (spoof) more spoofed frames."""
    base, after = _after(rows, p["at_s"])
    rejects0 = _f(base, "ecu_rejects") if base is not None else 0.0
    spoofed0 = _f(base, "ecu_spoofed") if base is not None else 0.0
    bit = p["bit"]
    was_valid = bit is not None and base is not None and int(_f(base, "ecu_input_valid")) >> bit & 1

    def seen(r: Row) -> bool:
        if p["spoof"]:
            return _f(r, "ecu_spoofed") > spoofed0
        lost = bool(was_valid) and not int(_f(r, "ecu_input_valid")) >> bit & 1
        return _f(r, "ecu_rejects") > rejects0 or lost

    return _delay(after, p["at_s"], seen, p["within_s"])


FAULT = Field("fault", "integer", "index into `[[faults]]`", default=0, ge=0)
_kind("fault_detected", "from the fault's start, the ECU's diagnostics (trace columns "
      "`ecu_rejects`, `ecu_input_valid`, `ecu_spoofed`) change within `within_s` (value: "
      "latency)", _fault_detected,
      FAULT, Field("within_s", "number", "longest accepted latency", unit="s", gt=0.0),
      resolve=_resolve_detected,
      reading=Reading("detection latency", "s", absent="the ECU's diagnostics never showed it"))


def _resolve_degraded(p: dict[str, Any], ctx: Context) -> dict[str, Any]:
    f = _fault_ref(p, ctx)
    return {**p, "at_s": f.at_s, "mask": int(Degraded[p["flag"].upper()])}


def _degraded(rows: Sequence[Row], p: Mapping[str, Any], ctx: JudgeContext) -> Any:
    """Latency from the fault's start to the ECU reporting the Degraded flag."""
    _, after = _after(rows, p["at_s"])
    return _delay(after, p["at_s"], lambda r: int(_f(r, "degraded")) & p["mask"] != 0,
                  p["within_s"])


_kind("degraded", "the ECU reports that `Degraded` bit (ECU_STATUS.DEGRADED) within "
      "`within_s` of the fault's start (value: latency)", _degraded,
      FAULT, Field("flag", "string", "the Degraded bit", choices=DEGRADED_NAMES),
      Field("within_s", "number", "longest accepted latency", unit="s", gt=0.0),
      resolve=_resolve_degraded, qualifier="flag",
      reading=Reading("latency", "s", absent="the ECU never reported the flag"))


# the product kinds judged on every run register themselves too
from hil.judge import aeb as _aeb  # noqa: E402, F401
from hil.judge import drive as _drive  # noqa: E402, F401

# ---------------------------------------------------------------------------- evaluation
MANOEUVRE_PHASES = frozenset({"intent", "steering", "crossed"})


def _window(rows: Sequence[Row], e: Expectation) -> list[Row]:
    """Rows within [from_s, to_s]; with ``during = "manoeuvre"`` only those of a lane change
    in progress (signal on until completion or abort), when the roles mean what eq. 11 says."""
    lo = -math.inf if e.from_s is None else e.from_s - 1e-9
    hi = math.inf if e.to_s is None else e.to_s + 1e-9
    return [r for r in rows if lo <= _f(r, "t_s") <= hi
            and (e.during is None or r["lc_phase"] in MANOEUVRE_PHASES)]


def _num(x: Any) -> float | None:
    return None if x is None else float(x)


def judge(expectations: Sequence[Expectation], rows: Sequence[Row],
          params: Params) -> tuple[list[CheckResult], dict[str, dict[str, Any]]]:
    """(results in order, one line per part of multi-part kinds; the summary blocks of the
    multi-part kinds by kind name, the first expectation of a kind)."""
    ctx = JudgeContext(params)
    results: list[CheckResult] = []
    blocks: dict[str, dict[str, Any]] = {}
    for e in expectations:
        window = _window(rows, e)
        if not window:
            results.append(CheckResult(e.name, False, None, None, why="no rows in its window"))
            continue
        kind = KINDS[e.kind]
        out = kind.check(window, e.params, ctx)
        if isinstance(out, Report):
            blocks.setdefault(e.kind, out.detail)
            results += [p.reading.result(f"{e.name}.{p.part}", bool(p.passed), _num(p.value),
                                         _num(p.limit), was_judged(p.passed, p.value),
                                         None if p.passed else _num(p.at_s))
                        for p in out.parts]
            continue
        # a fourth item: judged, said by the check; a fifth: when a failed check went wrong
        passed, value, limit, *more = out
        value = _num(value)
        judged = more[0] if more else was_judged(passed, value)
        at = more[1] if len(more) > 1 and not passed else None
        results.append(kind.reading_for(e.params, value).result(
            e.name, bool(passed), value, _num(limit), judged, _num(at)))
    return results, blocks


def evaluate(expectations: Sequence[Expectation], rows: Sequence[Row],
             params: Params) -> list[CheckResult]:
    """One result per expectation (per part of a multi-part kind), in order, judged with the
    run's controller parameters."""
    return judge(expectations, rows, params)[0]


def measure(kind: str, rows: Sequence[Row], params: Params) -> dict[str, Any]:
    """The summary block of a multi-part kind at its default limits, over all rows (for a
    default kind the scenario opted out of: reported, not judged)."""
    k = KINDS[kind]
    out = k.check(rows, k.defaults(), JudgeContext(params))
    return dict(out.detail) if isinstance(out, Report) else {}
