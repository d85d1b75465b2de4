"""Run results from the per-cycle trace: the metrics of ``summary.json``, and its shape.

Pure functions over trace rows (dicts with the plant's truth columns plus the ECU columns),
so they are tested on synthetic traces and reused by ``lcacc compare``. :class:`RunSummary`
is summary.json's one definition: the launcher and the in-process run build it, mypy checks
every key they write or read, and a test holds a real run's file to it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, TypedDict

import numpy as np

from hil.trace import Row
from lcacc_ecu.units import kmh

ROLES = ("lo", "ld", "ro", "rd")




class TraceMetrics(TypedDict):
    """The trace-derived part of summary.json (:func:`trace_metrics`); None: no trace."""

    collision: bool
    min_gap_m: dict[str, float | None]  # per role (lo, ld, ro, rd); None: never present
    max_accel_mps2: float | None
    min_accel_mps2: float | None
    max_abs_jerk_step_mps3: float | None
    max_abs_jerk_cmd_step_mps3: float | None
    min_speed_kmh: float | None
    lane_change: dict[str, Any]  # lane_change_events
    modes: list[list[Any]]  # mode_transitions: [[t, mode], ...]


class FrameCounts(TypedDict):
    sent: int  # by the ECU
    received: int  # accepted by the ECU's receive checks
    rejected: int
    on_bus: int  # every frame the launcher saw


class _RunFacts(TraceMetrics):
    """What every summary.json holds (:class:`RunSummary` adds what is set at the end)."""

    scenario: str
    ecu: str  # ours | external
    controller: str | None  # lcacc | acc; None: an external device
    profile: str
    clock: str
    interface: str | None
    channel: str | None  # "embedded": the run's own bus
    sim_time_s: float
    wall_time_s: float
    realtime_factor: float | None
    realtime_factor_loop: float | None  # the stepping loop alone
    ecu_cycles: int
    security: dict[str, Any]
    # the product checks judged on every run (hil/judge/drive.py, aeb.py); None: no trace
    iso15622: dict[str, Any] | None
    comfort: dict[str, Any] | None
    time_gap: dict[str, Any] | None
    aeb: dict[str, Any] | None
    opted_out: list[dict[str, str]]
    ecu_compute_us: dict[str, Any]
    ecu_lateness_us: dict[str, Any]
    ecu_lateness_hist_ms: Any
    ecu_period_mean_ms: float | None
    deadline_misses: int
    plant_lateness_us: dict[str, Any]
    plant_lateness_hist_ms: Any
    plant_period_mean_ms: float | None
    plant_deadline_misses: int | None
    rt: dict[str, Any]  # ecu, plant (and bus): the --rt state each applied
    frames: FrameCounts
    plant: dict[str, Any]  # plant.json as the plant wrote it
    watchdog: dict[str, Any] | None
    faults: list[dict[str, Any]]
    spoofed: Any
    device: dict[str, Any] | None  # --ecu external: the device's health and identification
    checks: list[dict[str, Any]]  # hil.judge.expectations.CheckResult fields
    completed: bool
    error: str | None
    passed: bool


class RunSummary(_RunFacts, total=False):
    """summary.json of one run (``lcacc run``, in-process or two processes). The keys below
    are set once the run is over, some only by one kind of run (``total=False`` rather
    than NotRequired: it holds at run time too, where the tests read the key sets)."""

    interrupted: str | None  # the signal that stopped it
    bus_log: dict[str, Any]  # how the bus logs are stamped (two processes)
    report: str | None  # report.html, when drawn
    report_error: str
    hold: dict[str, Any]  # --hold: how long and how it ended
    inproc: bool


def _column(rows: Sequence[Row], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows], dtype=float)


def _finite_min(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite.min()) if finite.size else None


def max_abs_jerk_step(t: np.ndarray, a: np.ndarray) -> float:
    """Largest |da/dt| between consecutive samples (one trace step, 50 ms): the raw jerk,
    unlike the averaged jerks of the ``max_jerk_windowed`` and ``iso15622`` checks."""
    if len(t) < 2:
        return 0.0
    dt = np.diff(t)
    ok = dt > 0
    if not ok.any():
        return 0.0
    return float(np.max(np.abs(np.diff(a)[ok] / dt[ok])))


def mode_transitions(rows: Sequence[Row]) -> list[list[Any]]:
    """[[t, mode], ...] each time the mode changes, starting with the first row's mode."""
    out: list[list[Any]] = []
    for r in rows:
        if not out or out[-1][1] != r["mode"]:
            out.append([round(float(r["t_s"]), 3), r["mode"]])
    return out


def _first_time(rows: Sequence[Row], pred) -> float | None:
    for r in rows:
        if pred(r):
            return round(float(r["t_s"]), 3)
    return None


def lane_change_events(rows: Sequence[Row]) -> dict[str, Any]:
    """Intent, warning, steering start, line crossing and completion of the first manoeuvre."""
    intent = _first_time(rows, lambda r: int(r["turn_signal"]) != 0)
    after = [r for r in rows if intent is not None and float(r["t_s"]) >= intent]
    lane0 = int(rows[0]["lane_index"]) if rows else 0
    return {
        "intent_s": intent,
        "warning": any(int(r["warning"]) for r in after),
        "start_s": _first_time(after, lambda r: r["lc_phase"] in ("steering", "crossed", "done")),
        "cross_s": _first_time(after, lambda r: int(r["lane_index"]) != lane0),
        "done_s": _first_time(after, lambda r: r["lc_phase"] == "done"),
    }


def trace_metrics(rows: Sequence[Row]) -> TraceMetrics:
    """The trace-derived part of the summary."""
    if not rows:
        return {
            "collision": False,
            "min_gap_m": dict.fromkeys(ROLES),
            "max_accel_mps2": None,
            "min_accel_mps2": None,
            "max_abs_jerk_step_mps3": None,
            "max_abs_jerk_cmd_step_mps3": None,
            "min_speed_kmh": None,
            "lane_change": lane_change_events(rows),
            "modes": [],
        }
    t = _column(rows, "t_s")
    a = _column(rows, "a_host_mps2")
    return {
        "collision": any(bool(int(r["collision"])) for r in rows),
        "min_gap_m": {
            role: (None if (m := _finite_min(_column(rows, f"gap_{role}_m"))) is None
                   else round(m, 3))
            for role in ROLES
        },
        "max_accel_mps2": round(float(a.max()), 3),
        "min_accel_mps2": round(float(a.min()), 3),
        "max_abs_jerk_step_mps3": round(max_abs_jerk_step(t, a), 3),
        "max_abs_jerk_cmd_step_mps3": round(max_abs_jerk_step(t, _column(rows, "a_des_mps2")),
                                            3),
        "min_speed_kmh": round(kmh(float(_column(rows, "v_host_mps").min())), 3),
        "lane_change": lane_change_events(rows),
        "modes": mode_transitions(rows),
    }


def clean_json(value: Any) -> Any:
    """NaN/inf -> None recursively, so summary.json is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: clean_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean_json(v) for v in value]
    if isinstance(value, np.generic):
        return clean_json(value.item())
    return value
