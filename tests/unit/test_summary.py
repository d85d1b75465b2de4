"""Summary metrics on synthetic traces with known answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hil.analysis.summary import (
    clean_json,
    lane_change_events,
    max_abs_jerk_step,
    mode_transitions,
    trace_metrics,
)


def row(t, **kw):
    base = {
        "t_s": t, "v_host_mps": 20.0, "a_host_mps2": 0.0, "a_des_mps2": 0.0, "lane_index": 0,
        "turn_signal": 0, "lc_phase": "none", "warning": 0, "collision": 0, "mode": "ACC",
        "gap_lo_m": 30.0, "gap_ld_m": math.nan, "gap_ro_m": 25.0, "gap_rd_m": math.nan,
    }
    base.update(kw)
    return base


def test_jerk_is_the_largest_slope_of_acceleration():
    t = np.array([0.0, 0.05, 0.10, 0.15])
    a = np.array([0.0, 0.1, 0.3, 0.3])
    assert max_abs_jerk_step(t, a) == pytest.approx(4.0)  # 0.2 m/s^2 in 50 ms


def test_modes_list_only_transitions():
    rows = [row(0.0, mode="CC"), row(0.05, mode="ACC"), row(0.1, mode="ACC"),
            row(0.15, mode="LCACC"), row(0.2, mode="ACC")]
    assert mode_transitions(rows) == [[0.0, "CC"], [0.05, "ACC"], [0.15, "LCACC"], [0.2, "ACC"]]


def test_lane_change_events_in_order():
    rows = [row(0.0), row(1.0, turn_signal=1, lc_phase="intent"),
            row(1.5, turn_signal=1, lc_phase="intent", warning=1),
            row(2.0, turn_signal=1, lc_phase="steering"),
            row(3.0, turn_signal=1, lc_phase="crossed", lane_index=1),
            row(5.0, turn_signal=0, lc_phase="done", lane_index=1)]
    assert lane_change_events(rows) == {
        "intent_s": 1.0, "warning": True, "start_s": 2.0, "cross_s": 3.0, "done_s": 5.0}


def test_no_intent_means_no_lane_change_times():
    ev = lane_change_events([row(0.0), row(0.05, warning=1)])
    assert ev == {"intent_s": None, "warning": False, "start_s": None, "cross_s": None,
                  "done_s": None}


def test_trace_metrics_min_gaps_absent_roles_are_none_and_speed_in_kmh():
    rows = [row(0.0, gap_lo_m=30.0, v_host_mps=20.0, a_host_mps2=-1.0),
            row(0.05, gap_lo_m=12.5, v_host_mps=10.0, a_host_mps2=0.5)]
    m = trace_metrics(rows)
    assert m["min_gap_m"] == {"lo": 12.5, "ld": None, "ro": 25.0, "rd": None}
    assert m["min_speed_kmh"] == pytest.approx(36.0)
    assert (m["min_accel_mps2"], m["max_accel_mps2"]) == (-1.0, 0.5)
    assert m["max_abs_jerk_step_mps3"] == pytest.approx(30.0)
    assert m["collision"] is False


def test_strict_json():
    text = json.dumps(clean_json({"a": math.nan, "b": [math.inf, 1.0], "c": np.float64(2.0)}),
                      allow_nan=False)
    assert json.loads(text) == {"a": None, "b": [None, 1.0], "c": 2.0}
