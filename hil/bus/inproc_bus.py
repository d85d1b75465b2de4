"""The bus of ``lcacc run --inproc``: python-can's virtual bus for one thread.

Both nodes of an in-process run live in one thread and never wait on the bus (a receive that
finds nothing advances the run's virtual time instead), so the locks, condition variables and
timed waits of :class:`queue.Queue` behind :class:`~hil.bus.lean_virtual.LeanVirtualBus` do
nothing but cost: ~9 us a frame for the send, the receive and its filter scan, against ~3 us
here (11,438 frames an s1 run, and ~6,000 receives that find nothing).

:class:`InprocBus` delivers what the virtual bus delivers (the frame fields, ``is_rx``, the
channel, timestamps, ``receive_own_messages``, the receive filters: the same tests run on
both): each receiver's frames go into a :class:`collections.deque` at send time, filtered
there by python-can's own rule (exact 11-bit filters, the nodes' kind, by one set look-up).
A receive never blocks: it returns None at once when nothing is queued, whatever its timeout,
because in one thread nothing can arrive while it waits. Not thread-safe, by design; the
embedded bus of a two-process run keeps the virtual bus. Registered with python-can as the
interface ``lcacc-inproc`` (pyproject.toml).
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any, ClassVar

import can

from hil.bus.lean_virtual import copy_frame

INTERFACE = "lcacc-inproc"
_STD_MASK = 0x7FF


class InprocBus(can.BusABC):
    """One end of a single-threaded in-process CAN channel (see the module docstring)."""

    _channels: ClassVar[dict[Any, list[InprocBus]]] = {}

    def __init__(self, channel: Any = None, receive_own_messages: bool = False,
                 preserve_timestamps: bool = False, **kwargs: Any) -> None:
        self._ids: frozenset[int] | None = None  # set_filters (from BusABC) fills it
        super().__init__(channel=channel, receive_own_messages=receive_own_messages, **kwargs)
        self.channel_id = channel
        self.channel_info = f"in-process channel {channel}"
        self.receive_own_messages = receive_own_messages
        self.preserve_timestamps = preserve_timestamps
        self._rx: deque[can.Message] = deque()
        self._open = True
        self._peers = self._channels.setdefault(channel, [])
        self._peers.append(self)

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        """Exact 11-bit filters become one set of IDs; others go through python-can's scan."""
        std = filters is not None and all(
            f.get("extended") is False and f["can_mask"] == _STD_MASK for f in filters)
        self._ids = frozenset(f["can_id"] & _STD_MASK for f in filters) \
            if std and filters is not None else None

    def _wants(self, msg: can.Message) -> bool:
        """python-can's filter rule (``BusABC._matches_filters``)."""
        if self._ids is not None:
            return not msg.is_extended_id and msg.arbitration_id & _STD_MASK in self._ids
        return self._matches_filters(msg)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        for bus in self._peers:
            if bus is self and not self.receive_own_messages:
                continue
            if not bus._wants(msg):
                continue
            copy = copy_frame(msg)
            copy.timestamp = timestamp
            copy.channel = self.channel_id
            copy.is_rx = bus is not self
            bus._rx.append(copy)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next queued frame, or None at once (nothing can arrive while one thread
        waits)."""
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        return self._rx.popleft() if self._rx else None

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            self._peers.remove(self)
            if not self._peers:
                self._channels.pop(self.channel_id, None)
        super().shutdown()
