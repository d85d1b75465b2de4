"""The rig's virtual bus delivers what python-can's virtual bus delivers, without deepcopy."""

from __future__ import annotations

import uuid

import can
import pytest

from hil.bus.lean_virtual import INTERFACE, LeanVirtualBus, copy_frame

FRAMES = (
    can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False, timestamp=5.0),
    can.Message(arbitration_id=0x1ABCDE, data=bytes(8), is_extended_id=True),
    can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=4, is_extended_id=False),
    can.Message(arbitration_id=0x42, data=bytes(range(64)), is_fd=True, bitrate_switch=True,
                error_state_indicator=True, is_extended_id=False),
)

FIELDS = ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "dlc",
          "data", "is_fd", "is_rx", "bitrate_switch", "error_state_indicator")


def _exchange(interface: str, **opts: object) -> tuple[list[can.Message], list[can.Message]]:
    """Send FRAMES from one end; what the other end and the sender itself received."""
    channel = f"lean-{uuid.uuid4().hex}"
    tx = can.Bus(interface=interface, channel=channel, **opts)  # type: ignore[arg-type]
    rx = can.Bus(interface=interface, channel=channel,
                 can_filters=[{"can_id": 0x100, "can_mask": 0x700, "extended": False},
                              {"can_id": 0x42, "can_mask": 0x7FF, "extended": False}])
    try:
        for msg in FRAMES:
            tx.send(msg)
        # a frame the filters drop ends one recv(0.0) with None: ask as often as was sent
        got = [m for m in (rx.recv(0.0) for _ in range(2 * len(FRAMES))) if m is not None]
        own = [m for m in (tx.recv(0.0) for _ in range(2 * len(FRAMES))) if m is not None]
        assert {m.channel for m in got + own} <= {channel}
    finally:
        tx.shutdown()
        rx.shutdown()
    return got, own


def _fields(frames: list[can.Message]) -> list[tuple[object, ...]]:
    return [tuple(getattr(m, f) for f in FIELDS) for m in frames]


@pytest.mark.parametrize("opts", [{}, {"receive_own_messages": True},
                                  {"preserve_timestamps": True}])
def test_delivers_what_the_virtual_bus_delivers(opts: dict[str, object]) -> None:
    lean, lean_own = _exchange(INTERFACE, **opts)
    plain, plain_own = _exchange("virtual", **opts)
    assert _fields(lean) == _fields(plain)
    assert _fields(lean_own) == _fields(plain_own)
    assert [m.arbitration_id for m in lean] == [0x123, 0x42]  # the filters held
    assert all(m.is_rx for m in lean) and not any(m.is_rx for m in lean_own)
    assert len(lean_own) == (len(FRAMES) if opts.get("receive_own_messages") else 0)
    if opts.get("preserve_timestamps"):
        assert lean[0].timestamp == 5.0


def test_each_receiver_gets_its_own_data() -> None:
    msg = FRAMES[0]
    copy = copy_frame(msg)
    assert copy is not msg and copy.data is not msg.data
    assert _fields([copy]) == _fields([msg])
    assert (copy.timestamp, copy.channel) == (msg.timestamp, msg.channel)
    copy.data[0] = 0xFF
    assert msg.data[0] == 0x01


def test_python_can_opens_it_by_name() -> None:
    bus = can.Bus(interface=INTERFACE, channel=f"lean-{uuid.uuid4().hex}")
    try:
        assert isinstance(bus, LeanVirtualBus)
    finally:
        bus.shutdown()
