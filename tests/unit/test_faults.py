"""Faults: frame transforms per kind, the plant watchdog, [[faults]] and fault expectations,
live fault/flood injection, and the degradation policy of the controller (docs/faults.md)."""

from __future__ import annotations

import dataclasses
import math

import can
import pytest

from hil.judge.expectations import evaluate
from hil.rig.frame_faults import FrameFaults
from hil.rig.watchdog import Watchdog
from hil.scenario.faults import FaultError, FaultSpec, check_fault
from hil.scenario.schema import ScenarioError, scenario_from_dict
from hil.third_node.injector import (
    FLOOD_EXCLUDED_IDS,
    MAX_FLOOD_FRAMES,
    InjectError,
    fault_frames,
    flood_plan,
    parse,
)
from lcacc_ecu.can import e2e
from lcacc_ecu.can.codec import Encoder
from lcacc_ecu.can.contract import (
    ECU_CONSUMED,
    EcuCommand,
    FaultKind,
    InjectCommand,
    injection_from,
    message_id,
)
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.core.controller import Controller
from lcacc_ecu.core.envelope import command_limits
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import (
    Degraded,
    DriverInputs,
    HostState,
    Inputs,
    LaneCamera,
    Mode,
    ObjectTrack,
)

DB = load_database()
HOST = message_id("HOST_STATE")
CAM = message_id("LANE_CAMERA")
K = FaultKind


def host_frames(n: int) -> list[can.Message]:
    """n consecutive HOST_STATE frames (counters 0..n-1) at 25 m/s."""
    enc = Encoder()
    return [enc.encode("HOST_STATE", {"SPEED": 25.0 + 0.01 * i, "ACCEL": 0.0,
                                      "ENGINE_SPEED": 2000.0, "GEAR": 5}) for i in range(n)]


def camera_frame() -> can.Message:
    return Encoder().encode("LANE_CAMERA", {"LAT_OFFSET": 0.0, "LANE_WIDTH": 3.5,
                                            "LANE_INDEX": 0})


def run(faults: FrameFaults, frames: list[can.Message], t0: float = 0.0) -> list[list[can.Message]]:
    """One input frame per step (plus a camera frame), step k at t0 + 0.05 k."""
    return [faults.apply([f, camera_frame()], k, t0 + 0.05 * k) for k, f in enumerate(frames)]


def only(out: list[list[can.Message]], frame_id: int = HOST) -> list[list[can.Message]]:
    return [[m for m in step if m.arbitration_id == frame_id] for step in out]


def supervised(out: list[list[can.Message]]) -> Supervisor:
    sup = Supervisor(["HOST_STATE"])
    for k, step in enumerate(out):
        for m in step:
            if m.arbitration_id == HOST:
                sup.feed(m, 0.05 * k)
    return sup


# -- frame transforms ---------------------------------------------------------------------

def test_inactive_faults_pass_frames_unchanged_and_other_ids_always() -> None:
    frames = host_frames(6)
    faults = FrameFaults([FaultSpec("HOST_STATE", K.DROP, at_s=0.1, duration_s=0.1)])
    out = run(faults, frames)
    assert [len(s) for s in only(out)] == [1, 1, 0, 0, 1, 1]  # steps 2, 3 (t 0.10, 0.15)
    assert all(len(only(out, CAM)[k]) == 1 for k in range(6))
    assert only(out)[0][0].data == frames[0].data and only(out)[5][0].data == frames[5].data
    assert faults.report()[0]["frames_affected"] == 2 and faults.report()[0]["first_s"] == 0.1


def test_duplicate_is_rejected_as_a_repeated_counter() -> None:
    out = run(FrameFaults([FaultSpec("HOST_STATE", K.DUPLICATE)]), host_frames(3))
    assert [len(s) for s in only(out)] == [2, 2, 2]
    assert supervised(out).counters["HOST_STATE"]["counter"] == 3


def test_crc_and_dlc_faults_hit_exactly_their_check() -> None:
    for kind, check in ((K.CRC, "crc"), (K.DLC, "dlc")):
        out = run(FrameFaults([FaultSpec("HOST_STATE", kind)]), host_frames(4))
        counts = supervised(out).counters["HOST_STATE"]
        assert counts[check] == 4 and sum(counts.values()) == 4, kind
    dlc = run(FrameFaults([FaultSpec("HOST_STATE", K.DLC)]), host_frames(1))
    assert len(only(dlc)[0][0].data) == 7


def test_stuck_counter_keeps_a_valid_crc_and_is_caught_by_the_sequence_check() -> None:
    out = run(FrameFaults([FaultSpec("HOST_STATE", K.COUNTER)]), host_frames(5))
    msgs = [s[0] for s in only(out)]
    assert {e2e.counter_of(bytes(m.data)) for m in msgs} == {0}
    assert all(e2e.crc_ok(bytes(m.data), DB.get_message_by_name("HOST_STATE")) for m in msgs)
    sup = supervised(out)
    counts = sup.counters["HOST_STATE"]
    # frame 0 in sequence, 1 and 2 repeats; no good frame for 0.15 s > 125 ms: timeout, after
    # which frame 3 is taken as the new reference; frame 4 repeats again. Never valid again:
    assert (counts["counter"], counts["timeout"], counts["crc"]) == (3, 1, 0)
    assert not sup.valid("HOST_STATE", 0.2)


def test_stuck_values_get_fresh_counters_and_pass_supervision() -> None:
    out = run(FrameFaults([FaultSpec("HOST_STATE", K.STUCK, at_s=0.1)]), host_frames(5))
    sup = supervised(out)
    assert sum(sup.counters["HOST_STATE"].values()) == 0  # invisible to E2E (docs/faults.md)
    speeds = [Encoder().decode(s[0])[1]["SPEED"] for s in only(out)]
    assert speeds == pytest.approx([25.0, 25.01, 25.02, 25.02, 25.02])
    assert [e2e.counter_of(bytes(s[0].data)) for s in only(out)] == [0, 1, 2, 3, 4]


def test_range_fault_sets_a_raw_value_beyond_the_dbc_maximum() -> None:
    out = run(FrameFaults([FaultSpec("HOST_STATE", K.RANGE)]), host_frames(2))
    raw = DB.get_message_by_name("HOST_STATE").decode(bytes(only(out)[0][0].data),
                                                       scaling=False)
    assert raw["HOST_STATE_SPEED"] == 6946  # 69.45 m/s / 0.01 + 1
    counts = supervised(out).counters["HOST_STATE"]
    assert counts["range"] == 2 and counts["crc"] == 0


def test_noise_flips_the_requested_number_of_bits_reproducibly() -> None:
    frames = host_frames(4)
    a = run(FrameFaults([FaultSpec("HOST_STATE", K.NOISE, value=3, seed=7)]), frames)
    b = run(FrameFaults([FaultSpec("HOST_STATE", K.NOISE, value=3, seed=7)]), frames)
    assert [bytes(s[0].data) for s in only(a)] == [bytes(s[0].data) for s in only(b)]
    for step, orig in zip(only(a), frames, strict=True):
        flipped = sum(bin(x ^ y).count("1") for x, y in zip(step[0].data, orig.data, strict=True))
        assert flipped == 3
    assert supervised(a).counters["HOST_STATE"]["crc"] == 4  # CRC-8H2F: all 3-bit errors


def test_delay_holds_frames_back_and_releases_the_backlog_in_order() -> None:
    frames = host_frames(8)
    faults = FrameFaults([FaultSpec("HOST_STATE", K.DELAY, at_s=0.0, duration_s=0.25, value=2)])
    out = only(run(faults, frames))
    sent = [[e2e.counter_of(bytes(m.data)) for m in s] for s in out]
    # steps 0..4 delayed by 2; at step 5 the fault ended: backlog 3, 4 then frame 5
    assert sent == [[], [], [0], [1], [2], [3, 4, 5], [6], [7]]


def test_spoof_adds_a_forged_ecu_frame_every_step() -> None:
    faults = FrameFaults([FaultSpec("ECU_CMD", K.SPOOF, duration_s=0.1)])
    out = run(faults, host_frames(3))
    cmd = message_id("ECU_CMD")
    assert [len(only(out, cmd)[k]) for k in range(3)] == [1, 1, 0]
    forged = only(out, cmd)[0][0]
    assert e2e.crc_ok(bytes(forged.data), DB.get_message_by_name("ECU_CMD"))


def test_release_ends_an_open_fault() -> None:
    faults = FrameFaults([FaultSpec("HOST_STATE", K.DROP)])
    frames = host_frames(4)
    assert faults.apply([frames[0]], 0, 0.0) == []
    faults.release("HOST_STATE", 0.05)
    assert faults.apply([frames[1]], 1, 0.05) == [frames[1]]


@pytest.mark.parametrize(("spec", "field"), [
    (FaultSpec("NO_SUCH", K.DROP), "message"),
    (FaultSpec("ECU_CMD", K.DROP), "message"),  # the plant does not send it
    (FaultSpec("HOST_STATE", K.SPOOF), "message"),  # spoof needs an ECU ID
    (FaultSpec("HIL_SYNC", K.CRC), "kind"),  # no E2E
    (FaultSpec("HOST_STATE", K.NONE), "kind"),
    (FaultSpec("HOST_STATE", K.NOISE, value=-1.0), "value"),
])
def test_impossible_faults_are_refused_naming_the_field(spec: FaultSpec, field: str) -> None:
    with pytest.raises(FaultError) as info:
        check_fault(spec)
    assert info.value.field == field


# -- plant watchdog -----------------------------------------------------------------------

def test_watchdog_releases_throttle_fades_the_brake_and_picks_the_ecu_up_again() -> None:
    wd = Watchdog(timeout_s=0.3, release_s=1.0)
    braking = EcuCommand(throttle_deg=0.0, brake_pressure_pa=2.0e6, valid=True)
    assert wd.update(True, braking, 1.0) == (0.0, 2.0e6)
    assert wd.update(False, braking, 1.05) == (0.0, 2.0e6)  # tripped at 1.05: fade starts
    assert wd.update(False, braking, 1.30) == pytest.approx((0.0, 1.5e6))
    assert wd.update(False, braking, 2.50) == (0.0, 0.0)
    driving = EcuCommand(throttle_deg=12.0, brake_pressure_pa=0.0, valid=True)
    assert wd.update(True, driving, 2.55) == (12.0, 0.0)
    assert wd.update(False, driving, 3.0) == (0.0, 0.0)  # throttle released at once
    rep = wd.report()
    assert (rep["trips"], rep["first_trip_s"], rep["steps_without_command"],
            rep["recoveries"]) == (2, 1.05, 4, 1)


# -- scenario [[faults]] and expectations -------------------------------------------------

BASE_SC = {"name": "x", "duration_s": 10.0, "host": {"speed_kmh": 90.0}}


def test_faults_section_is_parsed_and_validated_with_field_paths() -> None:
    sc = scenario_from_dict({**BASE_SC, "watchdog_s": 0.5, "faults": [
        {"message": "OBJ_LO", "kind": "delay", "at_s": 2.0, "duration_s": 1.0,
         "params": {"steps": 4}},
        {"message": "LANE_CAMERA", "kind": "noise", "at_s": 3.0, "params": {"bits": 2,
                                                                             "seed": 9}},
    ]})
    assert sc.watchdog_s == 0.5
    assert sc.faults[0] == FaultSpec("OBJ_LO", K.DELAY, 2.0, 1.0, 4.0, 0)  # seed*1000 + index
    assert sc.faults[1].value == 2.0 and sc.faults[1].seed == 9 and sc.faults[1].duration_s == 0
    bad = [({"message": "ECU_CMD", "kind": "drop", "at_s": 1.0}, "faults[0].message"),
           ({"message": "HIL_SYNC", "kind": "counter", "at_s": 1.0}, "faults[0].kind"),
           ({"message": "OBJ_LO", "kind": "melt", "at_s": 1.0}, "faults[0].kind"),
           ({"message": "OBJ_LO", "kind": "drop", "at_s": 11.0}, "faults[0].at_s"),
           ({"message": "OBJ_LO", "kind": "drop", "at_s": 1.0, "params": {"steps": 2}},
            "faults[0].params.steps")]
    for fault, where in bad:
        with pytest.raises(ScenarioError) as info:
            scenario_from_dict({**BASE_SC, "faults": [fault]})
        assert info.value.field == where, fault
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict({**BASE_SC, "expectations": [
            {"kind": "fault_detected", "within_s": 0.3}]})
    assert info.value.field == "expectations[0].fault"


def row(t: float, rejects: int = 0, mask: int = 0xFFF, spoofed: int = 0,
        degraded: int = 0) -> dict[str, object]:
    return {"t_s": t, "ecu_rejects": rejects, "ecu_input_valid": mask, "ecu_spoofed": spoofed,
            "degraded": degraded, "mode": "ACC", "lc_phase": "none"}


def test_fault_detected_measures_latency_to_rejects_validity_or_spoof_counts() -> None:
    sc = scenario_from_dict({**BASE_SC, "faults": [
        {"message": "HOST_STATE", "kind": "drop", "at_s": 1.0},
        {"message": "ECU_CMD", "kind": "spoof", "at_s": 1.0}],
        "expectations": [
            {"kind": "fault_detected", "fault": 0, "within_s": 0.2, "name": "host"},
            {"kind": "fault_detected", "fault": 1, "within_s": 0.2, "name": "spoof"},
            {"kind": "degraded", "fault": 0, "flag": "hold", "within_s": 0.2}]})
    bit = 1 << ECU_CONSUMED.index("HOST_STATE")
    rows = [row(0.95, rejects=3), row(1.0, rejects=3), row(1.05, rejects=3),
            row(1.1, rejects=3, mask=0xFFF & ~bit, spoofed=1), row(1.15, degraded=64)]
    got = {r.name: (r.passed, r.value) for r in evaluate(sc.expectations[:3], rows, Params())}
    assert got["host"] == (True, pytest.approx(0.1))  # validity bit cleared at 1.1
    assert got["spoof"] == (True, pytest.approx(0.1))
    assert got["degraded_hold"] == (True, pytest.approx(0.15))
    late = [row(0.95), row(1.0), row(1.3, rejects=1)]
    assert [r.passed for r in evaluate(sc.expectations[:1], late, Params())] == [False]


# -- live injection -----------------------------------------------------------------------

def test_fault_injection_frame_round_trips_to_the_plant() -> None:
    (frame,) = fault_frames("delay", "obj_lo", 2.5, 3)
    sup = Supervisor(["HIL_INJECT"])
    assert sup.feed(frame, 0.0)
    inj = injection_from(sup.get("HIL_INJECT", 0.0).values)
    assert (inj.command, inj.fault_kind, inj.target_id, inj.duration_s, inj.value) == \
        (InjectCommand.FAULT, K.DELAY, message_id("OBJ_LO"), 2.5, 3.0)
    assert fault_frames("none", "OBJ_LO")  # release
    for args in (("melt", "OBJ_LO"), ("crc", "HIL_SYNC"), ("drop", "NOPE"), ("drop", "ECU_CMD")):
        with pytest.raises(InjectError):
            fault_frames(*args)


def test_injected_settings_are_held_to_the_ranges_the_bus_carries() -> None:
    """The injector's own ranges (0.8-3.0 s, 0.5-2.0, 180 km/h) differed from the scenario
    schema's and the DBC's; now all are the DBC's: a time gap of 4 s is sent (the ECU clamps
    it and says so), a style of 3 cannot travel on DRIVER_INPUTS and is refused."""
    assert parse("time-gap", "4") == (InjectCommand.TIME_GAP, 4.0)
    assert parse("set-speed", "200")[1] == pytest.approx(200 / 3.6)
    assert parse("style", "0.3") == (InjectCommand.STYLE, 0.3)
    with pytest.raises(InjectError, match=r"style must be within 0.1..2.5 \(c_style\) \(got 3\)"
                                          r": the range DRIVER_INPUTS.STYLE carries on the bus"):
        parse("style", "3")
    for what, value in (("time-gap", "0.4"), ("set-speed", "251"), ("time-gap", "nan")):
        with pytest.raises(InjectError, match=what):
            parse(what, value)


def test_flood_is_random_bounded_and_spares_the_rig_channels() -> None:
    plan = flood_plan(2000.0, 0.5, seed=3)

    def key(p: list[tuple[float, can.Message]]) -> list[tuple[float, int, bytes]]:
        return [(t, m.arbitration_id, bytes(m.data)) for t, m in p]

    assert len(plan) == 1000 and key(plan) == key(flood_plan(2000.0, 0.5, seed=3))
    assert key(plan) != key(flood_plan(2000.0, 0.5, seed=4))
    assert plan[1][0] == pytest.approx(1 / 2000.0)
    ids = {m.arbitration_id for _, m in plan}
    assert len(ids) > 500 and not ids & FLOOD_EXCLUDED_IDS and max(ids) <= 0x7FF
    assert {m.dlc for _, m in plan} == set(range(9))
    assert len(flood_plan(20_000.0, 60.0)) == MAX_FLOOD_FRAMES
    for rate, dur in ((0.0, 1.0), (1e6, 1.0), (100.0, 0.0), (100.0, 61.0)):
        with pytest.raises(InjectError):
            flood_plan(rate, dur)


# -- controller degradation policy --------------------------------------------------------

P = Params()


def inputs(*, lo: ObjectTrack | None = None, host_valid: bool = True, v: float = 25.0,
           a: float = 0.0, set_speed: float = 30.0) -> Inputs:
    absent = ObjectTrack(present=False, valid=True, age_s=0.0)
    return Inputs(
        t_s=0.0,
        host=HostState(valid=host_valid, age_s=0.0, speed_mps=v, accel_mps2=a, gear=5,
                       engine_speed_rpm=2000.0),
        camera=LaneCamera(valid=True, age_s=0.0, lat_offset_m=0.0, lane_index=0),
        driver=DriverInputs(valid=True, age_s=0.0, acc_main=True, set_speed_mps=set_speed),
        lo=lo if lo is not None else absent, ld=absent, ro=absent, rd=absent)


def leader(valid: bool = True) -> ObjectTrack:
    return ObjectTrack(present=True, valid=valid, age_s=0.0, gap_m=40.0, speed_mps=25.0)


def test_lo_lost_caps_the_set_speed_at_the_speed_it_was_lost_at() -> None:
    ctrl = Controller(P)
    assert ctrl.step(inputs(lo=leader())).mode == Mode.ACC
    out = ctrl.step(inputs(lo=leader(valid=False), v=24.0))
    assert out.mode == Mode.CC and out.degraded == Degraded.LO and not out.valid
    later = inputs(lo=leader(valid=False), v=22.0)
    assert ctrl.request(ctrl.state, later, 0.0).v_set == 24.0  # not 30 (set), not 22 (now)
    lost_absent = inputs(lo=ObjectTrack(), v=22.0)  # OBJ_LO frames missing: lost as well
    assert ctrl.step(lost_absent).degraded & Degraded.LO
    back = ctrl.step(inputs(lo=leader()))
    assert back.mode == Mode.ACC and back.degraded == 0 and math.isinf(ctrl.state.cap_mps)


def test_hold_keeps_braking_stops_accelerating_and_resumes_without_fault() -> None:
    ctrl = Controller(P)
    ctrl.step(inputs(lo=leader()))
    ctrl.memory = dataclasses.replace(ctrl.memory, u_prev=-1.0)  # braking when the bus stalls
    held = [ctrl.step(inputs(lo=leader(), host_valid=False)) for _ in range(3)]
    assert [o.a_des_mps2 for o in held] == [-1.0, -1.0, -1.0]
    assert all(o.throttle_deg == 0.0 and o.brake_pressure_pa > 0.0 and o.mode == Mode.ACC
               for o in held)
    assert all(o.degraded == Degraded.HOST | Degraded.HOLD for o in held)
    assert ctrl.step(inputs(lo=leader())).degraded == 0
    ctrl.memory = dataclasses.replace(ctrl.memory, u_prev=1.0)  # accelerating at the stall
    coast = [ctrl.step(inputs(lo=leader(), host_valid=False)).a_des_mps2 for _ in range(6)]
    # the ramp's jerk is what the ECU may command at the last good speed (ISO 15622, margin)
    du = command_limits(ctrl.memory.last_speed, P.envelope).jerk_mps3 * P.timing.T
    assert coast == pytest.approx([max(1.0 - k * du, 0.0) for k in range(1, 7)])  # to 0, no lower


def test_fault_recovers_after_good_cycles_continuing_the_ramp_within_the_jerk_limit() -> None:
    ctrl = Controller(P)
    ctrl.step(inputs(lo=leader()))
    outs = [ctrl.step(inputs(lo=leader(), host_valid=False)) for _ in range(30)]
    assert outs[-1].mode == Mode.FAULT
    good = [ctrl.step(inputs(lo=leader(), a=-2.0)) for _ in range(P.modes.fault_recover_cycles)]
    assert [o.mode for o in good[:-1]] == [Mode.FAULT] * (P.modes.fault_recover_cycles - 1)
    assert good[-1].mode == Mode.ACC and ctrl.state.recoveries == 1
    du = P.comfort.j_max * P.timing.T
    assert abs(good[-1].a_des_mps2 - good[-2].a_des_mps2) <= du + 1e-9


def test_fault_recoveries_are_limited_per_switch_on() -> None:
    ctrl = Controller(P)
    ctrl.step(inputs(lo=leader()))
    modes = []
    for _ in range(P.modes.fault_max_recoveries + 1):
        for _ in range(P.modes.hold_cycles + 1):
            ctrl.step(inputs(lo=leader(), host_valid=False))
        modes.append([ctrl.step(inputs(lo=leader())).mode
                      for _ in range(P.modes.fault_recover_cycles)][-1])
    assert modes == [Mode.ACC] * P.modes.fault_max_recoveries + [Mode.FAULT]
    off = dataclasses.replace(inputs(lo=leader()), driver=DriverInputs(valid=True, age_s=0.0))
    assert ctrl.step(off).mode == Mode.OFF and ctrl.state.recoveries == 0
