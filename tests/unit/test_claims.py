"""hil.analysis.claims on hand-built analyses: values, directions, None handling."""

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
        dd_range=(-10.0, 15.0), dv_range=(-3.0, 3.0),
    )
    return replace(base, **over)


def bump(t: np.ndarray, t0: float, t1: float, value: float) -> np.ndarray:
    return np.where((t >= t0) & (t < t1), value, 0.0)


def test_peak_acceleration_direction_and_values() -> None:
    a = analysis()
    lc = replace(a, a_smooth=bump(a.t, 10, 12, 0.4))
    acc = replace(a, a_smooth=bump(a.t, 10, 12, 0.9))
    row = c.s1_peak_acceleration(lc, acc)
    assert (row["lcacc"], row["acc"], row["holds"]) == (0.4, 0.9, True)
    assert c.s1_peak_acceleration(acc, lc)["holds"] is False
    assert set(row) == {"claim", "paper", "lcacc", "acc", "holds"}


def test_adjustment_start_and_duration_relative_to_trigger() -> None:
    a = analysis()
    lc = replace(a, a_smooth=bump(a.t, 6.0, 9.0, -0.5))  # 1.0 s after the trigger, 3 s long
    acc = replace(a, a_smooth=bump(a.t, 6.5, 12.5, -0.5))  # 1.5 s after, 6 s long
    start = c.s1_adjustment_start(lc, acc)
    assert (start["lcacc"], start["acc"], start["holds"]) == (1.0, 1.5, True)
    dur = c.s1_adjustment_duration(lc, acc)
    assert (dur["lcacc"], dur["acc"], dur["holds"]) == (3.0, 6.0, True)
    same = c.s2_adjustment_start(lc, lc)
    assert same["holds"] is False  # equal is not earlier


def test_min_speed_in_kmh_higher_holds() -> None:
    a = analysis()
    lc = replace(a, v_h=np.where(np.isclose(a.t, 20.0), 58 / 3.6, 20.0))
    acc = replace(a, v_h=np.where(np.isclose(a.t, 20.0), 55 / 3.6, 20.0))
    row = c.s2_min_speed(lc, acc)
    assert (row["lcacc"], row["acc"], row["holds"]) == (58.0, 55.0, True)


def test_mode_sequence_needs_direct_acc_and_cc_detour() -> None:
    a = analysis()
    n = len(a.t)
    direct = ["ACC"] * 100 + ["LCACC"] * 200 + ["ACC"] * (n - 300)
    detour = ["ACC"] * 100 + ["LCACC"] * 200 + ["CC"] * 40 + ["ACC"] * (n - 340)
    row = c.s2_mode_sequence(replace(a, modes=direct), replace(a, modes=detour))
    assert row["lcacc"] == "LCACC->ACC" and row["acc"] == "LCACC->CC->ACC"
    assert row["holds"] is True
    assert c.s2_mode_sequence(replace(a, modes=direct), replace(a, modes=direct))["holds"] \
        is False


def test_convergence_never_is_worst_and_both_never_is_undecided() -> None:
    a = analysis()
    decay = 20.0 * np.exp(-(a.t - 5.0) / 2.0) * (a.t >= 5.0)  # inside 2.5 m after ~9.16 s
    lc = replace(a, dd={"lo": a.dd["lo"], "ld": decay})
    acc = replace(a, dd={"lo": a.dd["lo"], "ld": np.full(len(a.t), 5.0)})  # never within
    row = c.s1_ld_distance_convergence(lc, acc)
    assert row["lcacc"] == pytest.approx(4.2)  # first sample with 20 e^(-x/2) <= 2.5: 9.2 s
    assert row["acc"] is None and row["holds"] is True
    assert c.s1_ld_distance_convergence(acc, acc)["holds"] is None


def test_time_outside_claim_for_ld_relative_speed() -> None:
    a = analysis()
    lc = replace(a, dv={"lo": a.dv["lo"], "ld": bump(a.t, 10, 14, -5.0)})
    acc = replace(a, dv={"lo": a.dv["lo"], "ld": bump(a.t, 10, 17, -5.0)})
    row = c.s2_ld_speed_outside(lc, acc)
    assert (row["lcacc"], row["acc"], row["holds"]) == (4.0, 7.0, True)


def test_rear_gap_claim_needs_lcacc_safe_and_acc_unsafe() -> None:
    a = analysis()
    n = len(a.t)
    short = RoleTrack(np.where(np.isclose(a.t, 20.0), 25.0, 35.0), np.full(n, 20.0))
    roles_bad = {**a.roles, "rd": short}
    row = c.s2_rd_gap(a, replace(a, roles=roles_bad))
    assert (row["lcacc"], row["acc"], row["holds"]) == (5.0, -5.0, True)
    assert c.s2_rd_gap(a, a)["holds"] is False


def test_every_s2_claim_runs_and_other_scenarios_get_no_verdict() -> None:
    a = analysis()
    rows = c.evaluate_claims("s2", a, a)
    assert len(rows) == len(c.S2_CLAIMS)
    generic = c.evaluate_claims("cruise", a, a)
    assert generic and all(r["holds"] is None and "not in the paper" in r["paper"]
                           for r in generic)
