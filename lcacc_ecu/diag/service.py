"""The diagnostic server's thread: its own bus connection, can-isotp, the UDS server.

Why a thread with its own bus (not frames taken from the node loop): the node's loop blocks
in its clock's ``recv`` until the next deadline (real time) or sync frame (lock-step), so a
request seen there would wait up to a cycle and a multi-frame response would take a cycle per
flow control; and the loop must never wait on ISO-TP. A second connection to the same bus
(a second SocketCAN socket, a second client of the embedded bus) filtered to 0x7E0/0x7DF
gives the server every request within microseconds and keeps those IDs out of the node's
receive filter, so its supervision never counts them as unknown frames. The node and the
server share only :class:`~lcacc_ecu.diag.link.DiagLink`.

The ISO-TP layers are can-isotp's ``TransportLayerLogic`` stepped by this thread without
threads of their own: physical requests on 0x7E0 with responses and flow control on 0x7E8,
functional requests on 0x7DF (listen-only: single frames; answers go out physically).
The thread also persists the DTC memory when it changed (at most every ``FLUSH_S``), off the
control loop, and at stop. A lost bus is reopened with backoff; the node is not affected.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable

import can
import isotp

from lcacc_ecu.diag.addressing import FUNCTIONAL_REQUEST, ISOTP_PARAMS, PHYSICAL_REQUEST, RESPONSE
from lcacc_ecu.diag.link import DiagLink
from lcacc_ecu.diag.server import UdsServer
from lcacc_ecu.diag.store import StateStore

IDLE_WAIT_S = 0.05  # receive timeout while nothing is in transfer
BUSY_WAIT_S = 0.001  # ... while a multi-frame transfer is under way
FLUSH_S = 0.2  # at most this often a DTC memory write
REOPEN_FIRST_S, REOPEN_MAX_S = 0.1, 2.0


class DiagService:
    """Runs :class:`UdsServer` on ISO-TP on a bus from ``open_bus`` in a daemon thread."""

    def __init__(self, open_bus: Callable[[], can.BusABC], server: UdsServer, link: DiagLink,
                 store: StateStore | None, log: Callable[[str], None]) -> None:
        self._open = open_bus
        self.server = server
        self.link = link
        self.store = store
        self._log = log
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="uds-server", daemon=True)
        self._saved_revision = link.memory.revision
        self._last_flush = 0.0
        self.isotp_errors = 0
        self.bus_losses = 0

    def start(self) -> DiagService:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.flush(force=True)

    def flush(self, force: bool = False) -> None:
        """Write the DTC memory if it changed (and ``FLUSH_S`` passed, unless ``force``)."""
        now = time.monotonic()
        if self.store is None or self.link.memory.revision == self._saved_revision:
            return
        if not force and now - self._last_flush < FLUSH_S:
            return
        with self.link.lock:
            revision = self.link.memory.revision
            data = self.link.memory.to_dict()
        try:
            self.store.save_memory(data)
        except OSError as exc:  # a full disk must not stop the server; retried later
            self._log(f"ecu: cannot save the DTC memory: {exc}")
            self._last_flush = now
            return
        self._saved_revision, self._last_flush = revision, now

    def _run(self) -> None:
        wait = REOPEN_FIRST_S
        while not self._stop.is_set():
            try:
                bus = self._open()
            except Exception as exc:
                self._log(f"ecu: diagnostics cannot open the bus ({exc}); retrying")
                self._stop.wait(wait)
                wait = min(2 * wait, REOPEN_MAX_S)
                continue
            wait = REOPEN_FIRST_S
            try:
                self._serve(bus)
            except Exception as exc:  # the bus failed under us: reopen it
                if self._stop.is_set():
                    break
                self.bus_losses += 1
                self.link.counters["bus_losses"] = self.bus_losses
                self._log(f"ecu: diagnostics bus lost ({type(exc).__name__}: {exc}); reopening")
                self._stop.wait(wait)
            finally:
                with contextlib.suppress(Exception):
                    bus.shutdown()

    def _on_isotp_error(self, error: Exception) -> None:
        self.isotp_errors += 1
        self.link.counters["isotp_errors"] = self.isotp_errors

    def _layer(self, queue: deque[isotp.CanMessage], rxid: int, bus: can.BusABC,
               listen: bool) -> isotp.TransportLayerLogic:
        def tx(msg: isotp.CanMessage) -> None:
            bus.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                                 is_extended_id=False))

        return isotp.TransportLayerLogic(
            rxfn=lambda: queue.popleft() if queue else None, txfn=tx,
            address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=RESPONSE, rxid=rxid),
            error_handler=self._on_isotp_error, params={**ISOTP_PARAMS, "listen_mode": listen})

    def _serve(self, bus: can.BusABC) -> None:
        phys_q: deque[isotp.CanMessage] = deque()
        func_q: deque[isotp.CanMessage] = deque()
        phys = self._layer(phys_q, PHYSICAL_REQUEST, bus, listen=False)
        func = self._layer(func_q, FUNCTIONAL_REQUEST, bus, listen=True)
        idle = isotp.TransportLayerLogic.RxState.IDLE
        while not self._stop.is_set():
            busy = phys.transmitting() or phys.rx_state != idle
            msg = bus.recv(timeout=BUSY_WAIT_S if busy else IDLE_WAIT_S)
            while msg is not None:
                if not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame):
                    frame = isotp.CanMessage(arbitration_id=msg.arbitration_id,
                                             data=bytes(msg.data), extended_id=False)
                    if msg.arbitration_id == PHYSICAL_REQUEST:
                        phys_q.append(frame)
                    elif msg.arbitration_id == FUNCTIONAL_REQUEST:
                        func_q.append(frame)
                msg = bus.recv(timeout=0.0)
            phys.process()
            func.process()
            now = time.monotonic()
            for layer, functional in ((phys, False), (func, True)):
                while (payload := layer.recv()) is not None:
                    response = self.server.handle(bytes(payload), now, functional)
                    if response is not None:
                        phys.send(response)
                        phys.process()
                    self.server.after_response()
            phys.process()
            self.server.tick(now)
            self.flush()
