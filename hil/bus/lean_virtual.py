"""python-can's ``virtual`` bus without ``copy.deepcopy`` on every frame: the rig's own buses.

The embedded bus server relays every frame of a two-process run through a virtual channel
(one end per client and one for the bus log), and ``lcacc run --inproc`` puts both nodes on
one. :class:`can.interfaces.virtual.VirtualBus` copies each frame for each receiver with
``copy.deepcopy``, whose memo machinery costs ~4.4 us a frame against ~0.7 us for building
the same :class:`can.Message` directly (python-can 4.x on this machine): 11,438 frames to two
or three receivers are ~0.1 s of CPU per s1 run, on the same two cores as the nodes.

:class:`LeanVirtualBus` is the same bus (queues, locking, filters, timestamps, ``is_rx``,
``receive_own_messages``) with that copy alone replaced; it is registered with python-can as
the interface ``lcacc-virtual`` (pyproject.toml's ``can.interface`` entry point), so
``can.Bus(interface="lcacc-virtual", channel=...)`` opens it. Every field of a frame is an
immutable value but ``data``, which gets its own bytearray, as deepcopy gave it.
"""

from __future__ import annotations

import queue
import time

import can
from can.interfaces.virtual import VirtualBus

INTERFACE = "lcacc-virtual"


def copy_frame(msg: can.Message) -> can.Message:
    """``copy.deepcopy(msg)`` for a frame: python-can's shallow copy (it shares ``data``)
    with a data bytearray of its own."""
    copy = msg.__copy__()
    copy.data = bytearray(msg.data)
    return copy


class LeanVirtualBus(VirtualBus):
    """:class:`~can.interfaces.virtual.VirtualBus` whose ``send`` copies with
    :func:`copy_frame` (python-can 4.x's ``send`` otherwise, line for line)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            msg_copy = copy_frame(msg)
            msg_copy.timestamp = timestamp
            msg_copy.channel = self.channel_id
            msg_copy.is_rx = bus_queue is not self.queue
            try:
                bus_queue.put(msg_copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")
