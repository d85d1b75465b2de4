"""hil.analysis.metrics on synthetic traces with hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.analysis import metrics as m

DT = 0.05


def grid(t_end: float = 10.0) -> np.ndarray:
    return np.round(np.arange(0.0, t_end + DT / 2, DT), 10)


def test_adjustment_start_leaves_band_around_pre_trigger_value() -> None:
    t = grid()
    x = np.where(t < 3.0, 0.0, -0.3 * (t - 3.0))  # |x| > 0.1 from t = 3.333 on
    assert m.adjustment_start(t, x, 3.0, 0.1) == pytest.approx(3.35)


def test_adjustment_start_uses_the_baseline_not_zero() -> None:
    t = grid()
    x = np.where(t < 4.0, 0.5, 0.7)
    assert m.baseline(t, x, 4.0) == pytest.approx(0.5)
    assert m.adjustment_start(t, x, 4.0, 0.1) == pytest.approx(4.0)
    assert m.adjustment_start(t, x, 4.0, 0.3) is None  # a 0.2 step stays inside 0.3


def test_adjustment_end_and_duration_need_the_settle_time() -> None:
    t = grid()
    x = np.zeros_like(t)
    x[(t >= 2.0) & (t < 5.0)] = -1.0
    adj = m.adjustment(t, x, 1.0, band=0.1, settle_s=2.0)
    assert adj.start_s == pytest.approx(2.0)
    assert adj.end_s == pytest.approx(5.0)
    assert adj.duration_s == pytest.approx(3.0)
    x[(t >= 5.5) & (t < 6.0)] = -1.0  # back inside for only 0.5 s: not settled yet
    assert m.adjustment(t, x, 1.0, 0.1, 2.0).end_s == pytest.approx(6.0)


def test_adjustment_without_response_has_no_duration() -> None:
    t = grid()
    adj = m.adjustment(t, np.zeros_like(t), 1.0, 0.1, 2.0)
    assert adj.start_s is None and adj.duration_s is None


def test_trough_minimum_and_mean_slope_from_window_start() -> None:
    t = grid()
    v = np.where(t <= 5.0, 20.0 - 0.5 * np.maximum(t - 1.0, 0.0), 18.0 + 0.2 * (t - 5.0))
    tr = m.trough(t, v, 1.0, 10.0)
    assert tr is not None
    assert tr.t_s == pytest.approx(5.0)
    assert tr.v_mps == pytest.approx(18.0)
    assert tr.slope_mps2 == pytest.approx(-0.5)


def test_peaks_in_window_only() -> None:
    t = grid()
    x = np.sin(t)
    assert m.peak_max(t, x, 0.0, 1.0) == pytest.approx(math.sin(1.0))
    assert m.peak_min(t, x, 4.0, 5.0) == pytest.approx(math.sin(4.7), abs=1e-3)
    assert m.peak_abs(t, -3.0 * x, 0.0, 1.0) == pytest.approx(3 * math.sin(1.0))
    assert m.peak_max(t, x, 20.0, 30.0) is None


def test_time_outside_counts_samples_times_period_and_skips_nan() -> None:
    t = grid()
    x = np.zeros_like(t)
    x[(t >= 2.0) & (t < 5.0)] = 5.0  # 60 samples outside [-1, 1]
    assert m.time_outside(t, x, -1.0, 1.0, 0.0, 10.0) == pytest.approx(3.0)
    assert m.time_outside(t, x, -1.0, 1.0, 4.0, 10.0) == pytest.approx(1.0)
    x[(t >= 3.0) & (t < 4.0)] = np.nan  # unseen vehicle: neither in nor out
    assert m.time_outside(t, x, -1.0, 1.0, 0.0, 10.0) == pytest.approx(2.0)


def test_convergence_time_is_start_of_final_stay_inside() -> None:
    t = grid()
    x = 10.0 * np.exp(-t)  # inside +-1 once t > ln 10 = 2.303
    assert m.convergence_time(t, x, -1.0, 1.0, 0.0, 10.0) == pytest.approx(2.35)
    x2 = x.copy()
    x2[np.isclose(t, 5.0)] = 3.0  # one more excursion
    assert m.convergence_time(t, x2, -1.0, 1.0, 0.0, 10.0) == pytest.approx(5.05)
    x3 = x.copy()
    x3[-1] = 2.0  # outside at the window end: not converged
    assert m.convergence_time(t, x3, -1.0, 1.0, 0.0, 10.0) is None
    assert m.convergence_time(t, np.zeros_like(t), -1.0, 1.0, 1.0, 10.0) == pytest.approx(1.0)
    # settled: inside at least 2 s before the end, moving slower than 0.5 /s over them
    assert m.convergence_time(t, x, -1.0, 1.0, 0.0, 10.0, 2.0, 0.5) == pytest.approx(2.35)
    late = np.where(t < 9.0, 5.0, 0.5)  # inside for the last second only
    assert m.convergence_time(t, late, -1.0, 1.0, 0.0, 10.0, 2.0, 0.5) is None
    ramp = 0.9 - 0.3 * np.maximum(t - 5.0, 0.0) / 2.5  # inside since 0, still at 0.12 /s
    assert m.convergence_time(t, ramp, -1.0, 1.0, 0.0, 10.0, 2.0, 0.1) is None
    assert m.convergence_time(t, ramp, -1.0, 1.0, 0.0, 10.0, 2.0, 0.15) == pytest.approx(0.0)


def test_entry_time_is_end_of_first_excursion() -> None:
    t = grid()
    x = np.zeros_like(t)
    assert m.entry_time(t, x, -1.0, 1.0, 0.0, 10.0) is None  # never left
    x[(t >= 2.0) & (t < 3.0)] = 5.0
    x[(t >= 6.0) & (t < 7.0)] = 5.0
    assert m.entry_time(t, x, -1.0, 1.0, 0.0, 10.0) == pytest.approx(3.0)
    x[t >= 6.0] = 5.0
    assert m.entry_time(t, x, -1.0, 1.0, 5.0, 10.0) is None  # never back


def test_limit_margin_to_nearer_limit() -> None:
    t = grid()
    x = np.where(t < 5.0, 2.0, 12.0)
    assert m.limit_margin(t, x, -10.0, 15.0, 0.0, 4.0) == pytest.approx(12.0)
    assert m.limit_margin(t, x, -10.0, 15.0, 0.0, 10.0) == pytest.approx(3.0)
    assert m.limit_margin(t, x, -10.0, 10.0, 0.0, 10.0) == pytest.approx(-2.0)


def test_car_following_quantities_by_hand() -> None:
    assert m.desired_distance(np.array([20.0]), 1.5, 5.0)[0] == pytest.approx(35.0)
    assert m.distance_error(np.array([40.0]), np.array([20.0]), 1.5, 5.0)[0] == pytest.approx(5.0)
    # the product's ISO time gap, max(tau v, d_safe): 30 m at 20 m/s, 5 m standing
    iso = m.desired_distance(np.array([20.0, 0.0]), 1.5, 5.0, "time_gap")
    assert iso.tolist() == pytest.approx([30.0, 5.0])
    assert m.relative_speed(np.array([20.0]), np.array([22.0]))[0] == pytest.approx(-2.0)
    # eq. 11, leader: max(1.41*20, 8.41*(20-15)) = max(28.2, 42.05)
    assert m.leader_safe_distance(np.array([20.0]), np.array([15.0]), 1.41, 8.41)[0] == \
        pytest.approx(42.05)
    # rear: max(1.78*25, 10.67*(25-20)) = max(44.5, 53.35); slower rear: THW term
    assert m.rear_safe_distance(np.array([25.0]), np.array([20.0]), 1.78, 10.67)[0] == \
        pytest.approx(53.35)
    assert m.rear_safe_distance(np.array([18.0]), np.array([20.0]), 1.78, 10.67)[0] == \
        pytest.approx(32.04)


def test_mode_sequence_collapses_repeats_in_window() -> None:
    t = np.arange(6) * 1.0
    modes = ["ACC", "ACC", "LCACC", "LCACC", "CC", "ACC"]
    assert m.mode_sequence(t, modes, 0.0, 5.0) == ["ACC", "LCACC", "CC", "ACC"]
    assert m.mode_sequence(t, modes, 2.0, 4.0) == ["LCACC", "CC"]


def test_smooth_removes_a_four_sample_limit_cycle() -> None:
    t = grid()
    x = np.tile([0.3, 0.1, -0.25, -0.15], len(t) // 4 + 1)[: len(t)]
    s = m.smooth(x, t, 0.2)
    assert np.allclose(s[4:-4], 0.0, atol=1e-12)


def _rows(n: int, swap_at: int, cols: dict[str, np.ndarray]) -> list[dict]:
    rows = []
    for k in range(n):
        r = {"t_s": k * DT, "v_host_mps": 20.0, "origin_lane": 1.0 if k >= swap_at else 0.0,
             "lc_phase": "done" if k >= swap_at else "steering"}
        r.update({key: float(v[k]) for key, v in cols.items()})
        rows.append(r)
    return rows


def test_manoeuvre_roles_follow_vehicles_across_the_role_swap() -> None:
    n, swap = 40, 20
    k = np.arange(n)
    lo_gap, ld_gap = 30.0 - 2.0 * DT * k, 50.0 + 1.0 * DT * k  # Lo 18 m/s, Ld 21 m/s
    ro_gap, rd_gap = 25.0 + 1.0 * DT * k, 35.0 - 0.5 * DT * k  # Ro 19 m/s, Rd 20.5 m/s
    nan = np.full(n, np.nan)
    before = k < swap
    cols = {
        "gap_lo_m": np.where(before, lo_gap, ld_gap), "v_lo_mps": np.where(before, 18.0, 21.0),
        "gap_ld_m": np.where(before, ld_gap, lo_gap), "v_ld_mps": np.where(before, 21.0, 18.0),
        "gap_ro_m": np.where(before, ro_gap, rd_gap), "v_ro_mps": np.where(before, 19.0, 20.5),
        # after the swap "rd" is first the old Ro, then (k >= 30) another, slow vehicle
        "gap_rd_m": np.where(before, rd_gap, np.where(k < 30, ro_gap, 0.0)),
        "v_rd_mps": np.where(before, 20.5, np.where(k < 30, 19.0, 7.0)),
    }
    cols["gap_ld_m"] = np.where(k == 0, nan, cols["gap_ld_m"])  # Ld unseen at first
    roles = m.manoeuvre_roles(_rows(n, swap, cols), t_ref=0.5)
    assert np.allclose(roles["ld"].gap_m[1:], ld_gap[1:])
    assert math.isnan(roles["ld"].gap_m[0])
    assert np.allclose(roles["lo"].gap_m, lo_gap)
    assert np.allclose(roles["rd"].gap_m, rd_gap)
    assert np.allclose(roles["ro"].gap_m[:30], ro_gap[:30])
    assert np.isnan(roles["ro"].gap_m[30:]).all()  # identity lost: not the old Ro any more
