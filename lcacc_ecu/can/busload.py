"""Cyclic bus load of the contract, computed from the DBC.

Worst-case frame length with bit stuffing (Davis, Burns, Bril, Lukkien 2007, "Controller Area
Network (CAN) schedulability analysis: refuted, revisited and revised", eq. 2):
``bits(n) = g + 8n + 13 + floor((g + 8n - 1) / 4)`` with ``g = 34`` for 11-bit and ``54`` for
29-bit identifiers, n data bytes; this includes the 3-bit interframe space (135 bits for an
8-byte standard frame). Each cyclic message sends one frame per ``GenMsgCycleTime``; a
multiplexed message sends one frame per multiplexer value per cycle (the contract sends all
ECU_DIAG pages back to back). Event messages carry no cyclic load.
"""

from __future__ import annotations

from dataclasses import dataclass

from cantools.database.can import Database, Message

from lcacc_ecu.can.dbc import BITRATE, load_database


def frame_bits_worst_case(dlc: int, extended: bool = False) -> int:
    """Bits on the wire of one classic CAN data frame with worst-case stuffing."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC must be 0..8 (got {dlc})")
    g = 54 if extended else 34
    return g + 8 * dlc + 13 + (g + 8 * dlc - 1) // 4


def frames_per_cycle(message: Message) -> int:
    """1, or the number of multiplexer values of a multiplexed message."""
    mux = [s for s in message.signals if s.is_multiplexer]
    if not mux:
        return 1
    values = {v for s in message.signals for v in (s.multiplexer_ids or ())}
    return max(1, len(values))


@dataclass(frozen=True, slots=True)
class MessageLoad:
    name: str
    frames_per_s: float
    bits_per_s: float


def message_loads(db: Database | None = None) -> list[MessageLoad]:
    """Cyclic load of every cyclic message."""
    db = db or load_database()
    out = []
    for m in db.messages:
        if not m.cycle_time:
            continue
        fps = frames_per_cycle(m) * 1000.0 / m.cycle_time
        out.append(MessageLoad(m.name, fps, fps * frame_bits_worst_case(m.length,
                                                                         m.is_extended_frame)))
    return out


def bus_load(db: Database | None = None, bitrate: int = BITRATE) -> float:
    """Worst-case cyclic bus load as a fraction of ``bitrate`` (0.084 = 8.4 %)."""
    return sum(x.bits_per_s for x in message_loads(db)) / bitrate
