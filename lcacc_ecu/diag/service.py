"""The UDS server on the node's own bus, stepped in the control loop's slack, and its writer.

Why not a thread with its own bus connection (the first design, measured in
docs/diagnostics.md): a second Python thread in the ECU process shares the GIL with the control
loop, and on a loaded machine the OS preempts whichever thread holds it, so a 100 Hz tester
tripled the cycle's compute-time p99. Instead :class:`DiagTap` wraps the node's bus: its
``recv`` (where the clock waits for the next deadline or sync frame) takes the frames on
0x7E0/0x7DF itself, feeds them to can-isotp's ``TransportLayerLogic`` (stepped here, without
threads of its own), answers with :class:`~lcacc_ecu.diag.server.UdsServer` and goes back to
waiting; every other frame goes to the clock as before. A request is handled between two cycles,
never inside one; the node's supervision never sees a diagnostic frame (no "unknown" counts).
The tap changes nothing while no tester talks: the same frames reach the clock in the same
order, so lock-step runs stay bit-identical. Diagnostic frames beyond a budget
(:class:`FrameBudget`) are dropped unserved, so a flood cannot starve the loop.

Physical requests arrive on 0x7E0 (responses and flow control on 0x7E8); functional requests on
0x7DF (listen-only layer: single frames; answers go out physically).

:class:`DiagWriter` is a small thread for what must not run in the loop: writing the DTC memory
(within ``FLUSH_S`` of a change, fsync included) and building a calibrated controller after a
WriteDataByIdentifier was answered. It wakes only when there is such work.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import can
import isotp

from lcacc_ecu.diag.addressing import FUNCTIONAL_REQUEST, ISOTP_PARAMS, PHYSICAL_REQUEST, RESPONSE
from lcacc_ecu.diag.link import DiagLink
from lcacc_ecu.diag.server import UdsServer
from lcacc_ecu.diag.store import StateStore

BUSY_WAIT_S = 0.001  # receive timeout while a multi-frame response is being sent
FLUSH_S = 0.2  # at most this often a DTC memory write
ISOTP_LOGGER = "lcacc.isotp"  # can-isotp logs every protocol error as a warning here
LOG_BURST = 5  # ... of which this many per LOG_PERIOD_S reach the log (all are counted)
LOG_PERIOD_S = 60.0
#: Diagnostic frames served per second, and the burst above it. A tester's request is one
#: frame (plus a flow control per block of a long answer): a 100 Hz poller uses ~100/s. A
#: flood beyond is dropped and counted (``uds_dropped``) before it costs can-isotp or the
#: server anything: 1000 requests/s plus malformed frames starved the inputs into FAULT
#: once in 7 runs (issue 25).
FRAME_RATE_PER_S = 200.0
FRAME_BURST = 50


class RateLimit(logging.Filter):
    """Lets ``burst`` records through per ``period_s`` and drops the rest; the next record let
    through says how many were dropped. A tester's malformed ISO-TP frames grew ecu.log by
    ~33 KB/s without bound (issue 25); the errors stay counted in ``isotp_errors``."""

    def __init__(self, burst: int = LOG_BURST, period_s: float = LOG_PERIOD_S,
                 now: Callable[[], float] = time.monotonic) -> None:
        super().__init__()
        self.burst, self.period_s, self._now = burst, period_s, now
        self._window_end = -float("inf")
        self._passed = 0
        self.dropped = 0  # since the last record let through

    def filter(self, record: logging.LogRecord) -> bool:
        t = self._now()
        if t >= self._window_end:
            self._window_end, self._passed = t + self.period_s, 0
        if self._passed >= self.burst:
            self.dropped += 1
            return False
        self._passed += 1
        if self.dropped:
            record.msg, record.args = f"{record.getMessage()} ({self.dropped} more dropped)", ()
            self.dropped = 0
        return True


_isotp_log = logging.getLogger(ISOTP_LOGGER)
if not any(isinstance(f, RateLimit) for f in _isotp_log.filters):
    _isotp_log.addFilter(RateLimit())


class FrameBudget:
    """Token bucket: ``rate`` frames a second, ``burst`` at once."""

    def __init__(self, rate: float = FRAME_RATE_PER_S, burst: int = FRAME_BURST,
                 now: Callable[[], float] = time.monotonic) -> None:
        self.rate, self.burst, self._now = rate, float(burst), now
        self._tokens, self._t = float(burst), now()

    def take(self) -> bool:
        t = self._now()
        self._tokens = min(self.burst, self._tokens + (t - self._t) * self.rate)
        self._t = t
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True


class DiagTap:
    """The node's bus (``recv``/``send``/``shutdown``) with the UDS server inside ``recv``."""

    def __init__(self, inner: Any, server: UdsServer, writer: DiagWriter | None = None,
                 budget: FrameBudget | None = None) -> None:
        self.inner = inner
        self.budget = budget or FrameBudget()
        self.dropped = 0  # diagnostic frames beyond the budget, never served
        self.server = server
        self.writer = writer
        self._phys_q: deque[isotp.CanMessage] = deque()
        self._func_q: deque[isotp.CanMessage] = deque()
        self._phys = self._layer(self._phys_q, PHYSICAL_REQUEST, listen=False)
        self._func = self._layer(self._func_q, FUNCTIONAL_REQUEST, listen=True)
        self.isotp_errors = 0
        self.frames = 0
        #: time spent serving each diagnostic frame (us): the most a cycle can start late
        self.serve_us: deque[float] = deque(maxlen=72_000)

    def _layer(self, queue: deque[isotp.CanMessage], rxid: int,
               listen: bool) -> isotp.TransportLayerLogic:
        def tx(msg: isotp.CanMessage) -> None:
            self.inner.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                                        is_extended_id=False))

        return isotp.TransportLayerLogic(
            # a zero-argument rxfn is isotp's non-blocking kind (it inspects the signature);
            # its annotation only knows the blocking one
            rxfn=lambda: queue.popleft() if queue else None,  # type: ignore[arg-type,misc]
            txfn=tx,
            address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=RESPONSE, rxid=rxid),
            error_handler=self._on_error,
            params={**ISOTP_PARAMS, "listen_mode": listen, "logger_name": ISOTP_LOGGER})

    def _on_error(self, error: Exception) -> None:
        self.isotp_errors += 1
        self.server.link.counters["isotp_errors"] = self.isotp_errors

    # -- the bus interface the clock uses ------------------------------------------------------

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next non-diagnostic frame within ``timeout``; diagnostic ones are served."""
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if end is None else max(0.0, end - time.monotonic())
            if self._phys.transmitting():
                left = BUSY_WAIT_S if left is None else min(left, BUSY_WAIT_S)
            msg = self.inner.recv(timeout=left)
            if msg is not None:
                arb = msg.arbitration_id
                if msg.is_extended_id or arb not in (PHYSICAL_REQUEST, FUNCTIONAL_REQUEST):
                    return msg
                if self.budget.take():
                    self._serve(arb, msg)
                else:  # dropped before it costs anything; the deadline below still holds
                    self.dropped += 1
                    self.server.link.counters["uds_dropped"] = self.dropped
            else:
                self._step()
            if end is not None and time.monotonic() >= end:
                return None

    def send(self, msg: can.Message) -> None:
        self.inner.send(msg)

    def _serve(self, arb: int, msg: can.Message) -> None:
        self.frames += 1
        frame = isotp.CanMessage(arbitration_id=arb, data=bytes(msg.data), extended_id=False)
        (self._phys_q if arb == PHYSICAL_REQUEST else self._func_q).append(frame)
        started = time.perf_counter_ns()
        self._step()
        self.serve_us.append((time.perf_counter_ns() - started) / 1e3)

    def shutdown(self) -> None:
        self.inner.shutdown()

    # -- serving -------------------------------------------------------------------------------

    def _step(self) -> None:
        phys, func = self._phys, self._func
        phys.process()
        func.process()
        now = time.monotonic()
        for layer, functional in ((phys, False), (func, True)):
            while (payload := layer.recv()) is not None:
                response = self.server.handle(bytes(payload), now, functional)
                if response is not None:
                    phys.send(response)
                    phys.process()
                if self.writer is not None and self.server.has_pending_work():
                    self.writer.wake()
        self.server.tick(now)


class DiagWriter:
    """A thread that persists the DTC memory and does the server's after-response work."""

    def __init__(self, link: DiagLink, server: UdsServer, store: StateStore | None,
                 log: Callable[[str], None]) -> None:
        self.link = link
        self.server = server
        self.store = store
        self._log = log
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._saved_revision = link.memory.revision
        self._last_flush = 0.0
        self._thread = threading.Thread(target=self._run, name="diag-writer", daemon=True)

    def start(self) -> DiagWriter:
        self._thread.start()
        return self

    def wake(self) -> None:
        self._wake.set()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(10)
        self.flush(force=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(FLUSH_S)
            self._wake.clear()
            try:
                self.server.after_response()
            except Exception as exc:  # a failed build keeps the running controller
                self._log(f"ecu: calibration not applied: {type(exc).__name__}: {exc}")
            self.flush()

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
        except OSError as exc:  # a full disk must not stop the ECU; retried on the next change
            self._log(f"ecu: cannot save the DTC memory: {exc}")
            self._last_flush = now
            return
        self._saved_revision, self._last_flush = revision, now
