"""Property-based fuzzing of decode + supervision (+ the controller on what they accept).

Arbitrary IDs, DLCs, flags and payloads, plus frames with a correct CRC and counter but random
signal bits (a random payload passes the CRC only 1 time in 256, so without them the range
and decode paths would hardly be reached). Properties: feeding never raises; every accepted
value lies in its signal's DBC range; the Inputs built from the supervisor are finite and in
range; the controller on them never commands throttle and brake together or beyond limits.
"""

from __future__ import annotations

import math

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lcacc_ecu.can import e2e
from lcacc_ecu.can.contract import ECU_CONSUMED, Contract, inputs_from
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.names import signal_name
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.core.controller import Controller
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import (
    DriverInputs,
    HostState,
    Inputs,
    LaneCamera,
    Mode,
    ObjectTrack,
    Role,
)

DB = load_database()
CONSUMED = [DB.get_message_by_name(n) for n in ECU_CONSUMED]
CONSUMED_IDS = [m.frame_id for m in CONSUMED]
BY_ID = {m.frame_id: m for m in CONSUMED}
P = Params()

any_frame = st.builds(
    lambda fid, ext, data, remote, error: can.Message(
        arbitration_id=fid if ext else fid & 0x7FF, is_extended_id=ext, data=data,
        is_remote_frame=remote, is_error_frame=error, dlc=len(data)),
    st.one_of(st.sampled_from(CONSUMED_IDS), st.integers(0, 0x1FFFFFFF)),
    st.booleans(),
    st.binary(min_size=0, max_size=8),
    st.booleans(),
    st.booleans(),
)


@st.composite
def protected_frame(draw: st.DrawFn) -> can.Message:
    """A consumed message's frame with a valid CRC, a drawn counter and random signal bits."""
    message = draw(st.sampled_from(CONSUMED))
    body = bytearray(draw(st.binary(min_size=message.length, max_size=message.length)))
    if e2e.is_protected(message):
        body[1] = (body[1] & 0xF0) | draw(st.integers(0, 15))
        body = bytearray(e2e.protect(bytes(body), message))
    return can.Message(arbitration_id=message.frame_id, is_extended_id=False, data=bytes(body))


frames = st.lists(st.one_of(any_frame, protected_frame(), protected_frame()), max_size=60)


def assert_in_dbc_ranges(sup: Supervisor, now: float) -> None:
    for message in CONSUMED:
        values = sup.get(message.name, now).values
        for name, value in values.items():
            sig = message.get_signal_by_name(signal_name(message, name))
            assert math.isfinite(value), (message.name, name)
            assert sig.minimum - 1e-9 <= value <= sig.maximum + 1e-9, (message.name, name, value)


def assert_track_in_range(t: ObjectTrack) -> None:
    if t.present:
        assert 0.0 <= t.gap_m <= 250.0 and -70.0 <= t.rel_speed_mps <= 70.0
        assert 0.0 <= t.speed_mps <= 69.45 and -15.0 <= t.accel_mps2 <= 15.0


def assert_inputs_in_range(inp: Inputs) -> None:
    h, c, d = inp.host, inp.camera, inp.driver
    assert 0.0 <= h.speed_mps <= 69.45 and -15.0 <= h.accel_mps2 <= 15.0 and 0 <= h.gear <= 8
    assert -5.0 <= c.lat_offset_m <= 5.0 and 2.0 <= c.lane_width_m <= 6.0
    assert 0.0 <= d.set_speed_mps <= 69.45 and 0.5 <= d.time_gap_s <= 5.0
    for t in (inp.lo, inp.ld, inp.ro, inp.rd):
        assert_track_in_range(t)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames, st.floats(0.0, 0.2))
def test_supervision_never_raises_and_accepts_only_in_range_values(msgs, dt) -> None:
    sup = Supervisor(ECU_CONSUMED)
    now = 0.0
    for msg in msgs:
        accepted = sup.feed(msg, now)
        if accepted:
            assert msg.arbitration_id in BY_ID and not msg.is_extended_id
            assert len(msg.data) == BY_ID[msg.arbitration_id].length
        now += dt
        assert_in_dbc_ranges(sup, now)
    assert_inputs_in_range(inputs_from(sup, now))  # reads (and times out) every input
    assert sum(sup.totals.values()) <= len(msgs) + len(ECU_CONSUMED)  # each frame counted once


def good_frames(contract: Contract, v: float) -> list[can.Message]:
    """One cycle of a plausible scene: host at ``v``, driver on, Lo 40 m ahead."""
    lo = ObjectTrack(present=True, valid=True, gap_m=40.0, speed_mps=v - 1.0, object_id=1)
    return [*contract.encode_tracks({Role.LO: lo}),
            contract.encode_host(HostState(speed_mps=v, gear=5, engine_speed_rpm=2000.0)),
            contract.encode_camera(LaneCamera()),
            contract.encode_driver(DriverInputs(acc_main=True, set_speed_mps=30.0))]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(frames, st.booleans()), min_size=1, max_size=10))
def test_controller_on_fuzzed_inputs_never_commands_both_or_beyond_limits(cycles) -> None:
    """Engaged first (ACC on good frames), then each cycle random frames, with or without the
    scene's good frames after them."""
    sup, ctrl, contract = Supervisor(ECU_CONSUMED), Controller(P), Contract()
    for k in range(3):
        for msg in good_frames(contract, 25.0):
            sup.feed(msg, 0.05 * k)
        ctrl.step(inputs_from(sup, 0.05 * k))
    assert ctrl.state.mode == Mode.ACC
    for k, (msgs, with_good) in enumerate(cycles, start=3):
        now = 0.05 * k
        for msg in [*msgs, *(good_frames(contract, 25.0) if with_good else [])]:
            sup.feed(msg, now)
        out = ctrl.step(inputs_from(sup, now))
        assert not (out.throttle_deg > 0.0 and out.brake_pressure_pa > 0.0)
        assert 0.0 <= out.throttle_deg <= P.vehicle.throttle_max_deg
        assert 0.0 <= out.brake_pressure_pa <= P.vehicle.brake_max_pa
        assert math.isfinite(out.a_des_mps2)
