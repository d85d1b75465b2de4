"""hil.analysis.claims on hand-built analyses: values, directions, magnitudes, decidability."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hil.analysis import claims as c
from hil.analysis.metrics import RoleTrack, RunAnalysis

DT = 0.05


def analysis(**over) -> RunAnalysis:
    """A quiet 40 s run: 20 m/s, no acceleration, Ld on its desired distance, rear far back."""
    t = np.round(np.arange(0.0, 40.0 + DT / 2, DT), 10)
    n = len(t)
    flat = np.zeros(n)
    track = RoleTrack(np.full(n, 35.0), np.full(n, 20.0))
    base = RunAnalysis(
        t=t, v_h=np.full(n, 20.0), a_h=flat, a_smooth=flat, a_des=flat, modes=["ACC"] * n,
        lambda_lo=np.ones(n), lambda_ld=flat, t_trigger_s=5.0, t_lc_s=10.0, t_done_s=15.0,
        t_ref_s=10.0, window=(5.0, 35.0), roles=dict.fromkeys(("lo", "ld", "ro", "rd"), track),
        dd={"lo": flat, "ld": flat}, dv={"lo": flat, "ld": flat}, d_des=np.full(n, 35.0),
        safe=dict.fromkeys(("lo", "ld", "ro", "rd"), np.full(n, 30.0)),
        dd_range=(-10.0, 15.0), dv_range=(-3.0, 3.0), t_cross_s=12.0,
        weights_eff={"lo": np.ones(n), "ld": flat, "cc": flat},
    )
    return replace(base, **over)


ROW_KEYS = {"claim", "paper", "lcacc", "acc", "decidable", "direction_holds",
            "magnitude_ratio", "holds", "why"}
EARLY = c.Context(0.0)  # the runs' commands differ from the first sample on


def bump(t: np.ndarray, t0: float, t1: float, value: float) -> np.ndarray:
    return np.where((t >= t0) & (t < t1), value, 0.0)


def test_peak_acceleration_direction_and_magnitude() -> None:
    a = analysis()
    lc = replace(a, a_smooth=bump(a.t, 10, 12, 0.4))
    acc = replace(a, a_smooth=bump(a.t, 10, 12, 0.9))
    row = c.s1_peak_acceleration(lc, acc, EARLY)
    assert set(row) == ROW_KEYS
    assert (row["lcacc"], row["acc"], row["direction_holds"]) == (0.4, 0.9, True)
    assert row["magnitude_ratio"] == 1.0 and row["holds"] is True and row["why"] is None
    back = c.s1_peak_acceleration(acc, lc, EARLY)
    assert back["direction_holds"] is False and back["holds"] is False
    small = c.s1_peak_acceleration(replace(a, a_smooth=bump(a.t, 10, 12, 0.85)), acc, EARLY)
    assert small["direction_holds"] is True and small["magnitude_ratio"] == 0.1
    assert small["holds"] is False and "tolerance" in small["why"]


def test_rows_measured_before_the_runs_differ_are_undecidable() -> None:
    a = analysis()
    lc = replace(a, a_smooth=bump(a.t, 10, 12, 0.4))
    acc = replace(a, a_smooth=bump(a.t, 10, 12, 0.9))
    late = c.s1_peak_acceleration(lc, acc, c.Context(36.0))  # the window ends at 35 s
    assert late["decidable"] is False and late["holds"] is None
    assert "by construction" in late["why"]
    assert c.s1_peak_acceleration(lc, acc, c.Context(None))["decidable"] is False
    # an event row depends only on samples up to the later event
    lc_s = replace(a, a_smooth=bump(a.t, 10.5, 12.0, 0.5))
    acc_s = replace(a, a_smooth=bump(a.t, 11.0, 12.0, 0.5))
    assert c.s2_adjustment_start(lc_s, acc_s, c.Context(20.0))["decidable"] is False
    assert c.s2_adjustment_start(lc_s, acc_s, c.Context(10.8))["decidable"] is True


def test_divergence_time_from_the_two_traces() -> None:
    a = analysis()
    b = replace(a, a_des=bump(a.t, 12.0, 13.0, 0.3))
    assert c.context(a, b).t_diverge_s == 12.0
    assert c.context(a, a).t_diverge_s is None
    modes = ["ACC"] * len(a.t)
    modes[100] = "CC"
    assert c.context(a, replace(a, modes=modes)).t_diverge_s == 5.0


def test_s1_reacceleration_phase_not_the_shared_deceleration() -> None:
    a = analysis()
    dip = bump(a.t, 6.0, 8.0, -0.5)  # the same deceleration in both runs
    lc = replace(a, a_smooth=dip + bump(a.t, 9.0, 12.0, 0.4))  # 4 s after the trigger, 3 s
    acc = replace(a, a_smooth=dip + bump(a.t, 10.0, 16.0, 0.4))  # 5 s after, 6 s long
    start = c.s1_adjustment_start(lc, acc, EARLY)
    assert (start["lcacc"], start["acc"], start["holds"]) == (4.0, 5.0, True)
    dur = c.s1_adjustment_duration(lc, acc, EARLY)
    assert (dur["lcacc"], dur["acc"], dur["magnitude_ratio"], dur["holds"]) == \
        (3.0, 6.0, 1.0, True)


def test_s2_adjustment_anchored_on_the_lane_change_start() -> None:
    a = analysis()
    brake = np.where(a.t >= 8.0, -1.0, 0.0)  # braking before the lane change (10 s)
    lc = replace(a, a_smooth=brake + bump(a.t, 10.5, 40.0, 0.5))
    acc = replace(a, a_smooth=brake + bump(a.t, 12.0, 40.0, 0.5))
    row = c.s2_adjustment_start(lc, acc, EARLY)
    assert (row["lcacc"], row["acc"], row["magnitude_ratio"], row["holds"]) == \
        (0.5, 2.0, 1.0, True)
    assert c.s2_adjustment_start(lc, lc, EARLY)["holds"] is False  # equal is not earlier


def test_slope_over_the_same_phase_in_both_runs() -> None:
    a = analysis()
    t = a.t
    # same slope -0.5 m/s^2 from 5 s; LCACC turns at 9 s, ACC goes on to 11 s
    v_lc = 20.0 - 0.5 * np.clip(t - 5.0, 0.0, 4.0)
    v_acc = 20.0 - 0.5 * np.clip(t - 5.0, 0.0, 6.0)
    sx, sy, t1 = c.common_slope(replace(a, v_h=v_lc), replace(a, v_h=v_acc))
    assert t1 == 9.0 and sx == pytest.approx(-0.5) and sy == pytest.approx(-0.5)
    row = c.s1_trough_slope(replace(a, v_h=v_lc), replace(a, v_h=v_acc), EARLY)
    assert row["holds"] is False  # not smaller: the earlier turn earns nothing


def test_min_speed_in_kmh_higher_holds() -> None:
    a = analysis()
    lc = replace(a, v_h=np.where(np.isclose(a.t, 20.0), 58 / 3.6, 20.0))
    acc = replace(a, v_h=np.where(np.isclose(a.t, 20.0), 55 / 3.6, 20.0))
    row = c.s2_min_speed(lc, acc, EARLY)
    assert (row["lcacc"], row["acc"], row["holds"]) == (58.0, 55.0, True)
    assert row["magnitude_ratio"] == 1.0


def test_mode_sequence_needs_direct_acc_and_cc_detour() -> None:
    a = analysis()
    n = len(a.t)
    direct = ["ACC"] * 100 + ["LCACC"] * 200 + ["ACC"] * (n - 300)
    detour = ["ACC"] * 100 + ["LCACC"] * 200 + ["CC"] * 40 + ["ACC"] * (n - 340)
    row = c.s2_mode_sequence(replace(a, modes=direct), replace(a, modes=detour), EARLY)
    assert row["lcacc"] == "LCACC->ACC" and row["acc"] == "LCACC->CC->ACC"
    assert row["holds"] is True
    assert c.s2_mode_sequence(replace(a, modes=direct), replace(a, modes=direct), EARLY)["holds"] \
        is False
    # "switches to the ACC mode" is the whole sequence: an LCACC run that reaches ACC and then
    # passes through CC as well shows the baseline's detour too
    late = ["ACC"] * 100 + ["LCACC"] * 200 + ["ACC"] * 10 + ["CC"] * 40 + ["ACC"] * (n - 350)
    row = c.s2_mode_sequence(replace(a, modes=late), replace(a, modes=detour), EARLY)
    assert row["lcacc"] == "LCACC->ACC->CC->ACC" and row["holds"] is False


def test_convergence_never_is_worst_and_both_never_is_undecided() -> None:
    a = analysis()
    decay = 20.0 * np.exp(-(a.t - 5.0) / 2.0) * (a.t >= 5.0)  # inside 2.5 m after ~9.16 s
    lc = replace(a, dd={"lo": a.dd["lo"], "ld": decay})
    acc = replace(a, dd={"lo": a.dd["lo"], "ld": np.full(len(a.t), 5.0)})  # never within
    row = c.s1_ld_distance_convergence(lc, acc, EARLY)
    assert row["lcacc"] == pytest.approx(4.2)  # first sample with 20 e^(-x/2) <= 2.5: 9.2 s
    assert row["acc"] is None and row["holds"] is True
    assert c.s1_ld_distance_convergence(acc, acc, EARLY)["holds"] is None


def test_time_outside_claim_for_ld_relative_speed() -> None:
    a = analysis()
    lc = replace(a, dv={"lo": a.dv["lo"], "ld": bump(a.t, 10, 14, -5.0)})
    acc = replace(a, dv={"lo": a.dv["lo"], "ld": bump(a.t, 10, 17, -5.0)})
    row = c.s2_ld_speed_outside(lc, acc, EARLY)
    assert (row["lcacc"], row["acc"], row["magnitude_ratio"], row["holds"]) == \
        (4.0, 7.0, 1.0, True)


def test_rear_gap_claim_needs_lcacc_safe_and_acc_unsafe() -> None:
    a = analysis()
    n = len(a.t)
    short = RoleTrack(np.where(np.isclose(a.t, 20.0), 25.0, 35.0), np.full(n, 20.0))
    roles_bad = {**a.roles, "rd": short}
    row = c.s2_rd_gap(a, replace(a, roles=roles_bad), EARLY)
    assert (row["lcacc"], row["acc"], row["holds"]) == (5.0, -5.0, True)
    assert c.s2_rd_gap(a, a, EARLY)["holds"] is False


def test_every_s2_claim_runs_and_other_scenarios_get_no_verdict() -> None:
    a = analysis()
    rows = c.evaluate_claims("s2", a, a)
    assert len(rows) == len(c.S2_CLAIMS)
    assert all(set(r) == ROW_KEYS for r in rows)
    assert all(r["decidable"] is False for r in rows)  # identical runs: nothing to tell
    generic = c.evaluate_claims("cruise", a, a)
    assert generic and all(r["holds"] is None and "not in the paper" in r["paper"]
                           for r in generic)


def test_a_transit_through_the_band_at_the_window_end_is_not_convergence() -> None:
    """Issue 24: "within +-2.5 m for good" held on a run that only crossed the band at
    1.4 m/s when the window ended. Converging needs a settled state: inside for 2 s, the
    error moving slower than 0.25 m/s."""
    a = analysis()
    settled = 20.0 * np.exp(-(a.t - 5.0) / 2.0) * (a.t >= 5.0)  # in the band from ~9.2 s
    transit = np.where(a.t < 33.5, 10.0, 10.0 - 1.4 * (a.t - 33.5))  # crossing +2.5 at 35 s
    lc = replace(a, dd={"lo": a.dd["lo"], "ld": settled})
    acc = replace(a, dd={"lo": a.dd["lo"], "ld": transit})
    row = c.s1_ld_distance_convergence(lc, acc, EARLY)
    assert row["lcacc"] == pytest.approx(4.2) and row["acc"] is None and row["holds"]
    swapped = c.s1_ld_distance_convergence(acc, lc, EARLY)  # the row can fail
    assert swapped["lcacc"] is None and swapped["direction_holds"] is False
    assert swapped["holds"] is False
    slow = replace(a, dd={"lo": a.dd["lo"], "ld": np.where(a.t < 30.0, 10.0,
                                                            2.4 - 0.5 * (a.t - 30.0))})
    assert c.ld_convergence(slow, "dd", 10.0) is None  # inside, but still moving at 0.5 m/s


def test_the_distance_error_enters_the_range_read_literally() -> None:
    """The first entry after the lane-change start, the same anchor for both runs: equal
    entries do not hold "1 s earlier", whatever each run's lambda_ld onset."""
    a = analysis()
    out = np.where((a.t >= 11.0) & (a.t < 14.0), 20.0, 0.0)  # leaves the range, back at 14 s
    lc = replace(a, dd={"lo": a.dd["lo"], "ld": out},
                 lambda_ld=np.where(a.t >= 13.0, 1.0, 0.0))
    acc = replace(a, dd={"lo": a.dd["lo"], "ld": out},
                  lambda_ld=np.where(a.t >= 11.0, 1.0, 0.0))
    row = c.s2_ld_distance_entry(lc, acc, EARLY)
    assert row["lcacc"] == row["acc"] == pytest.approx(4.0)  # 14 s, 4 s after the start
    assert row["direction_holds"] is False and row["holds"] is False
    later = replace(acc, dd={"lo": a.dd["lo"], "ld": np.where((a.t >= 11.0) & (a.t < 15.0),
                                                                 20.0, 0.0)})
    assert c.s2_ld_distance_entry(lc, later, EARLY)["direction_holds"] is True
