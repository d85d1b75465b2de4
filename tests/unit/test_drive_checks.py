"""The default product checks (ISO 15622, comfort, time gap), their TOML syntax, and the run's
parameters reaching the judge; synthetic traces with hand-computed values."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from hil.judge import drive
from hil.judge.expectations import Expectation, evaluate, judge
from hil.judge.registry import KINDS
from hil.rig.run_params import run_params
from hil.scenario.schema import ScenarioError, scenario_from_dict
from lcacc_ecu.core.params import Params

NAN = math.nan
P = Params()
REPO = Path(__file__).resolve().parents[2]


def rows(n: int, dt: float = 0.05, **cols: Any) -> list[dict[str, Any]]:
    """n rows every dt; each column a constant, a per-row list or a function of t."""
    base: dict[str, Any] = {
        "v_host_mps": 20.0, "a_des_mps2": 0.0, "mode": "CC", "takeover": 0.0,
        "gap_lo_m": NAN, "v_lo_mps": NAN, "a_lo_mps2": NAN, "lc_phase": "none",
        "turn_signal": 0.0, "lat_vel_mps": 0.0, "pedal_brake": 0.0, "pedal_gas": 0.0,
        "degraded": 0.0, "lane_index": 0.0, "set_speed_mps": 25.0, "time_gap_set_s": 1.5,
        "time_gap_eff_s": 1.5, "throttle_deg": 10.0, "brake_pa": 0.0, "gear": 6.0,
        "a_host_mps2": 0.0, "warning": 0.0, "collision": 0.0, "aeb_stage": 0.0,
        "gap_ld_m": NAN, "v_ld_mps": NAN,
    }
    base.update(cols)
    out = []
    for i in range(n):
        t = round(dt * i, 10)
        r = {k: (v[i] if isinstance(v, list) else v(t) if callable(v) else v)
             for k, v in base.items()}
        r["t_s"] = t
        out.append(r)
    return out


def parts(kind: str, data: list[dict[str, Any]], **over: Any) -> dict[str, Any]:
    params = {**KINDS[kind].defaults(), **over}
    return {r.name.split(".", 1)[1]: r for r in
            evaluate([Expectation(kind, kind, params)], data, P)}


# ---------------------------------------------------------------------------- ISO 15622
@pytest.mark.parametrize(("v", "decel", "accel", "jerk"), [
    (3.0, 5.0, 4.0, 5.0),      # below 5 m/s: the low limits
    (12.5, 4.25, 3.0, 3.75),   # half way: 5 + (3.5 - 5) / 2, 4 + (2 - 4) / 2, 5 + (2.5 - 5) / 2
    (25.0, 3.5, 2.0, 2.5),     # above 20 m/s: the high limits
])
def test_iso_limits_depend_on_speed(v: float, decel: float, accel: float, jerk: float) -> None:
    assert drive.speed_limit(v, 5.0, 3.5) == pytest.approx(decel)
    # a constant command's 2 s average is the command: just under / just over the limit
    ok = parts("iso15622", rows(60, v_host_mps=v, a_des_mps2=-(decel - 0.05)))["decel_2s"]
    bad = parts("iso15622", rows(60, v_host_mps=v, a_des_mps2=-(decel + 0.05)))["decel_2s"]
    assert ok.passed and ok.value == pytest.approx(-0.05) and ok.limit == 0.0
    assert not bad.passed and bad.value == pytest.approx(0.05)
    ok = parts("iso15622", rows(60, v_host_mps=v, a_des_mps2=accel - 0.05))["accel_2s"]
    bad = parts("iso15622", rows(60, v_host_mps=v, a_des_mps2=accel + 0.05))["accel_2s"]
    assert ok.passed and not bad.passed and bad.value == pytest.approx(0.05)
    # a ramp a = j t has the 1 s jerk j everywhere
    for j, expect in ((jerk - 0.1, True), (jerk + 0.1, False)):
        r = parts("iso15622", rows(30, v_host_mps=v, a_des_mps2=lambda t, j=j: -j * t))
        assert r["jerk_1s"].passed is expect
        assert r["jerk_1s"].value == pytest.approx(j - jerk)


@pytest.mark.parametrize("kind", ["iso15622", "comfort", "aeb"])
def test_a_column_the_trace_lacks_is_an_error_never_a_zero(kind: str) -> None:
    """Issue 27: a missing column used to read as 0.0 (a brake pressure nobody recorded
    passed as no braking). Now the check names the column and stops."""
    from hil.trace import MissingColumn

    data = rows(60, v_host_mps=25.0, a_des_mps2=-1.0)
    parts(kind, data)  # the whole row: judged
    column = {"iso15622": "a_host_mps2", "comfort": "a_des_mps2", "aeb": "aeb_stage"}[kind]
    for r in data:
        del r[column]
    with pytest.raises(MissingColumn, match=repr(column)):
        parts(kind, data)


def test_iso_counts_violations_and_exempts_only_emergency_braking() -> None:
    # 25 m/s, command -4 m/s^2 (limit 3.5) for 3 s: every sample violates the decel limit
    data = rows(60, v_host_mps=25.0, a_des_mps2=-4.0)
    _, blocks = judge([Expectation("iso15622", "iso15622", KINDS["iso15622"].defaults())],
                      data, P)
    b = blocks["iso15622"]
    assert b["violations_by_limit"] == {"decel": 60, "accel": 0, "jerk": 0,
                                        "decel_measured": 0, "accel_measured": 0}
    assert b["decel_2s_max_mps2"] == 4.0 and b["jerk_1s_max_mps3"] == 0.0 and not b["passed"]
    # a takeover request alone exempts nothing: the ACC stays inside ISO 15622 whatever it
    _, blocks = judge([Expectation("iso15622", "iso15622", KINDS["iso15622"].defaults())],
                      rows(60, v_host_mps=25.0, a_des_mps2=-4.0, takeover=[1.0] * 60), P)
    assert blocks["iso15622"]["violations"] == 60
    # emergency braking (aeb_stage 2) at t = 0 exempts every sample whose 2 s window holds
    # it: t < 2 s; the 20 samples from 2.0 to 2.95 s still count
    braking = [2.0] + [0.0] * 59
    _, blocks = judge([Expectation("iso15622", "iso15622", KINDS["iso15622"].defaults())],
                      rows(60, v_host_mps=25.0, a_des_mps2=-4.0, aeb_stage=braking), P)
    assert blocks["iso15622"]["violations"] == 20
    assert blocks["iso15622"]["exempt_aeb_samples"] == 40
    # outside automatic modes nothing is judged, and it says so
    off = evaluate([Expectation("iso15622", "iso15622", KINDS["iso15622"].defaults())],
                   rows(60, v_host_mps=25.0, a_des_mps2=-4.0, mode="OFF"), P)
    assert all(r.passed and r.value is None and not r.judged for r in off)


def test_iso_judges_the_measured_deceleration_not_only_the_command() -> None:
    # a gentle command (-1 m/s^2) but the car decelerates at 4 m/s^2 at 25 m/s (limit 3.5):
    # the command passes, the measured 2 s average fails by 0.5
    data = rows(60, v_host_mps=25.0, a_des_mps2=-1.0, a_host_mps2=-4.0)
    r = parts("iso15622", data)
    assert r["decel_2s"].passed and r["decel_2s"].value == pytest.approx(-2.5)
    assert not r["decel_2s_measured"].passed
    assert r["decel_2s_measured"].value == pytest.approx(0.5)
    assert r["accel_2s_measured"].passed
    # the driver on the brake pedal: his deceleration, not the ACC's: not judged
    pedal = parts("iso15622", rows(60, v_host_mps=25.0, a_host_mps2=-4.0, pedal_brake=1.0))
    assert pedal["decel_2s_measured"].value is None and not pedal["decel_2s_measured"].judged


# ---------------------------------------------------------------------------- comfort
def _actuators(throttle: list[float], brake: list[float]) -> list[dict[str, Any]]:
    return rows(len(throttle), throttle_deg=throttle, brake_pa=brake)


@pytest.mark.parametrize(("idle_rows", "counted"), [(0, 1), (8, 1), (10, 1), (11, 0), (12, 0)])
def test_direct_switch_allows_at_most_half_a_second_of_neither(idle_rows: int,
                                                               counted: int) -> None:
    # 0.05 s rows: 10 idle rows are 0.5 s of neither (counted), 11 are 0.55 s (not)
    throttle = [5.0] * 5 + [0.0] * idle_rows + [0.0] * 5
    brake = [0.0] * 5 + [0.0] * idle_rows + [2e4] * 5
    assert drive.direct_switches(_actuators(throttle, brake)) == counted


def test_steady_windows_start_five_seconds_after_the_last_change() -> None:
    # CC, no Lo, the host at its set speed; v_set changes at 8 s: [0, 7.9] leaves 2.9 s after
    # settling (dropped), [8.0, 19.9] leaves 13.0 .. 19.9 s (6.9 s, kept)
    vset = lambda t: 25.0 if t < 8.0 else 27.0  # noqa: E731
    data = rows(200, dt=0.1, set_speed_mps=vset, v_host_mps=vset)
    wins = drive.steady_windows(data, 120.0)
    assert [(w[0]["t_s"], w[-1]["t_s"]) for w in wins] == [(13.0, 19.9)]
    # a Lo within range that accelerates is no steady situation; beyond the range it is ignored
    lo = {"gap_lo_m": 40.0, "v_lo_mps": 20.0, "a_lo_mps2": 0.5}
    assert drive.steady_windows(rows(200, dt=0.1, **lo), 120.0) == []
    far = {**lo, "gap_lo_m": 130.0, "v_host_mps": 25.0}
    assert len(drive.steady_windows(rows(200, dt=0.1, **far), 120.0)) == 1
    # a pedal press at 10 s restarts the clock: 15.1 .. 19.9 s remains (4.8 s < 5: none)
    pedal = [1.0 if i == 100 else 0.0 for i in range(200)]
    assert drive.steady_windows(rows(200, dt=0.1, v_host_mps=25.0, pedal_brake=pedal),
                                120.0) == []


def test_steady_windows_wait_for_the_host_to_settle() -> None:
    # v_set 25 m/s; the host comes down from 30 m/s at 0.5 m/s^2 and reaches it at 10 s. The
    # error is 5 - 0.5 t; its mean over the 20 rows up to t = 10.0 s (8.1 .. 10.0) is 0.475,
    # up to 9.9 s 0.525: the window starts at 10.0 s, not at 5 s while the host still brakes
    v = lambda t: max(25.0, 30.0 - 0.5 * t)  # noqa: E731
    wins = drive.steady_windows(rows(300, dt=0.1, v_host_mps=v), 120.0)
    assert len(wins) == 1 and wins[0][0]["t_s"] == pytest.approx(10.0)
    # a host that never gets within 0.5 m/s of its reference has no steady window
    assert drive.steady_windows(rows(300, dt=0.1, v_host_mps=24.0), 120.0) == []
    # following: the reference is the slower of Lo and v_set; hunting +-0.3 m/s around it
    # stays judged
    hunt = lambda t: 20.0 + 0.3 * math.sin(2 * math.pi * 1.4 * t)  # noqa: E731
    wins = drive.steady_windows(rows(300, dt=0.1, gap_lo_m=30.0, v_lo_mps=20.0,
                                     a_lo_mps2=0.0, v_host_mps=hunt), 120.0)
    assert len(wins) == 1 and wins[0][0]["t_s"] == pytest.approx(5.0)


def test_comfort_counts_steady_switches_in_any_minute_not_as_a_rate() -> None:
    # 12 s at 0.1 s, steady from 5 s; throttle -> brake once at 8 s: one switch in a minute
    # (the old per-minute rate of a 7 s window made that 8.6 a minute)
    throttle = [5.0 if i < 80 else 0.0 for i in range(120)]
    brake = [0.0 if i < 80 else 1e4 for i in range(120)]
    a_des = [0.1 if i % 2 else -0.1 for i in range(120)]  # std 0.1 everywhere
    r = parts("comfort", rows(120, dt=0.1, throttle_deg=throttle, brake_pa=brake,
                              a_des_mps2=a_des, v_host_mps=20.0, set_speed_mps=20.0))
    assert r["throttle_brake_switches_per_min"].value == 1.0
    assert not r["throttle_brake_switches_per_min"].passed  # none accepted while steady
    assert r["throttle_brake_switches_10s"].value == 1.0
    assert r["throttle_brake_switches_10s"].passed
    assert r["a_des_std_steady_mps2"].value == pytest.approx(0.1)
    # one ordinary gear shift in a short steady window is one shift, not "9 a minute"
    gear = [6.0 if i < 100 else 5.0 for i in range(120)]
    r = parts("comfort", rows(120, dt=0.1, gear=gear, v_host_mps=20.0, set_speed_mps=20.0))
    assert r["gear_shifts_per_min"].value == 1.0 and r["gear_shifts_per_min"].passed


def test_comfort_without_a_steady_window_says_not_judged() -> None:
    data = rows(120, dt=0.1, mode="ACC", takeover=1.0)
    res, blocks = judge([Expectation("comfort", "comfort", KINDS["comfort"].defaults())],
                        data, P)
    b = blocks["comfort"]
    assert b["a_des_std_steady_mps2"] is None and b["passed"] and "not judged" in b["note"]
    judged = {r.name.split(".", 1)[1]: r.judged for r in res}
    assert not judged["a_des_std_steady_mps2"] and not judged["gear_shifts_per_min"]
    # the chatter over all automatic driving is judged all the same
    assert judged["throttle_brake_switches_10s"] and judged["unsettled_s"]


def test_reversals_are_turning_points_beyond_the_swing() -> None:
    # 0 -> 1.0 (up by > 0.5), 0.6 (0.4 back: not yet), 0.3 (0.7 back: a reversal at 3 s),
    # 0.2, 0.6 (0.4 up: not), 0.8 (0.6 up: a reversal at 6 s), 0.5 (0.3: not); a ripple of 0.3
    # never counts
    a = [0.0, 1.0, 0.6, 0.3, 0.2, 0.6, 0.8, 0.5, 0.8]
    assert drive.reversal_times(rows(9, dt=1.0, a_des_mps2=a)) == [3.0, 6.0]
    assert drive.reversal_times(rows(9, dt=1.0, a_des_mps2=[0.0, 0.3] * 4 + [0.0])) == []
    assert drive.most_within([0.0, 1.0, 9.9, 10.5, 30.0], 10.0) == 3


def test_a_sawing_controller_fails_over_all_automatic_driving() -> None:
    # the follow/cruise limit cycle: a_des -1.0 <-> +1.8 and throttle <-> brake every 0.3 s
    # (34 switches from 0.3 to 10.2 s),
    # a gear hunting 5 <-> 6, while closing from far (never a steady window to hide in)
    period = 12  # rows of 0.05 s
    saw = [(1.8 if (i // (period // 2)) % 2 else -1.0) for i in range(400)]
    data = rows(400, mode="ACC", gap_lo_m=lambda t: 150.0 - 2.0 * t, v_lo_mps=20.0,
                a_lo_mps2=0.0, v_host_mps=22.0, a_des_mps2=saw,
                throttle_deg=[10.0 if a > 0 else 0.0 for a in saw],
                brake_pa=[0.0 if a > 0 else 2e4 for a in saw],
                gear=[6.0 if a > 0 else 5.0 for a in saw])
    r = parts("comfort", data)
    assert r["throttle_brake_switches_10s"].value == 34.0
    assert not r["throttle_brake_switches_10s"].passed
    assert not r["gear_reversals_10s"].passed and not r["a_des_reversals_10s"].passed
    assert r["a_des_std_steady_mps2"].value is None  # no steady window: not judged
    # a smooth approach of the same length passes every chatter part
    calm = parts("comfort", rows(400, mode="ACC", gap_lo_m=lambda t: 150.0 - 2.0 * t,
                                 v_lo_mps=20.0, a_lo_mps2=0.0, v_host_mps=22.0))
    assert all(calm[k].passed and calm[k].value == 0.0
               for k in ("throttle_brake_switches_10s", "gear_reversals_10s",
                         "a_des_reversals_10s"))


def test_a_host_that_reaches_its_set_speed_and_hunts_fails_unsettled() -> None:
    # CC at v_set 36 m/s, the host hunting 31 <-> 36 m/s (130 <-> 111 km/h, 4 s period): its
    # 2 s mean error never comes within 0.5 m/s (-2.5 + 2.5 x 2/pi at best), yet it is within
    # 0.5 m/s of v_set (cos >= 0.8, 0.41 s either side of each peak) first at 7.6 s
    hunt = lambda t: 33.5 + 2.5 * math.cos(2 * math.pi * t / 4.0)  # noqa: E731
    data = rows(600, dt=0.05, v_host_mps=hunt, set_speed_mps=36.0)
    r = parts("comfort", data)
    assert r["unsettled_s"].value == pytest.approx(29.95 - 7.6)
    assert not r["unsettled_s"].passed
    _, blocks = judge([Expectation("comfort", "comfort", KINDS["comfort"].defaults())], data, P)
    assert blocks["comfort"]["unsettled"] == [[7.6, 29.95]]
    # a host still closing in (never at its reference) is not hunting
    slow = parts("comfort", rows(600, dt=0.05, v_host_mps=30.0, set_speed_mps=36.0))
    assert slow["unsettled_s"].value == 0.0 and slow["unsettled_s"].passed


def test_a_flickering_lane_change_flag_keeps_the_follow_steady() -> None:
    # LD/REAR lost for one cycle (a radar dropout) only forbid a lane change: the follow stays
    # one steady window; a lost Lo changes the driving and cuts it
    flicker = [2.0 if i in (100, 200) else 0.0 for i in range(300)]
    assert len(drive.steady_windows(rows(300, dt=0.1, v_host_mps=25.0, degraded=flicker),
                                    120.0)) == 1
    lost = [1.0 if i in (100, 200) else 0.0 for i in range(300)]
    # (10 s pieces, each < 5 s once 5 s from its start have passed)
    assert drive.steady_windows(rows(300, dt=0.1, v_host_mps=25.0, degraded=lost), 120.0) == []


def test_overshoot_counts_from_below_not_coming_down_from_above() -> None:
    # v_set 20: the host rises 18 -> 21 and settles at 20: overshoot 1 m/s = 3.6 km/h
    up = [18.0, 19.0, 20.0, 21.0, 20.5, 20.0]
    assert drive.set_speed_overshoot_kmh(rows(6, v_host_mps=up, set_speed_mps=20.0)) == \
        pytest.approx(3.6)
    # v_set lowered 25 -> 20 at row 2; the host comes down 22 -> 20 from above: nothing
    down = [22.0, 22.0, 21.5, 21.0, 20.5, 20.0]
    v_set = [25.0, 25.0, 20.0, 20.0, 20.0, 20.0]
    assert drive.set_speed_overshoot_kmh(rows(6, v_host_mps=down, set_speed_mps=v_set)) == 0.0
    # ... but after dipping below and rising over again, it counts
    dip = [*down, 19.5, 20.3]
    assert drive.set_speed_overshoot_kmh(
        rows(8, v_host_mps=dip, set_speed_mps=[*v_set, 20.0, 20.0])) == pytest.approx(1.08)
    assert drive.set_speed_overshoot_kmh(rows(6, mode="OFF")) is None


# ---------------------------------------------------------------------------- time gap
def _following(**over: Any) -> list[dict[str, Any]]:
    """12 s of ACC following a constant-speed Lo at 20 m/s, 32 m ahead: THW 1.6 s."""
    cols = {"mode": "ACC", "gap_lo_m": 32.0, "v_lo_mps": 20.0, "a_lo_mps2": 0.0,
            "v_host_mps": 20.0, "set_speed_mps": 25.0, **over}
    return rows(120, dt=0.1, **cols)


def test_time_gap_measures_the_steady_thw_against_the_effective_gap() -> None:
    r = parts("time_gap", _following())
    assert r["steady_actual"].value == pytest.approx(0.1 / 1.5) and r["steady_actual"].passed
    assert not parts("time_gap", _following(), tol_rel=0.05)["steady_actual"].passed
    _, blocks = judge([Expectation("time_gap", "time_gap", {"tol_rel": 0.1})], _following(), P)
    b = blocks["time_gap"]
    assert (b["selected_s"], b["effective_s"], b["steady_actual_s"]) == (1.5, 1.5, 1.6)
    assert b["following_windows"] == [[5.0, 11.9]]
    # host at v_set (not clearly below it) behind a Lo at v_set: it cannot close a longer gap,
    # so only a shorter one counts - 1.6 s against 1.5 passes with 0; 1.2 s (24 m) is 20 % short
    at_set = parts("time_gap", _following(set_speed_mps=20.5))["steady_actual"]
    assert at_set.judged and at_set.value == 0.0 and at_set.passed
    close = parts("time_gap", _following(set_speed_mps=20.5, gap_lo_m=24.0))["steady_actual"]
    assert close.value == pytest.approx(0.3 / 1.5) and not close.passed
    # ... and a Lo far beyond the held gap (30 m + 15 m) is no follow at all: not judged
    far = parts("time_gap", _following(set_speed_mps=20.5, gap_lo_m=60.0))["steady_actual"]
    assert far.value is None and not far.judged
    # stopped behind Lo: no THW to measure (and no division by zero)
    stopped = _following(v_host_mps=0.0, v_lo_mps=0.0, gap_lo_m=5.0)
    assert parts("time_gap", stopped)["steady_actual"].value is None


def test_time_gap_effective_is_the_setting_clamped_to_the_supported_range() -> None:
    assert drive.tau_range(P) == (0.8, 2.2)  # the parameter set's following.tau_min/max_s
    wide = P.replace(following=dataclasses.replace(P.following, tau_max_s=3.0))
    assert drive.tau_range(wide) == (0.8, 3.0)  # its one owner: the judge follows the set
    ok = parts("time_gap", _following(time_gap_set_s=3.0, time_gap_eff_s=2.2))["effective"]
    assert ok.passed and ok.value == pytest.approx(0.0)
    bad = parts("time_gap", _following(time_gap_set_s=3.0, time_gap_eff_s=3.0))["effective"]
    assert not bad.passed and bad.value == pytest.approx(0.8) and bad.limit == 0.05


# ---------------------------------------------------------------------------- TOML syntax
BASE = {"name": "t", "duration_s": 10.0, "host": {"speed_kmh": 80.0}}


def load(*expectations: dict[str, Any]) -> Any:
    return scenario_from_dict({**BASE, "expectations": list(expectations)}, "t.toml")


def test_default_kinds_judge_a_scenario_that_lists_none() -> None:
    sc = load({"kind": "no_collision"})
    assert [e.kind for e in sc.expectations] == ["no_collision", "iso15622", "comfort",
                                                 "time_gap", "no_fault_mode", "aeb"]
    assert sc.expectations[1].params["decel_high_mps2"] == 3.5


def test_opt_out_needs_a_written_reason() -> None:
    sc = load({"kind": "comfort", "enabled": False, "reason": "driver on the pedals"})
    assert "comfort" not in [e.kind for e in sc.expectations]
    assert [(o.kind, o.reason) for o in sc.opt_outs] == [("comfort", "driver on the pedals")]
    with pytest.raises(ScenarioError, match=r"t.toml: expectations\[0\].reason: is required"):
        load({"kind": "comfort", "enabled": False})
    with pytest.raises(ScenarioError, match=r"expectations\[0\].enabled: only a default kind"):
        load({"kind": "no_collision", "enabled": False, "reason": "x"})


def test_limits_may_be_tightened_never_loosened() -> None:
    sc = load({"kind": "iso15622", "decel_high_mps2": 3.0})
    (iso,) = [e for e in sc.expectations if e.kind == "iso15622"]
    assert iso.params["decel_high_mps2"] == 3.0 and iso.params["decel_low_mps2"] == 5.0
    with pytest.raises(ScenarioError) as exc:
        load({"kind": "no_collision"}, {"kind": "comfort", "a_des_std_mps2": 0.1})
    assert exc.value.file == "t.toml" and exc.value.field == "expectations[1].a_des_std_mps2"
    assert "may only tighten the default limit 0.05" in exc.value.problem
    with pytest.raises(ScenarioError, match=r"expectations\[1\].kind: default kind"):
        load({"kind": "comfort"}, {"kind": "comfort"})


def test_registry_errors_name_the_dotted_field() -> None:
    with pytest.raises(ScenarioError, match=r"expectations\[0\].modes\[1\]: must be one of"):
        load({"kind": "mode_sequence", "modes": ["ACC", "BOGUS"]})
    with pytest.raises(ScenarioError, match=r"expectations\[0\].limt_mps2: unknown key"):
        load({"kind": "max_decel", "limt_mps2": 3.0})
    with pytest.raises(ScenarioError, match=r"expectations\[0\].ge: give ge, le or both"):
        load({"kind": "min_speed_kmh"})
    old = load({"kind": "warning_within_s", "within_s": 1.0})
    assert old.expectations[0].kind == "warning_within"


def test_docs_table_is_generated_from_the_registry() -> None:
    tool = [sys.executable, str(REPO / "tools" / "expectation_table.py")]
    check = subprocess.run([*tool, "--check", str(REPO / "docs" / "scenarios.md")],
                           capture_output=True, text=True)
    assert check.returncode == 0, check.stderr
    printed = subprocess.run(tool, capture_output=True, text=True, check=True).stdout
    assert "| `iso15622` (default) |" in printed and "`max_gap_m`" in printed


# ---------------------------------------------------------------------------- run parameters
def test_the_runs_params_reach_the_judge(tmp_path: Path) -> None:
    # Lo 30 m ahead at the host's 20 m/s: eq. 11 needs thw_lo x 20 m (closing speed 0)
    data = rows(5, mode="ACC", gap_lo_m=30.0, v_lo_mps=20.0, v_host_mps=20.0)
    e = Expectation("min_gap_ge_safe", "lo", {"role": "lo", "thw_s": None, "ttc_s": None})
    (default,) = evaluate([e], data, run_params(None))
    assert default.passed and default.value == pytest.approx(30.0 - 1.41 * 20.0)
    file = tmp_path / "p.toml"
    file.write_text("[safety]\nthw_lo = 1.6\n")
    (changed,) = evaluate([e], data, run_params(str(file)))
    assert not changed.passed and changed.value == pytest.approx(30.0 - 1.6 * 20.0)


def test_the_launcher_judges_with_the_params_file_of_the_run(tmp_path: Path) -> None:
    import csv

    from hil.rig.launcher import RunConfig, build_summary
    from hil.trace import TRACE_COLUMNS
    from lcacc_ecu.can.bus import BusOptions

    sc = scenario_from_dict({**BASE, "expectations": [{"kind": "min_gap_ge_safe", "role": "lo"}]})
    with (tmp_path / "trace.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, TRACE_COLUMNS, restval=0.0, extrasaction="ignore")
        w.writeheader()
        for r in rows(5, mode="ACC", gap_lo_m=30.0, v_lo_mps=20.0, v_host_mps=20.0):
            w.writerow(r)
    file = tmp_path / "p.toml"
    file.write_text("[safety]\nthw_lo = 1.6\n")
    summaries = {}
    for label, params_file in (("default", None), ("file", str(file))):
        cfg = RunConfig(sc, "t", out_dir=tmp_path, params_file=params_file)
        summaries[label] = build_summary(cfg, BusOptions(None, None, None), tmp_path, 1.0, 0,
                                         None)
    margin = {k: s["checks"][0]["value"] for k, s in summaries.items()}
    assert margin["default"] == pytest.approx(30.0 - 1.41 * 20.0)
    assert margin["file"] == pytest.approx(30.0 - 1.6 * 20.0)
    assert summaries["file"]["iso15622"]["violations"] == 0
    assert summaries["file"]["comfort"]["note"].startswith("no steady window")


def test_a_host_still_accelerating_is_not_settled() -> None:
    # at its set speed but still accelerating at 0.2 m/s^2 until 8 s: the window starts at the
    # first row whose trailing 20 rows hold at most 10 accelerating ones (mean <= 0.1): 9.0 s
    acc = lambda t: 0.2 if t < 8.0 else 0.0  # noqa: E731
    wins = drive.steady_windows(rows(300, dt=0.1, v_host_mps=25.0, a_host_mps2=acc), 120.0)
    assert len(wins) == 1 and wins[0][0]["t_s"] == pytest.approx(9.0)


def test_a_run_that_sat_in_fault_fails_unless_the_scenario_injects_faults() -> None:
    from hil.judge.expectations import evaluate

    sc = load()
    fault_rows = rows(10, mode="FAULT")
    (res,) = [r for r in evaluate(sc.expectations, fault_rows, P) if r.name == "no_fault_mode"]
    assert not res.passed and res.value == pytest.approx(0.5) and res.limit == 0.0
    (ok,) = [r for r in evaluate(sc.expectations, rows(10, mode="ACC"), P)
             if r.name == "no_fault_mode"]
    assert ok.passed and ok.value == 0.0
    faulty = scenario_from_dict({**BASE, "faults": [
        {"message": "OBJ_LO", "kind": "drop", "at_s": 1.0, "duration_s": 1.0}]}, "t.toml")
    (exp,) = [r for r in evaluate(faulty.expectations, fault_rows, P)
              if r.name == "no_fault_mode"]
    assert exp.passed and exp.value == pytest.approx(0.5) and exp.limit is None


def test_takeover_within_and_no_takeover() -> None:
    tk = [1.0 if i >= 13 else 0.0 for i in range(40)]  # on from 1.3 s
    data = rows(40, dt=0.1, takeover=tk)
    on_time = evaluate([Expectation("takeover_within", "t", {"after_s": 1.0, "within_s": 0.5})],
                       data, P)[0]
    assert on_time.passed and on_time.value == pytest.approx(0.3)
    late = evaluate([Expectation("takeover_within", "t", {"after_s": 0.5, "within_s": 0.5})],
                    data, P)[0]
    assert not late.passed and late.value == pytest.approx(0.8)
    never = evaluate([Expectation("no_takeover", "n", {})], data, P)[0]
    assert not never.passed and never.value == 27.0
    assert evaluate([Expectation("no_takeover", "n", {})], rows(40, dt=0.1), P)[0].passed


def test_a_host_cruising_at_its_set_speed_behind_a_far_slower_lo_is_settled() -> None:
    # s2 after its lane change: CC/ACC at v_set 25 m/s, the new Lo 23.6 m/s 75 -> 62 m ahead
    # (the ECU holds 1.5 x 25 = 37.5 m): the host still closes on it at the set speed, which
    # is its reference until Lo is within 15 m beyond the held gap - a steady window, and no
    # "reached Lo's speed and never settled" for the transit through 23.6 on the way up
    v = lambda t: min(25.0, 22.0 + 1.0 * t)  # noqa: E731
    data = rows(300, dt=0.1, mode="ACC", v_host_mps=v, gap_lo_m=lambda t: 75.0 - 0.45 * t,
                v_lo_mps=23.6, a_lo_mps2=0.0)
    r = parts("comfort", data)
    assert r["unsettled_s"].value == 0.0
    wins = drive.steady_windows(data, 120.0)
    assert len(wins) == 1 and wins[0][0]["t_s"] == pytest.approx(5.0)
    # the same Lo within the held gap + 15 m: Lo's speed is the reference, the host above it
    near = rows(300, dt=0.1, mode="ACC", v_host_mps=25.0, gap_lo_m=45.0, v_lo_mps=23.6,
                a_lo_mps2=0.0)
    assert drive.steady_windows(near, 120.0) == []


def test_a_far_lo_closed_in_on_ends_the_steady_window_the_approach_is_no_steady_state() -> None:
    # a robustness_follow draw: cruising at v_set 25 m/s behind a slower Lo (22.5 m/s) 100 m
    # ahead, the held gap 2.2 x 25 = 55 m: steady at the set speed while Lo is far; at 70 m
    # (55 + 15, t = 12 s) the host brakes at 0.7 m/s^2 down to Lo's speed (t = 15.6 s). The
    # window of the cruise ends there, so no steady window holds the approach (its a_des std
    # was 0.24 m/s^2 in that draw: a transient judged as hunting)
    def v(t: float) -> float:
        return 25.0 if t < 12.0 else max(22.5, 25.0 - 0.7 * (t - 12.0))

    def gap(t: float) -> float:  # integral of v_lo - v_host
        if t < 12.0:
            return 100.0 - 2.5 * t
        u = min(t, 12.0 + 2.5 / 0.7) - 12.0
        return 70.0 - 2.5 * u + 0.35 * u * u

    a_des = lambda t: -0.7 if 12.0 <= t < 12.0 + 2.5 / 0.7 else 0.0  # noqa: E731
    data = rows(300, dt=0.1, mode="ACC", v_host_mps=v, gap_lo_m=gap, v_lo_mps=22.5,
                a_lo_mps2=0.0, time_gap_eff_s=2.2, a_des_mps2=a_des, a_host_mps2=a_des)
    wins = drive.steady_windows(data, 120.0)
    assert (wins[0][0]["t_s"], wins[0][-1]["t_s"]) == (5.0, pytest.approx(11.9))
    assert all(r["a_des_mps2"] == 0.0 for w in wins for r in w)  # no approach in any window
    assert parts("comfort", data)["a_des_std_steady_mps2"].value == 0.0
