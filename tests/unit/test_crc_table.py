"""The table-driven profile 2 CRC is cantools' compute_profile2_crc, byte for byte."""

from __future__ import annotations

from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import given
from hypothesis import strategies as st

from lcacc_ecu.can import e2e


@given(st.binary(min_size=2, max_size=8), st.integers(0, 255))
def test_table_crc_equals_cantools(payload: bytes, data_id: int) -> None:
    assert e2e.crc8h2f(payload, data_id) == compute_profile2_crc(payload, data_id)


@given(st.binary(min_size=2, max_size=8), st.integers(0, 255))
def test_protect_then_check_round_trips(payload: bytes, data_id: int) -> None:
    framed = e2e.protect_id(payload, data_id)
    assert e2e.crc_ok_id(framed, data_id)
    assert not e2e.crc_ok_id(bytes((framed[0] ^ 0x01,)) + framed[1:], data_id)


def test_too_short_payload_is_never_valid() -> None:
    assert not e2e.crc_ok_id(b"\x00", 1)
