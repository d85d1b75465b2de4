"""ISO 15622 authority, required deceleration, takeover request, time gap: hand-computed."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest

from lcacc_ecu.core.controller import (
    Controller,
    effective_time_gap,
    hold_gap,
    leader_floor_params,
    rd_closing_inside,
)
from lcacc_ecu.core.envelope import (
    Takeover,
    command_limits,
    iso_limits,
    next_takeover,
    required_decel,
)
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import (
    DriverInputs,
    HostState,
    Inputs,
    LaneCamera,
    ObjectTrack,
)
from lcacc_ecu.core.warning import assess_lane_change

P = Params()
E = P.envelope


@pytest.mark.parametrize(("v", "decel", "accel", "jerk"), [
    (0.0, 5.0, 4.0, 5.0),  # below 5 m/s: the low-speed limits
    (5.0, 5.0, 4.0, 5.0),
    (12.5, 4.25, 3.0, 3.75),  # half way: (5 + 3.5) / 2, (4 + 2) / 2, (5 + 2.5) / 2
    (20.0, 3.5, 2.0, 2.5),
    (40.0, 3.5, 2.0, 2.5),  # above 20 m/s: the high-speed limits
])
def test_iso_limits_by_speed(v: float, decel: float, accel: float, jerk: float) -> None:
    lim = iso_limits(v, E)
    assert (lim.decel_mps2, lim.accel_mps2, lim.jerk_mps3) == pytest.approx((decel, accel, jerk))
    cmd = command_limits(v, E)
    assert cmd.decel_mps2 == pytest.approx(0.95 * decel)  # the margin inside ISO


def test_required_decel_hand_values() -> None:
    # no closing: nothing needed; a stopped car 30 m ahead at 30 m/s: 900 / (2 x 28)
    assert required_decel(20.0, 25.0, 26.0, 0.0, 2.0) == 0.0
    assert required_decel(30.0, 30.0, 0.0, 0.0, 2.0) == pytest.approx(900.0 / 56.0)
    # closing 5 m/s on a leader braking at 1.5 m/s^2, 20 m: the speeds meet while it moves
    # (2 x 18 / 5 = 7.2 s < 20 / 1.5 s): 1.5 + 25 / 36
    assert required_decel(20.0, 25.0, 20.0, -1.5, 2.0) == pytest.approx(1.5 + 25.0 / 36.0)
    # same speed, leader braking at 3 m/s^2 from 25 m/s, 40 m: it stops first (104.2 m):
    # 625 / (2 (38 + 625 / 6))
    assert required_decel(40.0, 25.0, 25.0, -3.0, 2.0) == pytest.approx(
        625.0 / (2.0 * (38.0 + 625.0 / 6.0)))
    assert required_decel(1.5, 10.0, 9.0, 0.0, 2.0) == math.inf  # inside the minimum gap
    assert required_decel(math.nan, 10.0, 9.0, 0.0, 2.0) == 0.0


def test_takeover_turns_on_above_its_fraction_and_holds_before_it_ends() -> None:
    limit = 3.0
    t = Takeover()
    assert not next_takeover(t, 0.8 * limit, limit, 0.0, E).active  # exactly at: not above
    on = next_takeover(t, 0.81 * limit, limit, 1.0, E)
    assert on.active and on.since_s == 1.0
    assert next_takeover(on, 0.0, limit, 2.9, E).active  # held 2 s
    assert not next_takeover(on, 0.49 * limit, limit, 3.0, E).active
    assert next_takeover(on, 0.51 * limit, limit, 10.0, E).active  # still needed


@pytest.mark.parametrize(("selected", "effective"), [
    (1.0, 1.0), (0.5, 0.8), (3.0, 2.2), (1.44, 1.4), (1.46, 1.5), (math.nan, 1.5), (-1.0, 1.5),
])
def test_effective_time_gap_clamps_and_rounds(selected: float, effective: float) -> None:
    assert effective_time_gap(selected, P) == pytest.approx(effective)


def test_hold_gap_is_the_iso_time_gap_with_the_standstill_floor() -> None:
    assert hold_gap(1.0, 25.0, P) == 25.0  # clearance / speed = the setting
    assert hold_gap(1.0, 2.0, P) == P.following.d_safe  # 5 m at a crawl


def test_leader_floor_stays_below_the_tracking_target() -> None:
    short = leader_floor_params(P, 1.0).safety
    assert short.thw_lo == pytest.approx(0.8) and short.thw_ld == pytest.approx(0.8)
    long = leader_floor_params(P, 2.2).safety  # 0.8 x 2.2 = 1.76 > Table II: the paper's
    assert long.thw_lo == P.safety.thw_lo and long.thw_ld == P.safety.thw_ld
    assert long.thw_rd == P.safety.thw_rd  # rear vehicles keep Table II


def test_rd_closing_inside_its_safe_distance() -> None:
    rd = ObjectTrack(present=True, valid=True, age_s=0.0, gap_m=30.0, speed_mps=28.0)
    assert rd_closing_inside(rd, 25.0, P)  # 30 m < 1.78 x 28 = 49.8 m, and faster
    assert not rd_closing_inside(rd, 29.0, P)  # slower than H: not closing
    far = ObjectTrack(present=True, valid=True, age_s=0.0, gap_m=60.0, speed_mps=28.0)
    assert not rd_closing_inside(far, 25.0, P)


def test_mss_never_refuses_while_lo_is_at_the_gap_the_ecu_holds() -> None:
    # following at 1.0 s x 25 m/s = 25 m; eq. 1's Lo term alone wants 1.0 x 25 = 25 m x style
    lo = ObjectTrack(present=True, valid=True, age_s=0.0, gap_m=23.0, speed_mps=25.0)
    none = ObjectTrack()
    strict = assess_lane_change(25.0, lo, none, none, none, 1.0, P.mss)
    # without the ECU's own gap 23 < 25, and not closing: an escape, which asks only 2 m
    assert strict.safe and strict.spacing[0].required_m == pytest.approx(P.mss.escape_gap_m)
    held = assess_lane_change(25.0, lo, none, none, none, 1.5, P.mss, hold_gap(1.0, 25.0, P))
    assert held.safe and held.spacing[0].required_m == pytest.approx(0.9 * 25.0)


def _inputs(t: float, gap: float, v: float, v_lo: float, time_gap: float = 1.5) -> Inputs:
    return Inputs(t_s=t, host=HostState(True, 0.0, v, 0.0, 2000.0, 6),
                  camera=LaneCamera(True, 0.0, 0.0, 3.5, 0),
                  driver=DriverInputs(True, 0.0, acc_main=True, set_speed_mps=v,
                                      time_gap_s=time_gap),
                  lo=ObjectTrack(True, True, 0.0, gap, v_lo - v, v_lo, 0.0))


def test_controller_reports_the_gap_it_targets_and_raises_takeover_for_a_stopped_car() -> None:
    ctrl = Controller(P)
    out = ctrl.step(_inputs(0.0, 60.0, 25.0, 25.0, time_gap=0.6))
    assert out.time_gap_s == pytest.approx(0.8) and not out.takeover  # clamped, reported
    # a stopped car 40 m ahead at 25 m/s needs 625 / 76 = 8.2 m/s^2: takeover, hard braking
    outs = [ctrl.step(_inputs(0.05 * k, 40.0 - 1.25 * k, 25.0, 0.0)) for k in range(1, 8)]
    assert all(o.takeover for o in outs)
    steps = [b.a_des_mps2 - a.a_des_mps2 for a, b in pairwise(outs)]
    assert min(steps) < -P.comfort.j_max * P.timing.T  # beyond the ACC's jerk: hard authority
    assert min(o.a_des_mps2 for o in outs) >= -E.hard_decel_mps2 - 1e-9


def test_the_cruising_request_is_the_following_one_without_weights() -> None:
    import dataclasses

    from lcacc_ecu.core.controller import without_weights
    from lcacc_ecu.core.mpc import MpcRequest, VehiclePrediction

    veh = VehiclePrediction(30.0, 20.0, -0.5)
    req = MpcRequest(21.0, 0.2, -0.3, 25.0, 1.2, veh, veh, veh, veh, 0.7, 0.2, False, False,
                     (-3.0, 1.5), 2.2, False)
    assert without_weights(req) == dataclasses.replace(req, lambda_lo=0.0, lambda_ld=0.0)
