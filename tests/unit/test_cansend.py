"""can-utils cansend syntax for `lcacc send`."""

from __future__ import annotations

import pytest

from hil.third_node.cansend import FrameSyntaxError, parse_frame


def test_classic_extended_remote_and_fd_frames():
    m = parse_frame("123#DEADBEEF")
    assert (m.arbitration_id, m.is_extended_id) == (0x123, False)
    assert bytes(m.data) == b"\xde\xad\xbe\xef"
    assert parse_frame("5AA#").dlc == 0
    e = parse_frame("1F334455#11.22.33")
    assert (e.arbitration_id, e.is_extended_id) == (0x1F334455, True)
    assert bytes(e.data) == b"\x11\x22\x33"
    r = parse_frame("123#R3")
    assert r.is_remote_frame and r.dlc == 3
    assert parse_frame("123#R").dlc == 0
    fd = parse_frame("213##311223344")
    assert fd.is_fd and fd.bitrate_switch and fd.error_state_indicator
    assert bytes(fd.data) == bytes.fromhex("11223344")


@pytest.mark.parametrize(("text", "why"), [
    ("123", "expected <can_id>#"),
    ("12#00", "3 hex digits"),
    ("800#00", "out of range"),
    ("12G#00", "not hexadecimal"),
    ("123#ABC", "odd number"),
    ("123#" + "00" * 9, "0..8"),
    ("123#R9", "> 8"),
    ("123##1" + "00" * 9, "allowed"),
])
def test_bad_frames_say_what_is_wrong(text, why):
    with pytest.raises(FrameSyntaxError, match=why):
        parse_frame(text)
