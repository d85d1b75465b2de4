"""Traffic: scripted events are exact on a free road; IDM never drives through what is ahead."""

from __future__ import annotations

import itertools

import pytest

from hil.plant.traffic import (
    Body,
    BrakeEvent,
    LaneChangeEvent,
    SpeedEvent,
    Traffic,
    VehicleSpec,
    assign_roles,
    gap_between,
    role_gap,
)
from lcacc_ecu.core.types import Role

DT = 0.01


def run(traffic: Traffic, t_end: float, host_at=None, t0: float = 0.0) -> list[float]:
    """Advance from t0 to t_end; return the bumper gaps seen between consecutive vehicles."""
    t, gaps = t0, []
    while t < t_end - 1e-9:
        host = host_at(t) if host_at else None
        traffic.advance(t, DT, host)
        t += DT
        vs = sorted(traffic.vehicles, key=lambda v: v.x_m)
        gaps.extend(gap_between(a.body(t), b.body(t)) for b, a in itertools.pairwise(vs))
    return gaps


def test_speed_event_ramps_at_the_scripted_rate_on_a_free_road() -> None:
    tr = Traffic([VehicleSpec("lo", 0, 0.0, 80 / 3.6, events=(SpeedEvent(1.0, 70 / 3.6, 1.0),))],
                 3.5, 2)
    run(tr, 2.0)
    v = tr.vehicles[0]
    assert v.v_mps == pytest.approx(80 / 3.6 - 1.0, abs=0.02)  # 1 s at -1 m/s^2
    run(tr, 6.0, t0=2.0)  # 10 km/h at 1 m/s^2 takes 2.78 s: reached and held
    assert v.v_mps == pytest.approx(70 / 3.6, abs=0.01)


def test_brake_event_then_constant_speed() -> None:
    tr = Traffic([VehicleSpec("lo", 0, 0.0, 20.0, events=(BrakeEvent(0.0, 1.5, 10.0),))], 3.5, 2)
    run(tr, 10.0)
    assert tr.vehicles[0].v_mps == pytest.approx(5.0, abs=1e-6)
    # distance under constant deceleration: 20*10 - 0.5*1.5*100 = 125 m
    assert tr.vehicles[0].x_m == pytest.approx(125.0, abs=1e-6)
    run(tr, 15.0, t0=10.0)
    assert tr.vehicles[0].v_mps == pytest.approx(5.0, abs=1e-6)


def test_idm_never_collides_in_a_stop_and_go_wave() -> None:
    v0, n = 20.0, 12
    leader_events = []
    for k in range(3):  # three full stops from 20 m/s and restarts
        t0 = 5.0 + 40.0 * k
        leader_events += [BrakeEvent(t0, 4.0, 5.0), SpeedEvent(t0 + 12.0, v0, 1.5)]
    specs = [VehicleSpec("leader", 0, 0.0, v0, events=tuple(leader_events))]
    specs += [VehicleSpec(f"f{i}", 0, -i * (4.5 + 2.0 + 1.5 * v0), v0) for i in range(1, n)]
    tr = Traffic(specs, 3.5, 1)
    gaps = run(tr, 130.0)
    assert min(gaps) > 1.0  # IDM keeps at least about its standstill distance
    assert min(v.v_mps for v in tr.vehicles) >= 0.0
    order = [v.name for v in sorted(tr.vehicles, key=lambda v: -v.x_m)]
    assert order == [s.name for s in specs]  # nobody passed through anybody


def test_rear_vehicle_brakes_for_the_host_emergency_stop() -> None:
    tr = Traffic([VehicleSpec("ro", 0, -(4.5 + 30.0), 25.0)], 3.5, 2)

    def host(t: float) -> Body:  # host brakes at 8 m/s^2 from 25 m/s at t = 1 s
        tb = min(max(t - 1.0, 0.0), 25.0 / 8.0)
        x = 25.0 * min(t, 1.0) + 25.0 * tb - 4.0 * tb**2
        return Body(x, max(25.0 - 8.0 * tb, 0.0), 4.5, 0.0, 1.8)

    gaps = [gap_between(host(t), tr.vehicles[0].body(t)) for t in [0.0]]
    t = 0.0
    while t < 10.0:
        tr.advance(t, DT, host(t))
        t += DT
        gaps.append(gap_between(host(t), tr.vehicles[0].body(t)))
    assert min(gaps) > 0.0


def test_scripted_rear_vehicle_keeps_its_speed_behind_a_braking_host() -> None:
    """reacts_to_host = False: the paper's Ro/Rd, which keep their scripted speed."""
    specs = [VehicleSpec("ro", 0, -(4.5 + 60.0), 25.0, reacts_to_host=False),
             VehicleSpec("rd", 0, -(4.5 + 200.0), 25.0, reacts_to_host=False)]
    tr = Traffic(specs, 3.5, 2)
    t = 0.0
    while t < 3.0:  # the host brakes at 2 m/s^2 from 25 m/s 60 m ahead of Ro
        host = Body(25.0 * t - t**2, 25.0 - 2.0 * t, 4.5, 0.0, 1.8)
        tr.advance(t, DT, host)
        t += DT
    assert tr.vehicles[0].v_mps == pytest.approx(25.0)
    reactive = Traffic([VehicleSpec("ro", 0, -(4.5 + 60.0), 25.0)], 3.5, 2)
    t = 0.0
    while t < 3.0:
        reactive.advance(t, DT, Body(25.0 * t - t**2, 25.0 - 2.0 * t, 4.5, 0.0, 1.8))
        t += DT
    assert reactive.vehicles[0].v_mps < 24.0


def test_a_scripted_rear_vehicle_ignores_everyone_ahead_not_only_the_host() -> None:
    """Issue 24: the paper's scripted Ro ignored H but IDM-followed Lo, through H (3.8 cm
    behind H's bumper at 80 km/h in s2). Scripted, it drives its script: 25 m/s behind a
    vehicle doing 20 m/s, it keeps 25 m/s; following the traffic it would slow to it."""
    lead = VehicleSpec("lo", 0, 40.0, 20.0)
    for scripted, expect_slowed in ((True, False), (False, True)):
        ro = VehicleSpec("ro", 0, -20.0, 25.0, reacts_to_host=False, scripted=scripted)
        tr = Traffic([lead, ro], 3.5, 2)
        t = 0.0
        while t < 4.0:
            tr.advance(t, DT, None)
            t += DT
        assert (tr.vehicles[1].v_mps < 24.0) is expect_slowed
        if scripted:
            assert tr.vehicles[1].v_mps == pytest.approx(25.0)


def test_vehicles_in_other_lanes_are_ignored_until_they_overlap() -> None:
    slow = VehicleSpec("slow", 1, 30.0, 10.0)
    fast = VehicleSpec("fast", 0, 0.0, 20.0)
    tr = Traffic([slow, fast], 3.5, 2)
    run(tr, 5.0)
    assert tr.by_name("fast").v_mps == pytest.approx(20.0)  # different lanes: no interaction


def test_lane_change_event_moves_the_vehicle_and_roles_follow_its_centre() -> None:
    cut = VehicleSpec("cut", 1, 20.0, 20.0, events=(LaneChangeEvent(0.0, 0, 4.0),))
    tr = Traffic([cut], 3.5, 2)

    def host(t: float) -> Body:
        return Body(20.0 * t, 20.0, 4.5, 0.0, 1.8)

    run(tr, 1.0, host)
    assert assign_roles(tr, 1.0, host(1.0), 0, 1)[Role.LD] is tr.vehicles[0]
    run(tr, 4.0, host, t0=1.0)  # t = 4: in lane 0 now
    roles = assign_roles(tr, 4.0, host(4.0), 0, 1)
    assert roles[Role.LO] is tr.vehicles[0] and roles[Role.LD] is None
    assert role_gap(tr.vehicles[0], 4.0, host(4.0)) >= 0.0


def test_roles_pick_the_nearest_in_each_lane() -> None:
    specs = [VehicleSpec("a", 0, 50.0, 20.0), VehicleSpec("b", 0, 30.0, 20.0),
             VehicleSpec("c", 0, -30.0, 20.0), VehicleSpec("d", 1, -10.0, 20.0),
             VehicleSpec("e", 1, -40.0, 20.0)]
    tr = Traffic(specs, 3.5, 2)
    host = Body(0.0, 20.0, 4.5, 0.0, 1.8)
    roles = assign_roles(tr, 0.0, host, 0, 1)
    assert {r: (v.name if v else None) for r, v in roles.items()} == {
        Role.LO: "b", Role.RO: "c", Role.LD: None, Role.RD: "d"}
    assert role_gap(roles[Role.LO], 0.0, host) == pytest.approx(30.0 - 4.5)
    assert assign_roles(tr, 0.0, host, 0, None)[Role.RD] is None


def test_a_lane_change_waits_for_room_beside_and_behind() -> None:
    """Issue 30: a cutter at 20 m/s due to move into lane 0 while a host at 25 m/s is alongside
    waits; it steers only once the host is GAP_ACCEPT_MIN_M (2 m) clear ahead of it. A host
    behind closing at 5 m/s must be further back than 5 x GAP_ACCEPT_TTC_S (2 s) = 10 m."""
    cut = VehicleSpec("cut", 1, 0.0, 20.0, events=(LaneChangeEvent(0.0, 0, 4.0),))
    tr = Traffic([cut], 3.5, 2)

    def host(t: float) -> Body:
        return Body(-2.0 + 25.0 * t, 25.0, 4.5, 0.0, 1.8)  # alongside at t = 0

    centre, started, t = tr.vehicles[0].y_m(0.0), None, 0.0
    while started is None and t < 5.0:
        tr.advance(t, DT, host(t))
        if tr.vehicles[0].y_m(t + 1.0) < centre - 0.01:  # its planned path leaves the lane
            started = t
        t += DT
    # clear ahead by 2 m: host centre 4.5 + 2 = 6.5 m ahead of the cutter's, at 5 m/s relative
    assert started is not None and started == pytest.approx((6.5 + 2.0) / 5.0, abs=0.05)
    behind = Traffic([VehicleSpec("cut", 1, 0.0, 20.0,
                                  events=(LaneChangeEvent(0.0, 0, 4.0),))], 3.5, 2)
    me = behind.vehicles[0]
    assert not behind.has_room(me, 0, 0.0, Body(-13.0, 25.0, 4.5, 0.0, 1.8))  # 8.5 m, < 10 m
    assert behind.has_room(me, 0, 0.0, Body(-15.0, 25.0, 4.5, 0.0, 1.8))  # 10.5 m behind
    assert behind.has_room(me, 0, 0.0, Body(-8.0, 15.0, 4.5, 0.0, 1.8))  # 3.5 m, not closing
    assert not behind.has_room(me, 0, 0.0, Body(6.0, 20.0, 4.5, 0.0, 1.8))  # 1.5 m ahead
    ignores = Traffic([VehicleSpec("cut", 1, 0.0, 20.0, reacts_to_host=False)], 3.5, 2)
    assert ignores.has_room(ignores.vehicles[0], 0, 0.0, Body(0.0, 25.0, 4.5, 0.0, 1.8))
