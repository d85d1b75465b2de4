"""`lcacc panel`: the live panel's web server (tornado), on 127.0.0.1 only, behind a secret.

Served, and nothing else: ``GET /SECRET/`` (the page) and the websocket ``/SECRET/ws``; every
other path is a bare 404 (no static files, no directory, no favicon). As the embedded bus
(docs/security.md), anyone on the machine can reach a loopback port, so:

- the secret path (``secrets.token_urlsafe``, 128 bits or more) is the capability: the URL is
  printed to the user's terminal and written 0600 with ``--url-dir``, never put in argv;
- the websocket is refused (403) unless its ``Origin`` is the panel's own: no other page the
  browser has open can drive the car, even knowing the port;
- at most ``MAX_CLIENTS`` websockets, messages of at most ``MAX_MESSAGE_BYTES``, one message
  in flight per client (a page that stops reading is not buffered for), and each command
  checked as ``lcacc inject`` checks it (the DBC's ranges) before a frame is sent;
- the page carries a Content-Security-Policy: scripts only inline, connections only to itself.

The bus is read by a :class:`~hil.third_node.panel.model.PanelModel` on a python-can
``Notifier``; every ``PUSH_S`` each client gets the samples it has not had yet (numbered),
every ``TABLE_S`` the bus table, and every ``DTC_S`` the DTCs read over UDS on a second
connection to the bus.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import secrets
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import tornado.httpserver
import tornado.ioloop
import tornado.netutil
import tornado.web
import tornado.websocket

from hil.third_node.injector import InjectError, fault_frames, inject_frames
from hil.third_node.panel.model import PanelModel
from hil.third_node.panel.page import render
from lcacc_ecu.core.params import Params
from lcacc_ecu.fsutil import write_private

MAX_CLIENTS = 4
MAX_MESSAGE_BYTES = 4096
PUSH_S, TABLE_S, DTC_S = 0.1, 1.0, 2.0
FINAL_DRAIN_S = 2.0  # at close: the pages get their last samples before the sockets close
DTC_MASK = 0x0D  # ISO 14229 status: testFailed | pending | confirmed (not the history bits)
INJECT_WHATS = ("turn-signal", "set-speed", "time-gap", "style", "acc", "pedal")
URL_FILE = "panel.url"
CSP = ("default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; "
       "style-src 'unsafe-inline'; img-src data:; connect-src 'self'; base-uri 'none'; "
       "form-action 'none'; frame-ancestors 'none'")


class _NotFound(tornado.web.RequestHandler):
    def prepare(self) -> None:
        raise tornado.web.HTTPError(404)


class _Page(tornado.web.RequestHandler):
    def initialize(self, panel: Panel) -> None:
        self.panel = panel

    def get(self, secret: str) -> None:
        if not self.panel.allowed(secret):
            raise tornado.web.HTTPError(404)
        self.set_header("Content-Security-Policy", CSP)
        self.set_header("X-Content-Type-Options", "nosniff")
        self.set_header("Referrer-Policy", "no-referrer")
        self.set_header("Cache-Control", "no-store")
        self.write(self.panel.page)


class _Socket(tornado.websocket.WebSocketHandler):
    def initialize(self, panel: Panel) -> None:
        self.panel = panel
        self.next_seq = 0
        self.ready = False  # the page said from which sample on
        self.table_seen = 0  # the number of the last bus table it was sent
        self._writing: Any = None  # the last write's future: one message in flight at most

    def check_origin(self, origin: str) -> bool:
        return origin == self.panel.origin

    async def get(self, secret: str) -> None:
        if not self.panel.allowed(secret):
            self.set_status(404)
            self.finish()
            return
        if len(self.panel.clients) >= MAX_CLIENTS:
            self.set_status(503)
            self.finish()
            return
        await super().get(secret)

    def open(self, *args: str) -> None:
        self.panel.clients.add(self)

    def on_close(self) -> None:
        self.panel.clients.discard(self)

    def on_message(self, message: str | bytes) -> None:
        reply = self.panel.command(message)
        if isinstance(reply, int):  # {"type": "from", "seq": N}
            self.next_seq, self.ready = reply, True
            return
        self.send(reply)

    @property
    def busy(self) -> bool:
        """A write still in flight: a page that does not read is not sent more (its samples
        wait in the ring and come in one message when it reads again), so no client can make
        the panel buffer without bound."""
        return self._writing is not None and not self._writing.done()

    def send(self, doc: dict[str, Any]) -> None:
        with contextlib.suppress(tornado.websocket.WebSocketClosedError):
            self._writing = self.write_message(json.dumps(doc, allow_nan=False))


class Panel:
    """The panel on ``bus`` (read and written: the controls' HIL_INJECT frames);
    ``open_uds_bus`` opens the second connection its DTC reads go through (None: no DTCs)."""

    def __init__(self, bus: can.BusABC, title: str, params: Params,
                 open_uds_bus: Callable[[], can.BusABC] | None = None,
                 port: int = 0) -> None:
        self.bus = bus
        self.model = PanelModel(params)
        self.secret = secrets.token_urlsafe(24)
        self.page = render(title)
        self.clients: set[_Socket] = set()
        self.port = port
        self.origin = ""
        self._open_uds_bus = open_uds_bus
        self._send_lock = threading.Lock()
        self._notifier: can.Notifier | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._stop: asyncio.Event | None = None
        self._dtc: dict[str, Any] = {"type": "dtc", "dtcs": [], "error": "not read yet"}
        self._table: dict[str, Any] | None = None
        self._table_no = 0
        self._dtc_stop = threading.Event()
        self.injected = 0

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/{self.secret}/"

    def allowed(self, secret: str) -> bool:
        return hmac.compare_digest(secret.encode(), self.secret.encode())

    # -- commands from the page ---------------------------------------------------------
    def command(self, message: str | bytes) -> dict[str, Any] | int:
        """A page's JSON command -> frames on the bus; the reply (or a sample number)."""
        try:
            doc = json.loads(message)
            if not isinstance(doc, dict):
                raise ValueError("a command is a JSON object")
            kind = doc.get("type")
            if kind == "from":
                seq = doc.get("seq")
                if not isinstance(seq, int) or isinstance(seq, bool) or seq < 0:
                    raise ValueError("from: seq must be a sample number >= 0")
                return seq
            if kind == "inject":
                what, value = doc.get("what"), doc.get("value")
                if what not in INJECT_WHATS or not isinstance(value, str):
                    raise ValueError(f"inject: what must be one of {', '.join(INJECT_WHATS)} "
                                     "and value a string")
                frames = inject_frames(what, value)
                text = f"{what} {value}"
            elif kind == "fault":
                duration = doc.get("duration", 0.0)
                if not isinstance(duration, (int, float)) or isinstance(duration, bool):
                    raise ValueError("fault: duration must be a number of seconds")
                frames = fault_frames(str(doc.get("kind", "")), str(doc.get("message", "")),
                                      float(duration))
                text = f"fault {doc.get('kind')} {doc.get('message')} for {duration:g} s"
            else:
                raise ValueError("unknown command type (inject, fault or from)")
        except (ValueError, InjectError) as exc:
            return {"type": "error", "text": str(exc)}
        with self._send_lock:
            for frame in frames:
                self.bus.send(frame)
        self.injected += 1
        return {"type": "ack", "text": f"sent: {text}"}

    # -- pushing ------------------------------------------------------------------------
    def _push(self) -> None:
        """Every PUSH_S: to each client not still writing, the samples it has not had, and the
        bus table and DTCs when they are newer than the ones it has."""
        for client in list(self.clients):
            if not client.ready or client.busy:
                continue
            start, rows = self.model.since(client.next_seq)
            if rows:
                client.next_seq = rows[-1]["seq"] + 1
                client.send({"type": "samples", "from": start, "rows": rows})
            if self._table is not None and client.table_seen < self._table_no:
                client.table_seen = self._table_no
                client.send(self._table)
                client.send(self._dtc)

    def _roll_table(self) -> None:
        """Every TABLE_S: the bus table (rates over the last TABLE_S), once for all clients."""
        if self.clients:
            self._table = {"type": "bus", "rows": self.model.bus_table()}
            self._table_no += 1

    def _read_dtcs(self) -> None:
        """Every DTC_S: the DTCs by status mask over UDS (its own bus connection and thread,
        so a device without UDS costs the page nothing but this line)."""
        from hil.third_node.diag_client import STATUS_NAMES, service_data, uds_client
        from lcacc_ecu.diag.monitor import dtc_text, ecu_dtc_table

        if self._open_uds_bus is None:
            self._dtc = {"type": "dtc", "dtcs": [], "error": "no UDS connection on this bus"}
            return
        try:
            bus = self._open_uds_bus()
        except Exception as exc:  # an adapter that allows one connection only
            self._dtc = {"type": "dtc", "dtcs": [],
                         "error": f"no second connection for UDS: {type(exc).__name__}"}
            return
        names = {d.number: d.name for d in ecu_dtc_table()}
        try:
            with uds_client(bus, 1.0) as client:
                while not self._dtc_stop.is_set():
                    try:
                        found = service_data(client.get_dtc_by_status_mask(DTC_MASK)).dtcs
                        dtcs = [{"code": dtc_text(d.id), "name": names.get(d.id, "unknown"),
                                 "status_bits": [n for bit, n in STATUS_NAMES.items()
                                                 if d.status.get_byte_as_int() & bit]}
                                for d in found]
                        self._dtc = {"type": "dtc", "dtcs": dtcs}
                    except Exception as exc:  # no answer, a negative response
                        self._dtc = {"type": "dtc", "dtcs": [],
                                     "error": f"no UDS answer ({type(exc).__name__})"}
                    self._dtc_stop.wait(DTC_S)
        finally:
            bus.shutdown()

    # -- life -----------------------------------------------------------------------------
    def start(self) -> Panel:
        """Listen on the bus, serve in a thread of its own; returns once the port is bound."""
        self._notifier = can.Notifier(self.bus, [self.model], timeout=0.05)
        self._thread = threading.Thread(target=self._serve, name="panel", daemon=True)
        self._thread.start()
        self._started.wait(10)
        threading.Thread(target=self._read_dtcs, name="panel-dtc", daemon=True).start()
        return self

    def _serve(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        app = tornado.web.Application(
            [(r"/([A-Za-z0-9_-]+)/", _Page, {"panel": self}),
             (r"/([A-Za-z0-9_-]+)/ws", _Socket, {"panel": self})],
            default_handler_class=_NotFound, websocket_max_message_size=MAX_MESSAGE_BYTES,
            compress_response=False, static_path=None)
        server = tornado.httpserver.HTTPServer(app, max_body_size=MAX_MESSAGE_BYTES,
                                               idle_connection_timeout=30)
        sockets = tornado.netutil.bind_sockets(self.port, address="127.0.0.1")
        server.add_sockets(sockets)
        self.port = sockets[0].getsockname()[1]
        self.origin = f"http://127.0.0.1:{self.port}"
        push = tornado.ioloop.PeriodicCallback(self._push, PUSH_S * 1e3)
        table = tornado.ioloop.PeriodicCallback(self._roll_table, TABLE_S * 1e3)
        push.start()
        table.start()
        self._started.set()
        await self._stop.wait()
        push.stop()
        table.stop()
        await self._drain(FINAL_DRAIN_S)  # every page gets what came in since the last push
        for client in list(self.clients):
            client.close()
        server.stop()
        await server.close_all_connections()

    async def _drain(self, max_s: float) -> None:
        """Push until every page has every sample (or ``max_s`` passed)."""
        loop = asyncio.get_running_loop()
        end = loop.time() + max_s
        while loop.time() < end:
            self._push()
            if not any(c.busy or c.next_seq < self.model.seq
                       for c in self.clients if c.ready):
                return
            await asyncio.sleep(0.02)

    def write_url(self, folder: Path) -> Path:
        """``folder/panel.url`` (0600): the page's address, secret included."""
        return write_private(folder / URL_FILE, self.url + "\n")

    def close(self, samples: int | None = None) -> None:
        """Stop serving. ``samples``: the rig's step count, when the run completed: the model
        first reads its own bus connection (which can lag the run's end) until it has made
        that many samples, for at most ``FINAL_DRAIN_S``, so the pages get the whole run."""
        end = time.monotonic() + FINAL_DRAIN_S
        while samples is not None and self.model.seq < samples and time.monotonic() < end:
            time.sleep(0.01)
        self._dtc_stop.set()
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(5)
        if self._notifier is not None:
            self._notifier.stop()
