"""The rig's virtual buses deliver what python-can's virtual bus delivers: the embedded bus's
without deepcopy, the in-process run's without queues (one thread)."""

from __future__ import annotations

import uuid

import can
import pytest

from hil.bus import inproc_bus
from hil.bus.inproc_bus import InprocBus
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


@pytest.mark.parametrize("interface", [INTERFACE, inproc_bus.INTERFACE])
@pytest.mark.parametrize("opts", [{}, {"receive_own_messages": True},
                                  {"preserve_timestamps": True}])
def test_delivers_what_the_virtual_bus_delivers(opts: dict[str, object], interface: str) -> None:
    lean, lean_own = _exchange(interface, **opts)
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


@pytest.mark.parametrize(("interface", "kind"), [(INTERFACE, LeanVirtualBus),
                                                (inproc_bus.INTERFACE, InprocBus)])
def test_python_can_opens_it_by_name(interface: str, kind: type) -> None:
    bus = can.Bus(interface=interface, channel=f"lean-{uuid.uuid4().hex}")
    try:
        assert isinstance(bus, kind)
    finally:
        bus.shutdown()


def test_the_inproc_bus_filters_as_python_can_does_and_forgets_a_closed_end() -> None:
    """Exact 11-bit filters by set look-up, others by python-can's scan; an 11-bit frame
    whose ID has bits above 0x7FF matches as python-can's rule matches it (masked)."""
    channel = f"lean-{uuid.uuid4().hex}"
    exact = [{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}]
    buses = [can.Bus(interface=i, channel=channel if i == inproc_bus.INTERFACE else channel + "v",
                     can_filters=f) for i in (inproc_bus.INTERFACE, "virtual")
             for f in (exact, [{"can_id": 0, "can_mask": 0x1FFFFFFF, "extended": True}], None)]
    tx = {i: can.Bus(interface=i, channel=channel if i == inproc_bus.INTERFACE
                     else channel + "v") for i in (inproc_bus.INTERFACE, "virtual")}
    frames = [can.Message(arbitration_id=a, is_extended_id=x, data=b"\x01")
              for a, x in ((0x123, False), (0x923, False), (0x123, True), (0, True), (5, False))]
    try:
        for msg in frames:
            for bus in tx.values():
                bus.send(msg)
        # a frame the virtual bus's filters drop ends one recv(0.0) with None
        got = [[(m.arbitration_id, m.is_extended_id) for m in
                (b.recv(0.0) for _ in range(2 * len(frames))) if m is not None] for b in buses]
        assert got[:3] == got[3:]  # the in-process ends as python-can's virtual ones
        assert got[0] == [(0x123, False), (0x923, False)] and got[1] == [(0, True)]
        assert len(got[2]) == len(frames)
    finally:
        for bus in [*buses, *tx.values()]:
            bus.shutdown()
    assert channel not in InprocBus._channels
