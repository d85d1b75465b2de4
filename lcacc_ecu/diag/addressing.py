"""ISO-TP addressing and timing of the diagnostic link (11-bit normal addressing, as
ISO 15765-4 assigns to the first ECU). Documented in the DBC and docs/diagnostics.md."""

from __future__ import annotations

from typing import Any

PHYSICAL_REQUEST = 0x7E0  # tester -> ECU
RESPONSE = 0x7E8  # ECU -> tester (answers to physical and functional requests)
FUNCTIONAL_REQUEST = 0x7DF  # tester -> all ECUs (single frames only)
SERVER_RX_IDS: tuple[int, ...] = (PHYSICAL_REQUEST, FUNCTIONAL_REQUEST)
PADDING = 0xCC  # every frame padded to 8 bytes (ISO 15765-4)

#: can-isotp parameters of both sides: no separation time, no block limit, padded frames.
ISOTP_PARAMS: dict[str, Any] = {
    "stmin": 0,
    "blocksize": 0,
    "tx_padding": PADDING,
    "tx_data_length": 8,
    "rx_flowcontrol_timeout": 1000,
    "rx_consecutive_frame_timeout": 1000,
    "max_frame_size": 4095,
}
