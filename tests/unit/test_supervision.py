"""Receive supervision: each failure kind rejected and counted, good frames pass, validity."""

from __future__ import annotations

import math

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lcacc_ecu.can import e2e
from lcacc_ecu.can.codec import Encoder
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.names import signal_name
from lcacc_ecu.can.supervision import KINDS, Supervisor

HOST = {"SPEED": 20.0, "ACCEL": 0.5, "ENGINE_SPEED": 2000.0, "GEAR": 4}
CONSUMED = ["HOST_STATE", "OBJ_LO", "HIL_SYNC", "HIL_INJECT", "ECU_DIAG"]
T = 0.05  # cycle of HOST_STATE


def host(enc: Encoder, speed: float = 20.0) -> can.Message:
    return enc.encode("HOST_STATE", {**HOST, "SPEED": speed})


def with_data(msg: can.Message, data: bytes) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, data=data)


def protected_raw(name: str, raw: dict[str, int], counter: int = 0) -> can.Message:
    """A frame with a correct CRC around arbitrary raw values (bypasses encode checks)."""
    m = load_database().get_message_by_name(name)
    raw = {signal_name(m, k): v for k, v in {**raw, "CRC": 0, "COUNTER": counter}.items()}
    payload = m.encode(raw, scaling=False, strict=False)
    return can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                       data=e2e.protect(payload, m))


def test_good_frames_pass_with_value_validity_and_age() -> None:
    sup, enc = Supervisor(CONSUMED), Encoder()
    assert sup.get("HOST_STATE", 0.0).values == {}
    assert not sup.get("HOST_STATE", 0.0).valid and math.isinf(sup.get("HOST_STATE", 0.0).age_s)
    for k in range(20):  # wraps the 4-bit counter
        assert sup.feed(host(enc, 10.0 + k), k * T)
    r = sup.get("HOST_STATE", 19 * T + 0.01)
    assert r.valid and r.values["SPEED"] == pytest.approx(29.0)
    assert r.age_s == pytest.approx(0.01)
    assert sup.totals == dict.fromkeys(KINDS, 0)


def test_first_good_frame_is_valid_at_start_up() -> None:
    sup = Supervisor(CONSUMED)
    assert sup.feed(host(Encoder()), 0.0)
    assert sup.valid("HOST_STATE", 0.0)


def test_bad_crc_rejected_not_applied_and_needs_two_good_frames() -> None:
    sup, enc = Supervisor(CONSUMED), Encoder()
    assert sup.feed(host(enc, 10.0), 0.0)
    bad = host(enc, 33.0)
    data = bytearray(bad.data)
    data[3] ^= 0x01  # a bit error the CRC must catch
    assert not sup.feed(with_data(bad, bytes(data)), T)
    r = sup.get("HOST_STATE", T)
    assert r.values["SPEED"] == pytest.approx(10.0) and not r.valid
    assert sup.counters["HOST_STATE"]["crc"] == 1
    assert sup.feed(host(enc, 11.0), 2 * T)  # counter jump of 2 (one frame lost): tolerated
    assert not sup.valid("HOST_STATE", 2 * T)  # 1 of 2 recovery frames
    assert sup.feed(host(enc, 12.0), 3 * T)
    assert sup.valid("HOST_STATE", 3 * T)
    assert sup.lost_frames["HOST_STATE"] == 1


def test_repeated_counter_rejected() -> None:
    sup, enc = Supervisor(CONSUMED), Encoder()
    frame = host(enc)
    assert sup.feed(frame, 0.0)
    assert not sup.feed(frame, T)  # same frame again: a repeat (stuck sender or replay)
    assert sup.counters["HOST_STATE"]["counter"] == 1
    assert not sup.valid("HOST_STATE", T)


def test_small_counter_jump_tolerated_large_jump_rejected_then_resynchronised() -> None:
    sup, enc = Supervisor(CONSUMED), Encoder()
    assert sup.feed(host(enc), 0.0)  # counter 0
    host(enc)
    host(enc)  # counters 1 and 2 lost on the bus
    assert sup.feed(host(enc), T)  # counter 3: delta 3 = 2 lost frames, tolerated
    assert sup.lost_frames["HOST_STATE"] == 2 and sup.counters["HOST_STATE"]["counter"] == 0
    assert sup.valid("HOST_STATE", T)
    for _ in range(3):
        host(enc)  # counters 4, 5, 6 lost
    assert not sup.feed(host(enc), 2 * T)  # counter 7: delta 4, rejected
    assert sup.counters["HOST_STATE"]["counter"] == 1
    assert sup.feed(host(enc), 3 * T)  # counter 8: in sequence after the resync
    assert sup.feed(host(enc), 4 * T)
    assert sup.valid("HOST_STATE", 4 * T)


def test_wrong_dlc_rejected() -> None:
    sup, enc = Supervisor(CONSUMED), Encoder()
    frame = host(enc)
    assert not sup.feed(with_data(frame, bytes(frame.data[:7])), 0.0)
    assert not sup.feed(with_data(frame, bytes(frame.data) + b"\0"), 0.0)
    assert sup.counters["HOST_STATE"]["dlc"] == 2
    assert sup.get("HOST_STATE", 0.0).values == {}


def test_out_of_range_raw_value_rejected() -> None:
    sup = Supervisor(CONSUMED)
    ok = {"PRESENT": 1, "LANE": 0, "GAP": 2000, "REL_SPEED": 0, "OBJECT_ID": 1}
    assert sup.feed(protected_raw("OBJ_LO", ok, 0), 0.0)
    assert not sup.feed(protected_raw("OBJ_LO", {**ok, "GAP": 16383}, 1), T)  # 327.66 m
    assert not sup.feed(protected_raw("OBJ_LO", {**ok, "LANE": 3}, 2), 2 * T)  # no such lane
    assert sup.counters["OBJ_LO"]["range"] == 2
    assert sup.get("OBJ_LO", 2 * T).values["GAP"] == pytest.approx(40.0)
    assert sup.feed(protected_raw("OBJ_LO", ok, 3), 3 * T)  # counter stayed in sequence


def test_unknown_ids_ignored_and_counted() -> None:
    sup, enc = Supervisor(CONSUMED), Encoder()
    cmd = enc.encode("ECU_CMD", {"THROTTLE_ANGLE": 1.0, "BRAKE_PRESSURE": 0.0, "A_DES": 0.1,
                                 "STEP": 1})
    assert not sup.feed(cmd, 0.0)  # known to the DBC but not consumed here
    assert not sup.feed(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"x"), 0.0)
    ext = host(enc)
    ext.is_extended_id = True
    assert not sup.feed(ext, 0.0)
    assert sup.totals["unknown"] == 3
    assert sup.unknown_ids == {cmd.arbitration_id: 1, 0x7FF: 1, ext.arbitration_id: 1}
    assert all(c["unknown"] == 0 for c in sup.counters.values())


def test_stale_message_times_out_once_and_recovers() -> None:
    sup, enc = Supervisor(CONSUMED), Encoder()
    assert sup.feed(host(enc), 0.0)
    assert sup.valid("HOST_STATE", 2.5 * T)  # exactly 2.5 cycles: still fresh
    r = sup.get("HOST_STATE", 2.5 * T + 0.001)
    assert not r.valid and r.age_s == pytest.approx(0.126)
    sup.get("HOST_STATE", 1.0)
    sup.get("HOST_STATE", 2.0)
    assert sup.counters["HOST_STATE"]["timeout"] == 1  # counted once per silence
    for _ in range(7):
        host(enc)  # the sender kept counting: after a timeout any counter is accepted
    assert sup.feed(host(enc), 2.0)
    assert not sup.valid("HOST_STATE", 2.0)
    assert sup.feed(host(enc), 2.0 + T)
    assert sup.valid("HOST_STATE", 2.0 + T)


def test_configurable_timeout_and_recovery() -> None:
    sup, enc = Supervisor(["HOST_STATE"], timeout_cycles=5, recover_frames=3), Encoder()
    assert sup.feed(host(enc), 0.0)
    assert sup.valid("HOST_STATE", 0.25) and not sup.valid("HOST_STATE", 0.2501)
    for k in range(3):
        assert sup.feed(host(enc), 1.0 + k * T)
        assert sup.valid("HOST_STATE", 1.0 + k * T) == (k == 2)


def test_rejected_frames_still_let_the_message_time_out() -> None:
    sup, enc = Supervisor(CONSUMED), Encoder()
    assert sup.feed(host(enc), 0.0)
    for k in range(1, 5):
        bad = host(enc)
        assert not sup.feed(with_data(bad, bytes([bad.data[0] ^ 0xFF, *bad.data[1:]])), k * T)
    assert sup.counters["HOST_STATE"] == {**dict.fromkeys(KINDS, 0), "crc": 4, "timeout": 1}


def test_event_message_has_no_counter_check_nor_timeout() -> None:
    sup = Supervisor(CONSUMED)
    values = {"COMMAND": 1, "FAULT_KIND": 0, "TARGET_ID": 0, "DURATION": 0.0, "VALUE": 25.0}
    for k in range(2):  # two injector processes, each starting its counter at 0
        assert sup.feed(Encoder().encode("HIL_INJECT", values), float(k))
    r = sup.get("HIL_INJECT", 100.0)
    assert r.valid and r.values["VALUE"] == pytest.approx(25.0)
    bad = Encoder().encode("HIL_INJECT", values)
    assert not sup.feed(with_data(bad, bytes([bad.data[0] ^ 1, *bad.data[1:]])), 101.0)
    assert sup.counters["HIL_INJECT"]["crc"] == 1


def test_sync_frame_is_e2e_checked_like_any_input() -> None:
    sup, enc = Supervisor(CONSUMED), Encoder()
    frame = enc.encode("HIL_SYNC", {"STEP": 5, "SIM_TIME": 0.25})
    assert sup.feed(frame, 0.25) and not sup.feed(frame, 0.25)  # a repeated counter is an error
    assert sup.get("HIL_SYNC", 0.25).values["STEP"] == 5
    assert sup.counters["HIL_SYNC"]["counter"] == 1
    assert not sup.get("HIL_SYNC", 0.4).valid


def test_multiplexed_pages_merge_including_the_security_page() -> None:
    sup, enc = Supervisor(CONSUMED), Encoder()
    assert sup.feed(enc.encode("ECU_DIAG", {"PAGE": 0, "COMPUTE_TIME": 900, "LATENESS": 40,
                                            "DEADLINE_MISSES": 2}), 0.0)
    assert sup.feed(enc.encode("ECU_DIAG", {"PAGE": 2, "INPUT_VALID": 0xFFF,
                                            "LOST_FRAMES": 3, "SPOOFED": 0}), 0.0)
    values = sup.get("ECU_DIAG", 0.0).values
    assert values["COMPUTE_TIME"] == 900 and values["INPUT_VALID"] == 0xFFF
    m = load_database().get_message_by_name("ECU_DIAG")
    page3 = bytes([0, 0x30 | 2, 0, 0, 1, 0, 0, 0])  # PAGE 3 (bits 12-14; 4 = V2V page)
    assert sup.feed(can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                                data=e2e.protect(page3, m)), 0.0)
    assert sup.get("ECU_DIAG", 0.0).values["FOREIGN"] == 1
    assert sup.get("ECU_DIAG", 0.0).values["COMPUTE_TIME"] == 900


def test_constructor_rejects_bad_arguments() -> None:
    with pytest.raises(KeyError, match="NOPE"):
        Supervisor(["NOPE"])
    with pytest.raises(ValueError, match="timeout_cycles"):
        Supervisor(["HOST_STATE"], timeout_cycles=1.0)
    with pytest.raises(ValueError, match="recover_frames"):
        Supervisor(["HOST_STATE"], recover_frames=0)


@given(bit=st.integers(min_value=0, max_value=63), speed=st.floats(0.0, 69.0))
def test_every_single_bit_error_is_caught(bit: int, speed: float) -> None:
    sup, enc = Supervisor(["HOST_STATE"]), Encoder()
    frame = host(enc, speed)
    data = bytearray(frame.data)
    data[bit // 8] ^= 1 << (bit % 8)
    assert not sup.feed(with_data(frame, bytes(data)), 0.0)
    assert sup.totals["crc"] == 1


def test_bench_feeds_only_good_frames(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from lcacc_ecu.can.bench import main, run_decode_bench

    result = run_decode_bench(frames=500)
    assert result["frames"] == result["accepted"] == 500 and result["messages"] == 12
    assert main(["--frames", "300", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["accepted"] == 300


def test_values_handed_out_are_a_snapshot_a_later_frame_does_not_change() -> None:
    """get() hands out the supervisor's own mapping without a copy (issue 26): a later frame,
    plain or another page of a multiplexed message, replaces it instead of changing it."""
    sup, enc = Supervisor(CONSUMED), Encoder()
    assert sup.feed(host(enc, 10.0), 0.0)
    before = sup.get("HOST_STATE", 0.0).values
    assert sup.feed(host(enc, 12.0), T)
    assert before["SPEED"] == pytest.approx(10.0)
    assert sup.get("HOST_STATE", T).values["SPEED"] == pytest.approx(12.0)
    assert sup.feed(enc.encode("ECU_DIAG", {"PAGE": 0, "COMPUTE_TIME": 900, "LATENESS": 40,
                                            "DEADLINE_MISSES": 2}), 0.0)
    page0 = sup.get("ECU_DIAG", 0.0).values
    assert sup.feed(enc.encode("ECU_DIAG", {"PAGE": 0, "COMPUTE_TIME": 500, "LATENESS": 40,
                                            "DEADLINE_MISSES": 2}), 0.0)
    assert sup.feed(enc.encode("ECU_DIAG", {"PAGE": 2, "INPUT_VALID": 0xFFF,
                                            "LOST_FRAMES": 3, "SPOOFED": 0}), 0.0)
    assert page0["COMPUTE_TIME"] == 900 and "INPUT_VALID" not in page0
    merged = sup.get("ECU_DIAG", 0.0).values
    assert merged["COMPUTE_TIME"] == 500 and merged["INPUT_VALID"] == 0xFFF
