"""The emergency-brake function: stages and demand by hand, and the ACC kept inside ISO 15622."""

from __future__ import annotations

import dataclasses
import math
from itertools import pairwise

import pytest

from lcacc_ecu.core.aeb import Aeb, next_aeb, time_to_collision
from lcacc_ecu.core.controller import Controller
from lcacc_ecu.core.envelope import command_limits, required_decel
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import (
    AebStage,
    DriverInputs,
    HostState,
    Inputs,
    LaneCamera,
    Mode,
    ObjectTrack,
    TurnSignal,
)

P = Params()
E = P.envelope
LIMIT = 3.325  # the ACC's deceleration limit above 20 m/s: 0.95 x ISO's 3.5


def test_stages_follow_the_need_against_the_accs_limit() -> None:
    off = Aeb()
    # below takeover_on (0.8 x limit): nothing; above it: the warning (takeover request) only
    assert next_aeb(off, 0.7 * LIMIT, LIMIT, False, math.inf, E).stage == AebStage.OFF
    warn = next_aeb(off, 0.9 * LIMIT, LIMIT, True, 4.0, E)
    assert (warn.stage, warn.demand_mps2, warn.ttc_s) == (AebStage.WARNING, 0.0, 4.0)
    # exactly at the limit the ACC still copes; above it the emergency function brakes
    assert not next_aeb(off, LIMIT, LIMIT, True, 3.0, E).braking
    part = next_aeb(off, 3.5, LIMIT, True, 3.0, E)
    assert part.stage == AebStage.PARTIAL and part.demand_mps2 == pytest.approx(1.3 * 3.5)
    # a demand beyond aeb_full_mps2 (5): FULL, capped at the hard limit
    full = next_aeb(part, 4.0, LIMIT, True, 2.0, E)
    assert full.stage == AebStage.FULL and full.demand_mps2 == pytest.approx(5.2)
    assert next_aeb(part, 9.0, LIMIT, True, 1.0, E).demand_mps2 == E.hard_decel_mps2
    assert next_aeb(part, math.inf, LIMIT, True, 0.5, E).demand_mps2 == E.hard_decel_mps2


def test_braking_holds_until_the_need_is_well_inside_the_accs_limit() -> None:
    braking = next_aeb(Aeb(), 3.5, LIMIT, True, 3.0, E)
    # the need falls under the limit: still braking (aeb_off = 0.7), never less than the ACC's
    held = next_aeb(braking, 0.72 * LIMIT, LIMIT, True, 3.0, E)
    assert held.braking and held.demand_mps2 == pytest.approx(LIMIT)  # max(1.3 x 2.39, 3.325)
    released = next_aeb(held, 0.69 * LIMIT, LIMIT, True, 3.0, E)
    assert released.stage == AebStage.WARNING and released.demand_mps2 == 0.0
    assert next_aeb(held, 0.69 * LIMIT, LIMIT, False, 3.0, E).stage == AebStage.OFF


def test_time_to_collision() -> None:
    assert time_to_collision(30.0, 25.0, 20.0) == pytest.approx(6.0)
    assert time_to_collision(30.0, 20.0, 25.0) == math.inf  # opening
    assert time_to_collision(math.nan, 25.0, 20.0) == math.inf


def _inputs(t: float, gap: float, v: float, v_lo: float, a_lo: float = 0.0) -> Inputs:
    return Inputs(t_s=t, host=HostState(True, 0.0, v, 0.0, 2000.0, 6),
                  camera=LaneCamera(True, 0.0, 0.0, 3.5, 0),
                  driver=DriverInputs(True, 0.0, acc_main=True, set_speed_mps=30.0,
                                      time_gap_s=1.5),
                  lo=ObjectTrack(True, True, 0.0, gap, v_lo - v, v_lo, a_lo))


def test_the_acc_stays_inside_iso_under_a_takeover_request_and_the_aeb_brakes_beyond() -> None:
    lim = command_limits(25.0, E).decel_mps2
    # a leader braking at 3 m/s^2, 40 m ahead at the same 25 m/s: needs 2.18 m/s^2
    # (625 / (2 (38 + 625 / 6))): a takeover request, the ACC brakes, no emergency braking
    ctrl = Controller(P)
    need = required_decel(40.0, 25.0, 25.0, -3.0, E.min_gap_m)
    assert 0.5 * lim < need < lim
    outs = [ctrl.step(_inputs(0.05 * k, 40.0, 25.0, 25.0, -3.0)) for k in range(40)]
    assert any(o.takeover for o in outs) or need < E.takeover_on * lim
    assert all(o.aeb < AebStage.PARTIAL for o in outs)
    assert min(o.a_des_mps2 for o in outs) >= -lim - 1e-9  # never beyond the ACC's authority
    # a stopped car 40 m ahead at 25 m/s needs 625 / 76 = 8.2 m/s^2: the emergency function
    # brakes, at the hard limit, reached at its own jerk (faster than the ACC's)
    ctrl = Controller(P)
    outs = [ctrl.step(_inputs(0.05 * k, 40.0 - 1.25 * k, 25.0, 0.0)) for k in range(1, 20)]
    assert outs[0].aeb == AebStage.FULL and outs[0].takeover
    assert outs[0].aeb_need_mps2 == pytest.approx(625.0 / 76.0, rel=0.05)
    assert outs[0].ttc_s == pytest.approx(38.75 / 25.0, rel=0.05)
    steps = [b.a_des_mps2 - a.a_des_mps2 for a, b in pairwise(outs)]
    assert min(steps) < -P.comfort.j_max * P.timing.T
    assert min(o.a_des_mps2 for o in outs) == pytest.approx(-E.hard_decel_mps2)


def test_the_paper_profile_has_no_emergency_function() -> None:
    from lcacc_ecu.config import load_profile

    paper = load_profile("paper")
    ctrl = Controller(paper)
    outs = [ctrl.step(_inputs(0.05 * k, 40.0 - 1.25 * k, 25.0, 0.0)) for k in range(1, 10)]
    assert all(o.aeb == AebStage.OFF and not o.takeover for o in outs)


def _manoeuvre_with_ld_alongside(offset_m: float) -> list:
    """A left change starts with room (Ld 80 m ahead); then a car that drew level is Ld, 1 m
    ahead and 1 m/s slower (H closing), while H is ``offset_m`` towards the line."""
    ctrl = Controller(P)
    v = 25.0
    cam = LaneCamera(True, 0.0, 0.0, 3.5, 0)
    drv = DriverInputs(True, 0.0, acc_main=True, set_speed_mps=30.0, time_gap_s=1.5,
                       turn_signal=TurnSignal.LEFT)
    host = HostState(True, 0.0, v, 0.0, 2000.0, 6)
    lo = ObjectTrack(True, True, 0.0, 60.0, 0.0, v, 0.0)
    far = ObjectTrack(True, True, 0.0, 80.0, 0.0, v, 0.0)
    ctrl.step(Inputs(0.0, host, cam, dataclasses.replace(drv, turn_signal=TurnSignal.OFF), lo))
    start = ctrl.step(Inputs(0.05, host, cam, drv, lo, far, far, far))
    assert start.mode == Mode.LCACC and not start.warning
    alongside = ObjectTrack(True, True, 0.0, 1.0, -1.0, v - 1.0, 0.0)
    cam = dataclasses.replace(cam, lat_offset_m=offset_m)
    return [ctrl.step(Inputs(0.05 * k, host, cam, drv, lo, alongside, far, far))
            for k in range(2, 22)]


def test_a_car_alongside_in_the_next_lane_is_not_in_the_path_until_h_moves_over() -> None:
    """Waiting in its own lane (progress 0), an Ld 1 m ahead is beside H, not in its path: no
    takeover request, no emergency braking (and the change, unsafe before H moved, is not
    assisted: ACC on Lo with the warning, modes rule 7). Once H is ld_in_path_progress over,
    Ld is in the path."""
    waiting = _manoeuvre_with_ld_alongside(0.0)
    assert all(o.mode == Mode.ACC and o.warning for o in waiting)
    assert all(o.aeb == AebStage.OFF and not o.takeover for o in waiting)
    begun = _manoeuvre_with_ld_alongside(0.5)  # begun (past 0.3 m), progress 0.14 < 0.25
    assert all(o.mode == Mode.LCACC for o in begun)
    assert all(o.aeb == AebStage.OFF and not o.takeover for o in begun)
    assert min(o.a_des_mps2 for o in begun) >= -command_limits(25.0, E).decel_mps2 - 1e-9
    moving = _manoeuvre_with_ld_alongside(E.ld_in_path_progress * 3.5 + 0.1)
    assert moving[0].lane_progress >= E.ld_in_path_progress
    assert any(o.aeb >= AebStage.PARTIAL for o in moving)
