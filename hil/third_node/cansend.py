"""can-utils ``cansend`` frame syntax, for `lcacc send` (python-can parses no such strings).

    <can_id>#{data}            classic frame: 3 hex digits = 11-bit ID, 8 = 29-bit ID;
                               data 0..8 bytes as hex pairs, optionally separated by '.'
    <can_id>#R{len}            remote frame, optional DLC 0..8
    <can_id>##<flags>{data}    CAN FD frame: flags nibble (1 = BRS, 2 = ESI), 0..64 bytes

Examples: ``123#DEADBEEF``, ``5AA#``, ``1F334455#1122334455667788``, ``123#R``, ``123#R3``,
``213##311223344``, ``1A0#11.22.33``.
"""

from __future__ import annotations

import can

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


class FrameSyntaxError(ValueError):
    """A frame string that is not cansend syntax; the message says what is wrong."""


def _hex(text: str, what: str) -> int:
    try:
        return int(text, 16)
    except ValueError:
        raise FrameSyntaxError(f"{what} {text!r} is not hexadecimal") from None


def _data(text: str) -> bytes:
    digits = text.replace(".", "")
    if len(digits) % 2:
        raise FrameSyntaxError(f"data {text!r}: odd number of hex digits (bytes are 2 digits)")
    try:
        return bytes.fromhex(digits)
    except ValueError:
        raise FrameSyntaxError(f"data {text!r} is not hexadecimal") from None


def parse_frame(text: str) -> can.Message:
    """The frame ``text`` describes in cansend syntax; raises :class:`FrameSyntaxError`."""
    ident, sep, rest = text.strip().partition("#")
    if not sep:
        raise FrameSyntaxError(f"{text!r}: expected <can_id>#<data> (e.g. 123#DEADBEEF)")
    if len(ident) == 3:
        extended = False
    elif len(ident) == 8:
        extended = True
    else:
        raise FrameSyntaxError(f"CAN ID {ident!r}: 3 hex digits (11-bit) or 8 (29-bit)")
    can_id = _hex(ident, "CAN ID")
    if can_id > (0x1FFFFFFF if extended else 0x7FF):
        raise FrameSyntaxError(f"CAN ID {ident!r} out of range")
    if rest.startswith("#"):  # CAN FD
        if len(rest) < 2:
            raise FrameSyntaxError(f"{text!r}: CAN FD needs a flags digit after '##'")
        flags = _hex(rest[1], "CAN FD flags")
        data = _data(rest[2:])
        if len(data) > 64 or len(data) not in FD_LENGTHS:
            raise FrameSyntaxError(f"CAN FD data of {len(data)} bytes: allowed "
                                   f"{', '.join(map(str, FD_LENGTHS))}")
        return can.Message(arbitration_id=can_id, is_extended_id=extended, data=data,
                           is_fd=True, bitrate_switch=bool(flags & 1),
                           error_state_indicator=bool(flags & 2))
    if rest[:1] in ("R", "r"):
        dlc = _hex(rest[1:], "remote frame length") if rest[1:] else 0
        if dlc > 8:
            raise FrameSyntaxError(f"remote frame length {dlc} > 8")
        return can.Message(arbitration_id=can_id, is_extended_id=extended,
                           is_remote_frame=True, dlc=dlc)
    data = _data(rest)
    if len(data) > 8:
        raise FrameSyntaxError(f"{len(data)} data bytes: a classic frame carries 0..8 "
                               "(use ## for CAN FD)")
    return can.Message(arbitration_id=can_id, is_extended_id=extended, data=data)
