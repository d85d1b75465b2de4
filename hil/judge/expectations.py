"""Scenario expectations -> pass/fail results over the run's trace rows.

Rows are the plant's truth columns (``hil.simulation.TRUTH_COLUMNS``) plus the ECU columns the
plant node adds (``mode``, ``a_des_mps2``, ``warning``, ...); numbers may arrive as floats (from
the CSV trace) and ``mode``/``lc_phase`` as strings. Each check returns the measured ``value``
and the ``limit`` it was held against, so a summary shows by how much a run passed or failed.
A check over an empty window fails (nothing was shown).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lcacc_ecu.core.params import Params

Row = Mapping[str, Any]
LEADERS = ("lo", "ld")


@dataclass(frozen=True)
class Expectation:
    """One pass/fail check of the run; ``params`` as validated for its ``kind``."""

    kind: str
    name: str
    params: Mapping[str, Any] = field(default_factory=dict)
    from_s: float | None = None
    to_s: float | None = None
    during: str | None = None  # "manoeuvre": only rows of a lane change in progress


@dataclass
class CheckResult:
    """Outcome of one expectation."""

    name: str
    passed: bool
    value: float | None
    limit: float | None


def _f(row: Row, key: str) -> float:
    return float(row[key])


def _col(rows: Sequence[Row], key: str) -> np.ndarray:
    return np.array([_f(r, key) for r in rows], dtype=float)


def _first(rows: Sequence[Row], pred: Callable[[Row], bool]) -> Row | None:
    return next((r for r in rows if pred(r)), None)


def _intent(rows: Sequence[Row]) -> Row | None:
    return _first(rows, lambda r: int(_f(r, "turn_signal")) != 0)


def _count(rows: Sequence[Row], pred: Callable[[Row], bool]) -> tuple[bool, float, float]:
    n = sum(1 for r in rows if pred(r))
    return n == 0, float(n), 0.0


def _warning_within(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
    intent = _intent(rows)
    if intent is None:
        return False, None, p["within_s"]
    t0 = _f(intent, "t_s")
    warn = _first(rows, lambda r: _f(r, "t_s") >= t0 and int(_f(r, "warning")) != 0)
    if warn is None:
        return False, None, p["within_s"]
    delay = _f(warn, "t_s") - t0
    return delay <= p["within_s"] + 1e-9, delay, p["within_s"]


def _mode_sequence(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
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


def _safe_gap_margin(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
    """min over time of gap - max(thw * v_follower, ttc * closing speed), where the role exists.

    Without ``thw_s`` the paper's eq. 11 with the parameter set's THW and TTC is used.
    """
    role = p["role"]
    safety = Params().safety
    thw = p["thw_s"] if p["thw_s"] is not None else getattr(safety, f"thw_{role}")
    ttc = p["ttc_s"]
    if p["thw_s"] is None and ttc is None:
        ttc = getattr(safety, f"ttc_{role}")
    margins = []
    for r in rows:
        gap, v_h, v_x = _f(r, f"gap_{role}_m"), _f(r, "v_host_mps"), _f(r, f"v_{role}_mps")
        if not math.isfinite(gap):
            continue
        follower, closing = (v_h, v_h - v_x) if role in LEADERS else (v_x, v_x - v_h)
        safe = max(thw * follower, (ttc or 0.0) * closing)
        margins.append(gap - safe)
    if not margins:
        return True, None, 0.0  # the role never existed: no gap to violate
    worst = min(margins)
    return worst >= 0.0, worst, 0.0


def _min_gap(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
    gaps = _col(rows, f"gap_{p['role']}_m")
    gaps = gaps[np.isfinite(gaps)]
    if gaps.size == 0:
        return True, None, p["ge_m"]
    return float(gaps.min()) >= p["ge_m"], float(gaps.min()), p["ge_m"]


def _max_abs_jerk(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
    """Largest |a(t) - a(t - window)| / window: jerk as felt over ``window_s``."""
    key = "a_host_mps2" if p["signal"] == "a_host" else "a_des_mps2"
    t, a = _col(rows, "t_s"), _col(rows, key)
    if len(t) < 2:
        return True, 0.0, p["limit_mps3"]
    dt = float(np.median(np.diff(t)))
    k = max(1, round(p["window_s"] / dt))
    if len(t) <= k:
        k = len(t) - 1
    jerk = float(np.max(np.abs((a[k:] - a[:-k]) / (t[k:] - t[:-k]))))
    return jerk <= p["limit_mps3"] + 1e-9, jerk, p["limit_mps3"]  # command sits on the limit


def _min_speed(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
    v = float(_col(rows, "v_host_mps").min()) * 3.6
    ok = (p["ge"] is None or v >= p["ge"]) and (p["le"] is None or v <= p["le"])
    return ok, v, p["ge"] if p["ge"] is not None else p["le"]


def _speed_within(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
    err = float(np.max(np.abs(_col(rows, "v_host_mps") * 3.6 - p["target_kmh"])))
    return err <= p["tol_kmh"], err, p["tol_kmh"]


def _lane_change_completed(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
    lane0 = int(_f(rows[0], "lane_index"))
    done = _first(rows, lambda r: r["lc_phase"] == "done" and int(_f(r, "lane_index")) != lane0)
    intent = _intent(rows)
    if done is None:
        return False, None, p["within_s"]
    took = _f(done, "t_s") - (_f(intent, "t_s") if intent is not None else _f(rows[0], "t_s"))
    ok = p["within_s"] is None or took <= p["within_s"] + 1e-9
    return ok, took, p["within_s"]


def _lane_unchanged(rows: Sequence[Row], _p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
    lanes = _col(rows, "lane_index")
    dev = float(np.max(np.abs(lanes - lanes[0])))
    return dev == 0.0, dev, 0.0


def _max_decel(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
    decel = -float(_col(rows, "a_host_mps2").min())
    return decel <= p["limit_mps2"], decel, p["limit_mps2"]


def _after(rows: Sequence[Row], at_s: float) -> tuple[Row | None, list[Row]]:
    """(last row before ``at_s`` or None, rows from ``at_s`` on)."""
    before = [r for r in rows if _f(r, "t_s") < at_s - 1e-9]
    return (before[-1] if before else None), [r for r in rows if _f(r, "t_s") >= at_s - 1e-9]


def _fault_detected(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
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

    hit = _first(after, seen)
    if hit is None:
        return False, None, p["within_s"]
    latency = _f(hit, "t_s") - p["at_s"]
    return latency <= p["within_s"] + 1e-9, latency, p["within_s"]


def _degraded(rows: Sequence[Row], p: Mapping[str, Any]) -> tuple[bool, Any, Any]:
    """Latency from the fault's start to the ECU reporting the Degraded flag."""
    _, after = _after(rows, p["at_s"])
    hit = _first(after, lambda r: int(_f(r, "degraded")) & p["mask"] != 0)
    if hit is None:
        return False, None, p["within_s"]
    latency = _f(hit, "t_s") - p["at_s"]
    return latency <= p["within_s"] + 1e-9, latency, p["within_s"]


_CHECKS: dict[str, Callable[[Sequence[Row], Mapping[str, Any]], tuple[bool, Any, Any]]] = {
    "no_collision": lambda rows, p: _count(rows, lambda r: bool(int(_f(r, "collision")))),
    "warning_within_s": _warning_within,
    "no_warning": lambda rows, p: _count(rows, lambda r: int(_f(r, "warning")) != 0),
    "no_lcacc": lambda rows, p: _count(rows, lambda r: r["mode"] == "LCACC"),
    "mode_never": lambda rows, p: _count(rows, lambda r: r["mode"] == p["mode"]),
    "mode_sequence": _mode_sequence,
    "min_gap_ge_safe": _safe_gap_margin,
    "min_gap_m": _min_gap,
    "max_abs_jerk": _max_abs_jerk,
    "min_speed_kmh": _min_speed,
    "speed_within": _speed_within,
    "lane_change_completed": _lane_change_completed,
    "lane_unchanged": _lane_unchanged,
    "max_decel": _max_decel,
    "fault_detected": _fault_detected,
    "degraded": _degraded,
}


MANOEUVRE_PHASES = frozenset({"intent", "steering", "crossed"})


def _window(rows: Sequence[Row], e: Expectation) -> list[Row]:
    """Rows within [from_s, to_s]; with ``during = "manoeuvre"`` only those of a lane change
    in progress (signal on until completion or abort), when the roles mean what eq. 11 says."""
    lo = -math.inf if e.from_s is None else e.from_s - 1e-9
    hi = math.inf if e.to_s is None else e.to_s + 1e-9
    return [r for r in rows if lo <= _f(r, "t_s") <= hi
            and (e.during is None or r["lc_phase"] in MANOEUVRE_PHASES)]


def evaluate(expectations: Sequence[Expectation], rows: Sequence[Row]) -> list[CheckResult]:
    """One result per expectation, in order."""
    results = []
    for e in expectations:
        window = _window(rows, e)
        if not window:
            results.append(CheckResult(e.name, False, None, None))
            continue
        passed, value, limit = _CHECKS[e.kind](window, e.params)
        results.append(CheckResult(
            e.name, bool(passed),
            None if value is None else float(value),
            None if limit is None else float(limit),
        ))
    return results
