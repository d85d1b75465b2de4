"""Radar + V2V fusion (core/fusion.py) and its fallbacks, against hand computations."""

from __future__ import annotations

import dataclasses
import math

import pytest

from lcacc_ecu.core.controller import Controller
from lcacc_ecu.core.fusion import (
    FusionParams,
    RadarEstimate,
    RoleMemory,
    V2VLossMeter,
    cooperative,
    fuse_role,
    radar_looks,
    source_mask,
)
from lcacc_ecu.core.params import Mss, Params
from lcacc_ecu.core.types import (
    DriverInputs,
    HostState,
    Inputs,
    Lane,
    LaneCamera,
    ObjectTrack,
    RadarObject,
    Role,
    Source,
    V2VObject,
)
from lcacc_ecu.core.warning import assess_lane_change, mss_speed
from lcacc_ecu.guard import Plausibility

P = FusionParams()
RADAR = RadarObject(True, True, 0.0, 30.0, -2.0, Lane.OWN, 7)
V2V = V2VObject(True, 0.2, 18.0, -1.0, 31.0, 7)
V_H, A_H = 20.0, 0.0


def fuse(radar: RadarObject = RADAR, v2v: V2VObject = V2V, role: Role = Role.LO,
         prev: RadarEstimate | RoleMemory | None = None, now: float = 10.0):
    """(track, radar filter kept) of one cycle; ``prev`` a filter or a whole memory."""
    memory = prev if isinstance(prev, RoleMemory) or prev is None else RoleMemory(prev)
    track, kept = fuse_role(memory, radar, v2v, V_H, A_H, now, role, P)
    return track, kept.radar


def test_both_sources_gap_from_radar_speed_from_v2v_extrapolated_by_its_age() -> None:
    t, est = fuse()
    assert t.usable and t.source == Source.RADAR | Source.V2V
    assert (t.gap_m, t.rel_speed_mps) == (30.0, -2.0)  # radar
    assert t.speed_mps == pytest.approx(18.0 - 1.0 * 0.2)  # 17.8: v + a * age
    assert t.accel_mps2 == -1.0 and t.v2v_age_s == 0.2 and t.age_s == 0.0
    assert est == RadarEstimate(7, 10.0, 18.0, -1.0)  # filter started, held at V2V's accel


@pytest.mark.parametrize("v2v", [
    V2VObject(),  # never received
    dataclasses.replace(V2V, valid=False),  # timed out
    dataclasses.replace(V2V, age_s=0.61),  # older than fusion.v2v_max_age_s (0.6)
    dataclasses.replace(V2V, object_id=8),  # another vehicle's (role handover)
    V2VObject(True, 0.0),  # OBJECT_ID 0: the OBU cleared the role
])
def test_stale_or_foreign_v2v_leaves_a_radar_only_track(v2v: V2VObject) -> None:
    t, _ = fuse(v2v=v2v)
    assert t.usable and t.source == Source.RADAR and math.isinf(t.v2v_age_s)
    assert t.speed_mps == 18.0  # host 20 + relative -2
    assert t.accel_mps2 == 0.0  # a new filter knows no acceleration yet


def test_radar_only_acceleration_is_the_alpha_beta_filter_by_hand() -> None:
    prev = RadarEstimate(7, 9.95, 18.5, -0.5)  # last radar frame 50 ms ago
    t, est = fuse(v2v=V2VObject(), prev=prev)
    pred = 18.5 + 0.05 * -0.5  # 18.475
    res = 18.0 - pred  # -0.475
    assert est is not None
    assert est.speed_mps == pytest.approx(pred + 0.2 * res)  # alpha 0.2: 18.38
    assert est.accel_mps2 == pytest.approx(-0.5 + 0.022 / 0.05 * res)  # beta 0.022: -0.709
    assert t.accel_mps2 == est.accel_mps2 and t.speed_mps == 18.0
    _, again = fuse(v2v=V2VObject(), prev=est)  # the same radar frame: not used twice
    assert again == est


def test_the_filter_converges_on_a_braking_leader() -> None:
    est, v_obj = None, 20.0
    for k in range(120):  # 6 s of a leader braking at 2 m/s^2 behind a constant host
        v_obj -= 2.0 * 0.05
        radar = RadarObject(True, True, 0.0, 40.0, v_obj - V_H, Lane.OWN, 7)
        t, memory = fuse_role(RoleMemory(est), radar, V2VObject(), V_H, 0.0, k * 0.05, Role.LO,
                              P)
        est = memory.radar
    assert t.accel_mps2 == pytest.approx(-2.0, abs=0.05)


def test_v2v_loss_hands_over_without_a_jump_in_acceleration() -> None:
    _, est = fuse()
    t, _ = fuse(v2v=V2VObject(), prev=est, now=10.05)
    assert t.source == Source.RADAR
    # the filter continues from V2V's -1.0; one residual of 18 - (18 - 0.05) = 0.05 m/s
    assert t.accel_mps2 == pytest.approx(-1.0 + 0.022 / 0.05 * 0.05)


def test_v2v_only_gap_extrapolated_and_shortened_by_the_margin() -> None:
    unseen = RadarObject(present=False, valid=True, age_s=0.0)
    far = dataclasses.replace(V2V, gap_m=231.0)  # beyond the front radar's 200 m
    t, est = fuse(radar=unseen, v2v=far, role=Role.LD)
    # rel over the age: (18 - 0.5 * 1 * 0.2) - 20 = -2.1 m/s; gap 231 - 2.1 * 0.2 - 3 m margin
    assert t.usable and t.source == Source.V2V and est is None
    assert t.gap_m == pytest.approx(231.0 - 2.1 * 0.2 - 3.0)
    assert t.speed_mps == pytest.approx(17.8) and t.rel_speed_mps == pytest.approx(-2.2)
    behind = dataclasses.replace(V2V, gap_m=131.0)  # beyond the corner radars' 80 m
    rear, _ = fuse(radar=unseen, v2v=behind, role=Role.RD)  # a slower Rd falls back
    assert rear.gap_m == pytest.approx(131.0 + 2.1 * 0.2 - 3.0)


@pytest.mark.parametrize(("role", "gap", "looks"), [
    (Role.LO, 0.0, True), (Role.LO, 180.0, True), (Role.LO, 181.0, False),
    (Role.LD, 10.0, False), (Role.LD, 10.5, True), (Role.LD, 180.0, True),
    (Role.RO, 70.0, True), (Role.RO, 71.0, False), (Role.RD, 9.0, False), (Role.RD, 40.0, True),
])
def test_where_the_radar_looks(role: Role, gap: float, looks: bool) -> None:
    assert radar_looks(role, gap, P) is looks


def test_a_v2v_car_where_the_radar_looks_and_sees_nothing_is_implausible() -> None:
    """Issue 25's phantom: valid V2V_LO frames claiming a car 31 m ahead on an empty road
    braked the car at -7 m/s^2 to a standstill. The working radar sees nothing there: the
    track is invalid (a lost Lo: CC capped at the speed of the moment, no braking for it)."""
    phantom, memory = fuse_role(None, RadarObject(present=False, valid=True, age_s=0.0), V2V,
                                V_H, A_H, 10.0, Role.LO, P)
    assert phantom.present and not phantom.valid and not phantom.usable
    assert phantom.source == Source.NONE and memory == RoleMemory()


def test_fused_speeds_stay_inside_the_range_a_track_can_carry() -> None:
    """Found by the supervision fuzz test: a V2V speed at its 69.45 m/s maximum extrapolated
    by 15 m/s^2 over 0.3 s gave 69.454 m/s. Every source is clamped to [0, speed_max_mps]."""
    fast = V2VObject(True, 0.3, 69.45, 15.0, 31.0, 7)
    unseen = RadarObject(present=False, valid=True, age_s=0.0)
    far = dataclasses.replace(fast, gap_m=240.0)  # V2V only: beyond the radar
    assert fuse(radar=unseen, v2v=far)[0].speed_mps == P.speed_max_mps
    assert fuse(v2v=fast)[0].speed_mps == P.speed_max_mps  # radar + V2V
    closing = dataclasses.replace(RADAR, rel_speed_mps=60.0)  # host 20 + 60: radar only
    assert fuse(radar=closing, v2v=V2VObject())[0].speed_mps == P.speed_max_mps
    braking = V2VObject(True, 0.5, 1.0, -15.0, 31.0, 7)  # 1 - 7.5: stopped, not reversing
    assert fuse(v2v=braking)[0].speed_mps == 0.0


def test_failed_radar_is_not_bridged_and_nothing_seen_is_absent() -> None:
    failed, _ = fuse(radar=dataclasses.replace(RADAR, valid=False))
    assert failed.present and not failed.valid
    for v2v in (V2VObject(), V2VObject(True, 0.0)):  # none, or the role cleared
        absent, _ = fuse(radar=RadarObject(present=False, valid=True, age_s=0.0), v2v=v2v)
        assert absent == ObjectTrack(present=False, valid=True, age_s=0.0)


def test_cooperative_and_source_mask() -> None:
    both = ObjectTrack(True, True, 0.0, 30.0, 0.0, 20.0)  # default source: radar + V2V
    radar = dataclasses.replace(both, source=Source.RADAR)
    assert cooperative(both, both) and not cooperative(both, radar)
    assert cooperative(both, ObjectTrack())  # an absent leader needs no V2V
    v2v = dataclasses.replace(both, source=Source.V2V)
    assert source_mask((both, radar, ObjectTrack(), v2v)) == 0b10_00_01_11


def test_loss_meter_by_hand() -> None:
    m = V2VLossMeter(period_s=0.1, window_s=1.0)
    for k in range(20):  # 1 s, 2 roles present: 20 messages expected, one every other cycle
        got = m.update(k * 0.05, 0.05, 2, 1 if k % 2 else 0)  # 10 received
    assert got == pytest.approx(0.5)
    for k in range(20, 40):
        got = m.update(k * 0.05, 0.05, 2, 1)
    assert got == 0.0  # every cycle one of two (2 x 0.5 expected): nothing lost


def test_mss_uses_the_estimated_acceleration_with_its_margin() -> None:
    p = Mss()
    ld = ObjectTrack(True, True, 0.0, 30.0, -2.0, 18.0, -1.0, source=Source.RADAR)
    # leader slower after tau_re at a - margin: 18 + (-1 - 0.5) * 0.8 = 16.8 m/s
    assert mss_speed(ld, False, p) == pytest.approx(18.0 - 1.5 * p.tau_re)
    rd = ObjectTrack(True, True, 0.0, 30.0, 2.0, 22.0, 0.2, source=Source.RADAR)
    assert mss_speed(rd, True, p) == pytest.approx(22.0 + 0.7 * p.tau_re)  # faster
    coasting = dataclasses.replace(rd, accel_mps2=-1.0)  # -1 + 0.5 < 0: its own speed
    assert mss_speed(coasting, True, p) == 22.0
    assert mss_speed(dataclasses.replace(ld, source=Source.RADAR | Source.V2V), False, p) == 18.0
    fresh = dataclasses.replace(rd, source=Source.RADAR | Source.V2V)
    a = assess_lane_change(20.0, ObjectTrack(), ObjectTrack(), ObjectTrack(), fresh, 1.0, p)
    b = assess_lane_change(20.0, ObjectTrack(), ObjectTrack(), ObjectTrack(), rd, 1.0, p)
    assert b.spacing[Role.RD].required_m > a.spacing[Role.RD].required_m  # wider when estimated


def test_lcacc_weights_fall_back_to_the_radar_acc_switch_without_v2v() -> None:
    ctrl = Controller(Params())
    from lcacc_ecu.core.modes import ModeState
    from lcacc_ecu.core.types import Inputs, Mode
    from lcacc_ecu.core.weights import acc_baseline_weights

    s = ModeState(mode=Mode.LCACC)
    lo = ObjectTrack(True, True, 0.0, 30.0, 0.0, 20.0)
    ld = ObjectTrack(True, True, 0.0, 40.0, 0.0, 20.0)
    coop = ctrl._lambdas(s, Inputs(0.0, lo=lo, ld=ld), 0.3, 1.5)
    radar_ld = dataclasses.replace(ld, source=Source.RADAR)
    fallback = ctrl._lambdas(s, Inputs(0.0, lo=lo, ld=radar_ld), 0.3, 1.5)
    assert fallback == acc_baseline_weights(0.3) == (1.0, 0.0)  # Lo until the line
    assert coop != fallback  # the fuzzy weights blend Ld in already


BLIND = RadarObject(present=False, valid=True, age_s=0.0)  # the radar works and sees nobody
BESIDE = V2VObject(True, 0.1, 22.0, 0.0, 4.0, 9)  # Rd beside the host, by V2V alone


def test_a_blind_zone_vehicle_whose_v2v_goes_silent_is_unverified_not_gone() -> None:
    """Issue 25: a dropped V2V_RD made the Rd beside the host absent and the driver changed
    lanes into it. Silence now leaves it present and invalid (the lane change is refused as
    for a lost sensor) until evidence says the role is empty."""
    seen, memory = fuse_role(None, BLIND, BESIDE, 22.0, 0.0, 10.0, Role.RD, P)
    assert seen.usable and seen.source == Source.V2V and memory.blind_id == 9
    for silent in (dataclasses.replace(BESIDE, valid=False),  # timed out, or bad CRCs
                   dataclasses.replace(BESIDE, age_s=0.7)):  # stale
        lost, kept = fuse_role(memory, BLIND, silent, 22.0, 0.0, 10.3, Role.RD, P)
        assert lost.present and not lost.valid and not lost.usable
        assert lost.object_id == 9 and lost.source == Source.NONE and kept == memory
    # evidence of an empty role: the OBU's "nobody", or the radar taking the role over
    gone, cleared = fuse_role(memory, BLIND, V2VObject(True, 0.0), 22.0, 0.0, 10.3, Role.RD, P)
    assert not gone.present and gone.valid and cleared.blind_id == 0
    radar = RadarObject(True, True, 0.0, 6.0, 0.5, Lane.LEFT, 9)
    by_radar, mem = fuse_role(memory, radar, dataclasses.replace(BESIDE, valid=False), 22.0,
                              0.0, 10.3, Role.RD, P)
    assert by_radar.valid and by_radar.source == Source.RADAR and mem.blind_id == 0


def test_a_far_vehicle_whose_v2v_is_lost_is_absent_as_before() -> None:
    """Beyond the blind zone a vehicle cannot come close unseen: the radar reports it first."""
    far = V2VObject(True, 0.1, 30.0, 0.0, 120.0, 5)  # a fast Rd 120 m back, beyond 80 m radar
    _, memory = fuse_role(None, BLIND, far, 22.0, 0.0, 10.0, Role.RD, P)
    assert memory.blind_id == 0
    lost, _ = fuse_role(memory, BLIND, dataclasses.replace(far, valid=False), 22.0, 0.0, 10.3,
                        Role.RD, P)
    assert not lost.present and lost.valid


def test_a_leader_pulling_away_beyond_the_v2v_gaps_range_is_absent_not_lost() -> None:
    """robustness_lane_change: a Lo 4.8 m/s faster than H, V2V only (beyond the radar), went
    past 250 m. V2V_LO_GAP saturates there, so the gap read constant while the speeds said it
    pulled away: the plausibility guard found the gap rate implausible, marked Lo lost, and
    the coasting cap braked the car from 97 towards 0 km/h on an empty road. A saturated
    GNSS gap now means "that far or farther": the role is absent."""
    nothing = RadarObject(present=False, valid=True, age_s=0.0)  # works, sees nothing there
    v_h, v_lo = 27.0, 31.76
    plaus = Plausibility()
    seen = []
    memory: RoleMemory | None = None
    for k in range(200):  # 240 m -> 287 m over 10 s
        t = 0.05 * k
        gap = min(240.0 + (v_lo - v_h) * t, 250.0)  # what the frame carries
        gap = round(gap / 0.0625) * 0.0625
        w = V2VObject(True, 0.05, v_lo, 0.0, gap, 2)
        lo, kept = fuse_role(memory, nothing, w, v_h, 0.0, t, Role.LO, P)
        memory = kept
        inputs = Inputs(t, HostState(True, 0.0, v_h, 0.0, 2000.0, 6), LaneCamera(), DriverInputs(),
                        lo)
        plaus.update(inputs, t, {Role.LO: True})
        seen.append(plaus.apply(inputs).lo)
    before = [tr for k, tr in enumerate(seen) if 240.0 + (v_lo - v_h) * 0.05 * k < 249.9]
    assert before and all(tr.present and tr.valid and tr.source == Source.V2V for tr in before)
    assert not seen[-1].present and seen[-1].valid  # absent: no Lo to follow, none lost
    assert all(tr.valid for tr in seen)  # never lost on the way
    assert plaus.events == {}
