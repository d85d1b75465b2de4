"""Codec: boundary round trips of every message, hand-checked bytes and CRC, encode errors."""

from __future__ import annotations

import math

import can
import pytest
from cantools.database.can import Message

from lcacc_ecu.can import e2e
from lcacc_ecu.can.codec import (
    EncodeError,
    Encoder,
    decode,
    decode_raw,
    message_specs,
    range_violation,
    to_physical,
    untied,
)
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.names import field_name, signal_name

DB = load_database()


def crc8h2f(data: bytes) -> int:
    """Independent bitwise CRC-8H2F (AUTOSAR): poly 0x2F, init 0xFF, xor-out 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_reference_crc_has_the_autosar_check_value() -> None:
    assert crc8h2f(b"123456789") == 0xDF  # AUTOSAR SWS CRC Library, CRC8H2F check value


def _pages(m: Message) -> list[int | None]:
    ids = sorted({i for s in m.signals for i in (s.multiplexer_ids or ())})
    return ids or [None]


def _values(m: Message, page: int | None, pick: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for s in m.signals:
        if e2e.is_protected(m) and e2e.is_e2e_signal(m, s.name):
            continue
        if s.multiplexer_ids and page not in s.multiplexer_ids:
            continue
        if s.is_multiplexer:
            out[field_name(m, s.name)] = page
        else:
            out[field_name(m, s.name)] = s.minimum if pick == "min" else s.maximum
    return out


@pytest.mark.parametrize("pick", ["min", "max"])
@pytest.mark.parametrize("name", sorted(m.name for m in DB.messages))
def test_round_trip_at_boundaries(name: str, pick: str) -> None:
    m = DB.get_message_by_name(name)
    spec = message_specs()[m.frame_id]
    enc = Encoder()
    for page in _pages(m):
        values = _values(m, page, pick)
        frame = enc.encode(name, values)
        assert frame.arbitration_id == m.frame_id and not frame.is_extended_id
        assert frame.dlc == len(frame.data) == 8
        raw = decode_raw(spec, bytes(frame.data))
        assert range_violation(spec, raw) is None
        phys = to_physical(spec, raw)
        for field, v in values.items():
            scale = m.get_signal_by_name(signal_name(m, field)).scale
            assert phys[field] == pytest.approx(v, abs=scale / 2), field
        got_name, unchecked = decode(frame)
        assert got_name == name
        assert unchecked == pytest.approx(phys)
        if e2e.is_protected(m):
            assert frame.data[0] == crc8h2f(bytes(frame.data[1:]) + bytes([e2e.data_id(m)]))


def test_hand_encoded_obj_frame() -> None:
    frame = Encoder().encode("OBJ_LO", {"PRESENT": 1, "LANE": 0, "GAP": 40.0, "REL_SPEED": 0.0,
                                        "OBJECT_ID": 0})
    # GAP 40 m / 0.02 m = 2000 = 0x7D0 at bits 16..29; PRESENT at bit 12; counter 0 in 8..11
    body = bytes([0x10, 0xD0, 0x07, 0, 0, 0, 0])
    assert bytes(frame.data[1:]) == body
    assert frame.data[0] == crc8h2f(body + bytes([32]))  # E2EDataID of OBJ_LO


def test_hand_encoded_negative_and_sync() -> None:
    enc = Encoder()
    frame = enc.encode("HIL_SYNC", {"STEP": 7, "SIM_TIME": 0.05})
    # CRC, counter 0 | STEP 7 at bit 12 | SIM_TIME 50 ms at bit 36
    body = bytes([0x70, 0, 0, 50 << 4 & 0xF0, 50 >> 4, 0, 0])
    assert bytes(frame.data[1:]) == body
    assert frame.data[0] == crc8h2f(body + bytes([49]))  # E2EDataID of HIL_SYNC
    frame = enc.encode("ECU_CMD", {"THROTTLE_ANGLE": 0.0, "BRAKE_PRESSURE": 0.0,
                                   "A_DES": -0.01, "STEP": 0})
    # A_DES -1 raw, 12-bit two's complement 0xFFF at bits 36..47 -> bytes 4 (high nibble), 5
    assert frame.data[4] == 0xF0 and frame.data[5] == 0xFF
    assert decode(frame)[1]["A_DES"] == pytest.approx(-0.01)


def test_signal_names_are_unique_and_fields_map_both_ways() -> None:
    """ARXML needs unique signal names; the code's field names come back through one rule."""
    names = [s.name for m in DB.messages for s in m.signals]
    assert len(names) == len(set(names))
    for m in DB.messages:
        fields = [field_name(m, s.name) for s in m.signals]
        assert len(fields) == len(set(fields)), m.name
        assert all(signal_name(m, f) == s.name for f, s in zip(fields, m.signals, strict=True))
    obj = DB.get_message_by_name("OBJ_LO")
    assert field_name(obj, "OBJ_LO_GAP") == "GAP" and signal_name(obj, "GAP") == "OBJ_LO_GAP"
    assert signal_name(DB.get_message_by_name("ECU_CMD"), "A_DES") == "A_DES"
    with pytest.raises(KeyError, match="OBJ_LO has no field SPEED"):
        signal_name(obj, "SPEED")


def test_counter_wraps_per_message_and_is_in_byte_1() -> None:
    enc = Encoder()
    host = {"SPEED": 20.0, "ACCEL": 0.0, "ENGINE_SPEED": 2000.0, "GEAR": 4}
    counters = [enc.encode("HOST_STATE", host).data[1] & 0x0F for _ in range(18)]
    assert counters == [*range(16), 0, 1]
    cam = enc.encode("LANE_CAMERA", {"LAT_OFFSET": 0.0, "LANE_WIDTH": 3.5, "LANE_INDEX": 1})
    assert cam.data[1] & 0x0F == 0  # independent counter per message
    assert enc.counters == {"HOST_STATE": 2, "LANE_CAMERA": 1}


def test_enums_and_bools_encode_as_numbers() -> None:
    from lcacc_ecu.core.types import TurnSignal

    frame = Encoder().encode("DRIVER_INPUTS", {
        "TURN_SIGNAL": TurnSignal.RIGHT, "ACC_MAIN": True, "BRAKE_PEDAL": False,
        "GAS_PEDAL": False, "SET_SPEED": 25.0, "TIME_GAP": 1.5, "STYLE": 1.0})
    values = decode(frame, choices=True)[1]
    assert values["TURN_SIGNAL"] == "RIGHT" and values["ACC_MAIN"] == "ON"


@pytest.mark.parametrize(
    ("signals", "match"),
    [
        ({"SPEED": 70.0, "ACCEL": 0.0, "ENGINE_SPEED": 0.0, "GEAR": 0}, "SPEED"),
        ({"SPEED": 1.0, "ACCEL": 0.0, "ENGINE_SPEED": 0.0}, "GEAR"),
        ({"SPEED": 1.0, "ACCEL": 0.0, "ENGINE_SPEED": 0.0, "GEAR": 0, "FOO": 1}, "FOO"),
        ({"SPEED": math.nan, "ACCEL": 0.0, "ENGINE_SPEED": 0.0, "GEAR": 0}, "finite"),
        ({"SPEED": "fast", "ACCEL": 0.0, "ENGINE_SPEED": 0.0, "GEAR": 0}, "number"),
        ({"SPEED": 1.0, "ACCEL": 0.0, "ENGINE_SPEED": 0.0, "GEAR": 0, "COUNTER": 3}, "COUNTER"),
    ],
)
def test_encode_errors_name_the_signal(signals: dict, match: str) -> None:
    enc = Encoder()
    with pytest.raises(EncodeError, match=match):
        enc.encode("HOST_STATE", signals)
    assert enc.counters == {}  # a failed encode does not consume a counter value


def test_unknown_names_and_ids() -> None:
    with pytest.raises(KeyError):
        Encoder().encode("NO_SUCH", {})
    with pytest.raises(KeyError, match="0x7FF"):
        decode(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8)))


def test_range_violation_on_raw_values() -> None:
    spec = message_specs()[DB.get_message_by_name("OBJ_LO").frame_id]
    ok = {"OBJ_LO_CRC": 255, "OBJ_LO_COUNTER": 15, "OBJ_LO_PRESENT": 1, "OBJ_LO_LANE": 2,
          "OBJ_LO_GAP": 12500, "OBJ_LO_REL_SPEED": -7000, "OBJ_LO_OBJECT_ID": 255}
    assert range_violation(spec, ok) is None
    assert range_violation(spec, {**ok, "OBJ_LO_GAP": 12501}) == "OBJ_LO_GAP"  # 250.02 m
    assert range_violation(spec, {**ok, "OBJ_LO_LANE": 3}) == "OBJ_LO_LANE"  # no such lane
    assert range_violation(spec, {**ok, "OBJ_LO_REL_SPEED": -7001}) == "OBJ_LO_REL_SPEED"
    assert to_physical(spec, ok)["GAP"] == pytest.approx(250.0)  # physical values by field


def test_unchecked_decode_tolerates_short_frames() -> None:
    frame = Encoder().encode("HIL_SYNC", {"STEP": 1, "SIM_TIME": 1.0})
    name, values = decode(can.Message(arbitration_id=frame.arbitration_id, is_extended_id=False,
                                      data=frame.data[:5]))
    assert name == "HIL_SYNC" and values == {"CRC": frame.data[0], "COUNTER": 0, "STEP": 1}


_PLAIN = [m for m in DB.messages if not m.is_multiplexed()]


@pytest.mark.parametrize("message", _PLAIN, ids=[m.name for m in _PLAIN])
def test_the_per_frame_packer_gives_cantools_bytes_for_any_in_range_value(message) -> None:
    """encode_in_range packs plain messages itself (issue 26: cantools' encode was a third of
    a frame's cost); the bytes must be cantools' own for every value the DBC allows,
    including the bounds, negative values and values between two raw steps."""
    import random

    rng = random.Random(message.frame_id)
    reserved = {e2e.CRC_SIGNAL, e2e.COUNTER_SIGNAL}
    fields = [s for s in message.signals if field_name(message, s.name) not in reserved]
    fast, slow = Encoder(DB), Encoder(DB)
    for k in range(200):
        values = {}
        for s in fields:
            lo = s.minimum if s.minimum is not None else 0.0
            hi = s.maximum if s.maximum is not None else 0.0
            pick = (lo, hi, (lo + hi) / 2.0)[k] if k < 3 else rng.uniform(lo, hi)
            values[field_name(message, s.name)] = pick
        got = fast.encode_in_range(message.name, values)
        want = slow.encode(message.name, values)  # cantools, strict
        assert bytes(got.data) == bytes(want.data), (message.name, values)


@pytest.mark.parametrize("message", list(DB.messages), ids=[m.name for m in DB.messages])
def test_encode_saturated_is_clamping_then_encode_in_range(message) -> None:
    """The one-pass saturate-and-pack path (issue 26) gives the frames, alive counters and
    errors of clamping each value to its DBC range and calling encode_in_range: values far
    outside the ranges, on their bounds and inside, for every message of the contract."""
    import random

    rng = random.Random(message.name)
    reserved = {e2e.CRC_SIGNAL, e2e.COUNTER_SIGNAL}
    selector = next((s for s in message.signals if s.is_multiplexer), None)
    fast, slow = Encoder(DB), Encoder(DB)
    for k in range(60):
        page = None if selector is None else k % 5
        values: dict[str, float] = {} if selector is None else \
            {field_name(message, selector.name): page}
        for s in message.signals:
            name = field_name(message, s.name)
            if name in reserved or s.is_multiplexer or \
                    (s.multiplexer_ids is not None and page not in s.multiplexer_ids):
                continue
            lo, hi = s.minimum or 0.0, s.maximum or 0.0
            span = hi - lo
            values[name] = (lo, hi, lo - 10.0 * span - 1.0, hi + 10.0 * span + 1.0)[k] \
                if k < 4 else rng.uniform(lo - span, hi + span)
        clamped = {f: min(max(float(v), lo), hi) for f, v in values.items()
                   for lo, hi in [fast._plan(message.name).bounds[f]]}
        got = fast.encode_saturated(message.name, values)
        want = slow.encode_in_range(message.name, clamped)
        assert bytes(got.data) == bytes(want.data), (message.name, values)
        assert (got.arbitration_id, got.dlc) == (want.arbitration_id, want.dlc)
    assert fast.counters == slow.counters
    if message.name == "OBJ_LO":
        with pytest.raises(EncodeError, match="finite"):
            fast.encode_saturated("OBJ_LO", dict(PRESENT=1, LANE=0, GAP=math.nan,
                                                 REL_SPEED=0.0, OBJECT_ID=1))
        with pytest.raises(EncodeError):  # a missing signal: encode_in_range's error
            fast.encode_saturated("OBJ_LO", dict(PRESENT=1, LANE=0, GAP=1.0, OBJECT_ID=1))
        with pytest.raises(EncodeError, match="filled by the Encoder"):
            fast.encode_saturated("OBJ_LO", dict(PRESENT=1, LANE=0, GAP=1.0, REL_SPEED=0.0,
                                                 COUNTER=3))
        with pytest.raises(KeyError):  # a field the message does not have
            fast.encode_saturated("OBJ_LO", dict(PRESENT=1, LANE=0, GAP=1.0, REL_SPEED=0.0,
                                                 NOPE=3))
    if message.name == "ECU_DIAG":  # the page's one pass, or the other path with its result
        timing = dict(PAGE=0, COMPUTE_TIME=1.0, LATENESS=2.0, DEADLINE_MISSES=1)
        odd = [{**timing, "LATENESS": math.nan}, {**timing, "SPOOFED": 2},
               {k: v for k, v in timing.items() if k != "LATENESS"}, {**timing, "PAGE": 9},
               {**timing, "PAGE": 0.4}, {**timing, "PAGE": math.nan},
               {k: v for k, v in timing.items() if k != "PAGE"}]
        for values in odd:
            outcomes = []
            for encoder in (fast, slow):
                plan = encoder._plan(message.name)
                try:
                    if encoder is fast:
                        frame = encoder.encode_saturated(message.name, values)
                    else:
                        frame = encoder.encode_in_range(message.name, {
                            f: min(max(float(v), plan.bounds[f][0]), plan.bounds[f][1])
                            for f, v in values.items()})
                    outcomes.append(bytes(frame.data))
                except EncodeError as exc:
                    outcomes.append(str(exc))
            assert outcomes[0] == outcomes[1], values


_MUXED = [m for m in DB.messages if m.is_multiplexed()]


@pytest.mark.parametrize("message", _MUXED, ids=[m.name for m in _MUXED])
def test_the_packer_gives_cantools_bytes_for_every_page_of_a_multiplexed_message(message) -> None:
    """ECU_DIAG's five pages went through cantools' encode (~50 us a frame): the packer now
    takes each page's bits; the bytes must be cantools' for every page and value, and a
    selector without a page is still cantools' error."""
    import random

    rng = random.Random(message.frame_id)
    selector = next(s for s in message.signals if s.is_multiplexer)
    pages = sorted({i for s in message.signals for i in (s.multiplexer_ids or ())})
    fast, slow = Encoder(DB), Encoder(DB)
    for k in range(100 * len(pages)):
        page = pages[k % len(pages)]
        values: dict[str, float] = {field_name(message, selector.name): page}
        for s in message.signals:
            if page in (s.multiplexer_ids or ()):
                lo, hi = s.minimum or 0.0, s.maximum or 0.0
                pick = (lo, hi)[k // len(pages)] if k < 2 * len(pages) else rng.uniform(lo, hi)
                values[field_name(message, s.name)] = pick
        got = fast.encode_in_range(message.name, values)
        want = slow.encode(message.name, values)  # cantools, strict
        assert bytes(got.data) == bytes(want.data), (message.name, values)
    with pytest.raises(EncodeError, match="multiplexer"):
        fast.encode_in_range(message.name, {field_name(message, selector.name): 7})


def test_the_packer_leaves_a_value_that_does_not_fit_to_cantools_error() -> None:
    with pytest.raises(EncodeError, match="OBJ_LO"):
        Encoder(DB).encode_in_range("OBJ_LO", dict(PRESENT=1, LANE=0, GAP=1e6, REL_SPEED=0.0,
                                                   OBJECT_ID=1))
    with pytest.raises(EncodeError):  # a missing signal
        Encoder(DB).encode_in_range("OBJ_LO", dict(PRESENT=1, LANE=0, GAP=1.0, OBJECT_ID=1))


@pytest.mark.parametrize(("near", "want"), [
    (0.475, 0.48), (-0.475, -0.48),  # 47.5 steps: the even neighbour is 48
    (0.465, 0.46), (-0.465, -0.46),  # 46.5 steps: 46
    (1.425, 1.42), (0.005, 0.0), (-0.025, -0.02),
])
def test_a_value_half_way_between_two_steps_goes_to_the_even_one_whatever_its_last_bits(
        near: float, want: float) -> None:
    for rel in (0.0, 1e-13, -1e-13, 3e-12, -3e-12):
        v = near * (1.0 + rel)
        assert untied(v, 0.01) == pytest.approx(want, abs=1e-12), (near, rel)
        assert round(untied(v, 0.01) / 0.01) == round(want / 0.01)


def test_values_off_a_tie_pass_untouched_and_the_offset_counts() -> None:
    for v in (0.0, 0.47, 0.4749, 0.4751, -3.3, 12.3456, 1e-9, math.inf, -math.inf):
        assert untied(v, 0.01) == v  # the very same float: the encoder rounds as before
    assert math.isnan(untied(math.nan, 0.01))
    # half-way in raw steps of (value - offset) / scale: 2.5 steps of 0.5 above 1.0
    assert untied(2.25 + 1e-14, 0.5, 1.0) == 2.0
    assert untied(2.26, 0.5, 1.0) == 2.26
    assert untied(22_500.0 * (1 - 1e-14), 5000.0) == 20_000.0  # 4.5 steps of 5 kPa: 4
