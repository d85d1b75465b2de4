"""CAN fast paths: the same bytes, CRCs and decisions as the validated paths they shortcut."""

from __future__ import annotations

import copy
import math
import random

import pytest
from cantools.autosar import check_profile2_crc
from cantools.database.can import Database

from lcacc_ecu.can import e2e
from lcacc_ecu.can.codec import (
    EncodeError,
    Encoder,
    checked_physical,
    decode_raw,
    message_specs,
    range_violation,
    spec_of,
    to_physical,
    unpack_checked,
)
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.names import field_name

DB = load_database()
HOST = {"SPEED": 20.0, "ACCEL": -1.5, "ENGINE_SPEED": 2000.0, "GEAR": 4.0}


def _values(name: str, page: int | None, frac: float) -> dict[str, float]:
    """Every settable signal of ``name`` (page ``page``) at ``frac`` of its DBC range."""
    m = DB.get_message_by_name(name)
    out: dict[str, float] = {}
    for s in m.signals:
        if e2e.is_protected(m) and e2e.is_e2e_signal(m, s.name):
            continue
        if s.multiplexer_ids and page not in s.multiplexer_ids:
            continue
        if s.is_multiplexer:
            out[field_name(m, s.name)] = float(page)
        else:
            out[field_name(m, s.name)] = s.minimum + frac * (s.maximum - s.minimum)
    return out


def _pages(name: str) -> list[int | None]:
    m = DB.get_message_by_name(name)
    return sorted({i for s in m.signals for i in (s.multiplexer_ids or ())}) or [None]


@pytest.mark.parametrize("name", sorted(m.name for m in DB.messages))
def test_encode_in_range_gives_the_bytes_of_the_strict_encode(name: str) -> None:
    strict, fast = Encoder(), Encoder()
    for page in _pages(name):
        for frac in (0.0, 0.137, 0.5, 0.9, 1.0):
            values = _values(name, page, frac)
            a, b = strict.encode(name, values), fast.encode_in_range(name, values)
            assert bytes(a.data) == bytes(b.data)
            assert (a.arbitration_id, a.dlc, a.is_extended_id) == (
                b.arbitration_id, b.dlc, b.is_extended_id)
    assert strict.counters == fast.counters


@pytest.mark.parametrize(
    ("signals", "match"),
    [
        ({**HOST, "SPEED": math.nan}, "finite"),
        ({k: v for k, v in HOST.items() if k != "GEAR"}, "GEAR"),
        ({**HOST, "FOO": 1.0}, "FOO"),
        ({**HOST, "CRC": 3.0}, "CRC"),
    ],
)
def test_encode_in_range_still_rejects_what_saturation_cannot_fix(
    signals: dict[str, float], match: str
) -> None:
    enc = Encoder()
    with pytest.raises(EncodeError, match=match):
        enc.encode_in_range("HOST_STATE", signals)
    assert enc.counters == {}  # a failed encode does not consume a counter value


def test_fixed_data_id_is_the_attached_id_and_gives_cantools_crc() -> None:
    protected = [m for m in DB.messages if e2e.is_protected(m)]
    assert protected
    enc = Encoder()
    for m in protected:
        assert e2e.fixed_data_id(m) == e2e.data_id(m)
        frame = enc.encode(m.name, _values(m.name, _pages(m.name)[0], 0.3))
        payload = bytes(frame.data)
        assert e2e.protect_id(payload, e2e.data_id(m)) == e2e.protect(payload, m) == payload
        assert e2e.crc_ok_id(payload, e2e.data_id(m)) and check_profile2_crc(payload, m)
        bad = bytes([payload[0] ^ 0x01]) + payload[1:]
        assert not e2e.crc_ok_id(bad, e2e.data_id(m)) and not e2e.crc_ok(bad, m)
    unprotected = [m for m in DB.messages if not e2e.is_protected(m)]
    assert all(e2e.fixed_data_id(m) is None for m in unprotected)  # none left: HIL_SYNC has E2E


def test_no_fixed_data_id_when_the_id_list_varies_per_counter() -> None:
    # A private copy: the shared database must stay read-only.
    db = Database(messages=[copy.deepcopy(DB.get_message_by_name("HOST_STATE"))])
    m = db.messages[0]
    assert m.autosar is not None and m.autosar.e2e is not None
    m.autosar.e2e.data_ids = list(range(16))
    assert e2e.fixed_data_id(m) is None
    # The encoder then falls back to the message-based CRC: counter 1 uses data ID 1.
    enc = Encoder(db)
    enc.encode("HOST_STATE", HOST)
    frame = enc.encode("HOST_STATE", HOST)
    assert frame.data[1] & 0x0F == 1 and check_profile2_crc(bytes(frame.data), m)
    assert not e2e.crc_ok_id(bytes(frame.data), 0)


@pytest.mark.parametrize("name", sorted(m.name for m in DB.messages))
def test_checked_physical_is_range_violation_then_to_physical(name: str) -> None:
    m = DB.get_message_by_name(name)
    spec = message_specs()[m.frame_id]
    enc = Encoder()
    raw = decode_raw(spec, bytes(enc.encode(name, _values(name, _pages(name)[-1], 0.7)).data))
    assert checked_physical(spec, raw) == to_physical(spec, raw)
    assert range_violation(spec, raw) is None
    for sig, s in spec.signals.items():
        if math.isfinite(s.raw_max):
            over = {**raw, sig: s.raw_max + 1}
            assert range_violation(spec, over) == sig and checked_physical(spec, over) is None
        if math.isfinite(s.raw_min):
            under = {**raw, sig: s.raw_min - 1}
            assert checked_physical(spec, under) is None


@pytest.mark.parametrize("name", sorted(m.name for m in DB.messages))
def test_decode_raw_gives_cantools_raw_values_for_any_payload(name: str) -> None:
    """Issue 26: the receive path unpacks plain messages and the pages of multiplexed ones
    itself; for every message of the contract and random payloads (every bit pattern, signed
    fields negative too) the raw values, and their order, are cantools'
    decode(decode_choices=False, scaling=False)."""
    m = DB.get_message_by_name(name)
    spec = spec_of(m)
    rng = random.Random(name)
    for _ in range(300):
        data = bytes(rng.getrandbits(8) for _ in range(m.length))
        try:
            want = m.decode(data, decode_choices=False, scaling=False)
        except Exception:  # an undefined multiplexer page: cantools' path raises, as before
            assert spec.unpack is None
            continue
        got = decode_raw(spec, data)
        assert list(got.items()) == list(want.items())
        if spec.checked is not None:  # the receive path's one-pass decode and range check
            physical = unpack_checked(spec, data)
            expected = checked_physical(spec, got)
            assert physical is None if expected is None else \
                list(physical.items()) == list(expected.items())
    assert spec.unpack is not None or (m.is_multiplexed() and spec.pages is not None)
    assert (spec.checked is None) == (spec.unpack is None)
