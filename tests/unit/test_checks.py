"""Expectations -> results on synthetic trace rows with hand-computed values."""

from __future__ import annotations

import math
from typing import Any

import pytest

from hil.judge.expectations import Expectation, evaluate
from hil.judge.registry import KINDS, kind_names
from lcacc_ecu.core.params import Params

NAN = math.nan


def rows(n: int = 11, **cols: Any) -> list[dict[str, Any]]:
    """n rows at 0.1 s; each column a constant or a per-row list."""
    base = {"v_host_mps": 20.0, "a_host_mps2": 0.0, "a_des_mps2": 0.0, "lane_index": 0.0,
            "turn_signal": 0.0, "warning": 0.0, "collision": 0.0, "mode": "ACC",
            "lc_phase": "none", "gap_lo_m": NAN, "v_lo_mps": NAN, "gap_ro_m": NAN,
            "v_ro_mps": NAN}
    base.update(cols)
    out = []
    for i in range(n):
        r = {k: (v[i] if isinstance(v, list) else v) for k, v in base.items()}
        r["t_s"] = round(0.1 * i, 10)
        out.append(r)
    return out


def one(kind: str, data: list[dict[str, Any]], from_s=None, to_s=None, **params: Any):
    (res,) = evaluate([Expectation(kind, kind, params, from_s, to_s)], data, P)
    return res


P = Params()


def test_every_kind_has_a_check_and_old_names_still_resolve() -> None:
    assert all(callable(k.check) for k in KINDS.values())
    assert {"warning_within_s", "no_warning", "max_abs_jerk"} <= set(kind_names())


def test_no_collision_counts_colliding_rows() -> None:
    assert one("no_collision", rows()).passed
    r = one("no_collision", rows(collision=[0.0] * 9 + [1.0, 1.0]))
    assert not r.passed and r.value == 2.0 and r.limit == 0.0


def within(data: list[dict[str, Any]], within_s: float):
    return one("warning_within", data, within_s=within_s, after_s=None)


def test_warning_within_measures_from_the_intent() -> None:
    sig = [0.0] * 3 + [1.0] * 8  # intent at 0.3 s
    warn = [0.0] * 6 + [1.0] * 5  # warning at 0.6 s
    r = within(rows(turn_signal=sig, warning=warn), within_s=0.5)
    assert r.passed and r.value == pytest.approx(0.3) and r.limit == 0.5
    assert not within(rows(turn_signal=sig, warning=warn), within_s=0.2).passed
    assert within(rows(turn_signal=sig), within_s=1.0).value is None
    assert not within(rows(warning=warn), within_s=1.0).passed  # no intent


def test_mode_checks() -> None:
    modes = ["OFF", "ACC", "ACC", "LCACC", "LCACC", "ACC", "CC", "ACC", "ACC", "ACC", "ACC"]
    data = rows(mode=modes)
    assert one("mode_sequence", data, modes=("ACC", "LCACC", "CC")).passed
    r = one("mode_sequence", data, modes=("LCACC", "OFF"))
    assert not r.passed and (r.value, r.limit) == (1.0, 2.0)
    assert one("no_lcacc", data).value == 2.0
    assert one("mode_never", data, mode="FAULT").passed
    assert one("no_lcacc", data, from_s=0.55).passed  # window after the LCACC rows


def test_min_gap_ge_safe_uses_the_follower_speed_and_eq11_by_default() -> None:
    # Lo: gap 30 m, H 20 m/s, Lo 15 m/s. THW 1.0: safe 20 m -> margin 10 m
    data = rows(gap_lo_m=30.0, v_lo_mps=15.0)
    r = one("min_gap_ge_safe", data, role="lo", thw_s=1.0, ttc_s=None)
    assert r.passed and r.value == pytest.approx(10.0)
    # eq. 11 with the params (CSVA 1.41 s, 8.41 s): max(28.2, 42.05) = 42.05 -> -12.05
    r = one("min_gap_ge_safe", data, role="lo", thw_s=None, ttc_s=None)
    assert not r.passed and r.value == pytest.approx(30.0 - 8.41 * 5.0)
    # Ro behind at 25 m/s, 20 m back: THW on Ro's own speed: 1.0 * 25 = 25 -> -5
    data = rows(gap_ro_m=20.0, v_ro_mps=25.0)
    r = one("min_gap_ge_safe", data, role="ro", thw_s=1.0, ttc_s=None)
    assert r.value == pytest.approx(-5.0) and not r.passed
    # absent role (NaN throughout): nothing to violate
    assert one("min_gap_ge_safe", rows(), role="ro", thw_s=1.0, ttc_s=None).passed


def test_min_gap_m_ignores_absent_rows() -> None:
    gaps = [NAN] * 5 + [12.0, 8.0, 9.0, NAN, NAN, NAN]
    r = one("min_gap_m", rows(gap_lo_m=gaps), role="lo", ge_m=5.0)
    assert r.passed and r.value == 8.0


def test_max_abs_jerk_over_a_window() -> None:
    acc = [0.0] * 5 + [1.0] * 6  # a step of 1 m/s^2 between 0.4 and 0.5 s
    r = one("max_jerk_windowed", rows(a_host_mps2=acc), limit_mps3=3.0, window_s=0.2,
            signal="a_host")
    assert r.value == pytest.approx(5.0) and not r.passed  # 1 m/s^2 over 0.2 s
    r = one("max_jerk_windowed", rows(a_des_mps2=acc), limit_mps3=3.0, window_s=0.5,
            signal="a_des")
    assert r.value == pytest.approx(2.0) and r.passed


def test_speed_checks_in_kmh() -> None:
    v = [20.0, 19.0, 18.0, 17.5, 18.0, 19.0, 20.0, 20.0, 20.0, 20.0, 20.0]
    r = one("min_speed_kmh", rows(v_host_mps=v), ge=60.0, le=None)
    assert r.passed and r.value == pytest.approx(63.0)
    assert not one("min_speed_kmh", rows(v_host_mps=v), ge=None, le=60.0).passed
    r = one("speed_within", rows(v_host_mps=v), from_s=0.6, target_kmh=72.0, tol_kmh=0.5)
    assert r.passed and r.value == pytest.approx(0.0, abs=1e-9)
    assert not one("speed_within", rows(v_host_mps=v), target_kmh=72.0, tol_kmh=5.0).passed


def test_lane_change_checks() -> None:
    sig = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    lanes = [0.0] * 4 + [1.0] * 7
    phase = ["none", "intent", "steering", "steering", "crossed", "crossed"] + ["done"] * 5
    data = rows(turn_signal=sig, lane_index=lanes, lc_phase=phase)
    r = one("lane_change_completed", data, within_s=0.5)
    assert r.passed and r.value == pytest.approx(0.5)
    assert not one("lane_change_completed", data, within_s=0.4).passed
    assert not one("lane_unchanged", data).passed
    aborted = rows(turn_signal=sig, lc_phase=["none", "intent", "steering"] + ["aborted"] * 8)
    assert one("lane_unchanged", aborted).passed
    assert not one("lane_change_completed", aborted, within_s=None).passed


def test_max_decel_and_empty_windows() -> None:
    r = one("max_decel", rows(a_host_mps2=[0.0] * 10 + [-4.0]), limit_mps2=3.0)
    assert not r.passed and r.value == 4.0
    r = one("no_collision", rows(), from_s=5.0)  # no rows at all: cannot pass
    assert not r.passed and r.value is None


def test_during_manoeuvre_keeps_only_rows_of_a_lane_change_in_progress():
    from hil.judge.expectations import Expectation, evaluate

    rows = []
    for i, (phase, gap) in enumerate([("none", 1.0), ("intent", 40.0), ("steering", 35.0),
                                      ("crossed", 30.0), ("done", 0.0)]):
        rows.append({"t_s": i * 0.05, "lc_phase": phase, "gap_rd_m": gap, "v_rd_mps": 20.0})
    e = Expectation("min_gap_m", "rd", {"role": "rd", "ge_m": 25.0}, during="manoeuvre")
    (result,) = evaluate([e], rows, P)
    assert result.passed and result.value == 30.0  # the 1 m before and 0 m after are outside
    (everything,) = evaluate([Expectation("min_gap_m", "rd", {"role": "rd", "ge_m": 25.0})],
                             rows, P)
    assert not everything.passed and everything.value == 0.0
