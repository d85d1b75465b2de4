"""The embedded default bus: a python-can-remote server on loopback, shared by separate processes.

The server bridges websocket clients (``interface="remote"``, ``channel=url``) onto one
in-process python-can ``virtual`` channel; the launcher's own logger joins that channel
directly. Bound to 127.0.0.1 on an ephemeral port: nothing leaves the machine, and two runs
never collide.

Hardened (docs/security.md): anyone on the machine can reach a loopback port, so the server
trusts nobody by default. Compared with python-can-remote's own handler:

- no file serving at all: every request that is not a websocket upgrade on the secret path
  gets a bare 404 (the stock handler serves files relative to its package by path traversal);
- websocket upgrades only on a per-run secret path (``secrets.token_urlsafe``, 128 bits or
  more): the URL is the capability; :meth:`EmbeddedBus.write_url` stores it 0600;
- a request carrying an ``Origin`` header is refused (403): no browser page can join the bus;
- server-side periodic tasks (``periodic_start``) are refused: a client cannot make the
  server flood the bus for it after it has gone;
- every frame a client sends is checked as python-can checks a frame (``Message(check=True)``:
  an 11/29-bit ID, a DLC and length that CAN or CAN FD can carry, flags that go together)
  before it reaches the bus; a frame that fails, or that cannot even be decoded, is dropped,
  counted (``refused_frames``) and answered with an error, and the relay goes on. Before, an
  ID over 32 bits or a DLC above 255 made every other client's relay fail to encode it and
  stop for good: one frame made every node deaf;
- the client's bus configuration is ignored except ``can_filters`` and
  ``receive_own_messages`` (which only shape what that client receives): a client cannot
  reconfigure the server's bus;
- at most ``max_clients`` clients at once (503 beyond);
- bounded resources per connection, so no client can exhaust the launcher's memory or threads
  (issue 25): at most ``MAX_PENDING`` connections still in their HTTP request, each given
  ``HANDSHAKE_TIMEOUT_S`` for the whole request and for its bus request (a slow-loris is cut,
  not served one byte at a time); a websocket message announcing more than
  ``MAX_MESSAGE_BYTES`` is refused from its header, before anything is allocated; a client
  that stops reading is dropped once a send has waited ``SEND_TIMEOUT_S``, so its backlog
  never grows without bound (the kernel's own send buffer is bounded by ``tcp_wmem``; capping
  it lower, at 256 KiB, starved the ECU's relay under a 20k frames/s flood into FAULT).

The python-can ``remote`` interface is unchanged for clients: ``channel`` is the full URL.
"""

from __future__ import annotations

import contextlib
import hmac
import itertools
import json
import logging
import os
import secrets
import socket
import struct
import threading
import time
from pathlib import Path
from types import TracebackType
from typing import Any

import can
import can_remote
from can_remote.server import ClientRequestHandler, RemoteServerProtocol
from can_remote.websocket import WebSocket, WebsocketClosed

from hil.bus.lean_virtual import INTERFACE
from lcacc_ecu.fsutil import write_private

_counter = itertools.count()
log = logging.getLogger(__name__)

TOKEN_BYTES = 24  # 192 bits of secrets.token_urlsafe: a URL nobody guesses
MAX_CLIENTS = 8  # ECU, plant, a monitor, an injector or two, with room; not a flood of sockets
HANDSHAKE_TIMEOUT_S = 5.0  # the HTTP request, and then the bus request, within this each
MAX_PENDING = 16  # connections still in their HTTP request at once (a slow-loris's ceiling)
#: The largest websocket message a client may send: a CAN FD frame as JSON is ~400 bytes and
#: the bus request ~200; the header of a bigger one is refused before any allocation.
MAX_MESSAGE_BYTES = 4096
SEND_TIMEOUT_S = 5.0  # a client that has not taken a frame for this long is dropped
URL_FILE = "bus.url"  # in the run folder, mode 0600
#: What a client may ask of its own server-side bus: its receive filters and own-frame echo.
_CLIENT_CONFIG_ALLOWED = frozenset({"receive_own_messages", "can_filters"})


class _Refused(Exception):
    """A client request the hardened server does not serve."""


#: What decoding or encoding a malformed frame raises (bytearray, struct, python-can's check).
_FRAME_ERRORS = (ValueError, TypeError, OverflowError, struct.error)


def frame_problem(msg: can.Message) -> str | None:
    """Why ``msg`` is no frame a CAN (FD) bus can carry, as python-can's own check words it
    (``Message(check=True)``); None for a good frame."""
    try:
        can.Message(arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                    is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                    dlc=msg.dlc, data=msg.data, is_fd=msg.is_fd,
                    bitrate_switch=msg.bitrate_switch,
                    error_state_indicator=msg.error_state_indicator, check=True)
    except _FRAME_ERRORS as exc:
        return str(exc) or type(exc).__name__
    return None


class _Oversize(WebsocketClosed):
    """A client announced a websocket message larger than ``MAX_MESSAGE_BYTES``."""


class _BoundedWebSocket(WebSocket):
    """python-can-remote's websocket with a size limit read from each frame's header (the
    stock one allocated whatever length a header announced: four 256 MiB headers, +1 GB)."""

    def read_frame(self) -> tuple[int, bytearray]:
        b1, b2 = self._read_exactly(2)
        length = b2 & 0x7F
        if length == 126:
            (length,) = struct.unpack(">H", self._read_exactly(2))
        elif length == 127:
            (length,) = struct.unpack(">Q", self._read_exactly(8))
        if length > MAX_MESSAGE_BYTES:
            raise _Oversize(1009, f"message of {length} bytes (at most {MAX_MESSAGE_BYTES})")
        mask = self._read_exactly(4) if b2 & 0x80 else None
        data = self._read_exactly(length)
        if mask is not None:
            for i, b in enumerate(data):
                data[i] = b ^ mask[i % 4]
        return b1 & 0xF, data


class _GuardedProtocol(RemoteServerProtocol):
    """The server side of one client: frames only; periodic tasks are refused."""

    server_stats: dict[str, int]  # set per server (a subclass each), see _HardenedServer
    running: bool  # the base protocol's: False ends both directions

    def _refuse_frame(self, problem: str) -> None:
        self.server_stats["refused_frames"] += 1
        log.warning("bus client frame refused: %s", problem)
        self.send("error", f"frame refused by the lcacc bus: {problem}")

    def recv(self, timeout: float | None = None) -> Any:
        """The client's next event; a frame the base protocol cannot even decode (a short
        binary frame, data bytes over 255) is refused here instead of ending the session."""
        try:
            return super().recv(timeout)
        except _FRAME_ERRORS as exc:
            self._refuse_frame(f"undecodable ({type(exc).__name__}: {exc})")
            return None

    def _receive_from_client(self) -> None:
        while self.running:
            try:
                event = self.recv()
            except _Oversize as exc:
                self.server_stats["refused_oversize"] += 1
                log.warning("bus client dropped: %s", exc.reason)
                break
            except WebsocketClosed:
                break
            except OSError:  # a frame begun and not finished within SEND_TIMEOUT_S, or reset
                self.server_stats["timed_out"] += 1
                log.warning("bus client dropped: a message stalled half-sent")
                break
            if event is None:
                continue
            if isinstance(event, can.Message):
                problem = frame_problem(event)
                if problem is None:
                    self.bus.send(event)
                else:
                    self._refuse_frame(problem)
                continue
            kind = event.get("type") if isinstance(event, dict) else None
            self.server_stats["refused_events"] += 1
            log.warning("bus client event %r refused (only frames are served)", kind)
            self.send("error", f"{kind!r} refused by the lcacc bus: send frames only")

    def _send_to_client(self) -> None:
        """The relay to this client: a frame it cannot encode is dropped and counted
        (``unsendable_frames``), never the end of the relay (the base class's thread died on
        it and left its client deaf); a client that went away ends it without a traceback."""
        while self.running:
            try:
                msg = self.bus.recv(0.5)
            except Exception as exc:
                log.debug("bus relay receive failed", exc_info=True)
                self.send_error(exc)
                continue
            if msg is None:
                continue
            try:
                self.send_msg(msg)
            except _FRAME_ERRORS:
                self.server_stats["unsendable_frames"] += 1
                log.warning("bus relay dropped a frame it cannot encode: %r", msg)
            except (TimeoutError, BlockingIOError):  # it stopped reading: drop it and its backlog
                self.server_stats["dropped_slow"] += 1
                log.warning("bus client dropped: it took no frame for %.0f s", SEND_TIMEOUT_S)
                self.running = False
            except (OSError, WebsocketClosed):  # the client went away: its relay ends quietly
                log.debug("bus client gone while relaying", exc_info=True)
                self.running = False
        self.bus.shutdown()
        _hang_up(self._ws.socket)  # wakes the receive side, which waits on the socket


def _kernel_timeouts(sock: socket.socket, seconds: float) -> None:
    """Blocking reads and writes of ``sock`` give up after ``seconds`` (EAGAIN)."""
    tv = struct.pack("ll", int(seconds), int((seconds % 1) * 1e6))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, tv)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, tv)


def _hang_up(sock: Any) -> None:
    """End both directions of a connection (a thread waiting on it sees end of file)."""
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)


class _HardenedHandler(ClientRequestHandler):
    """python-can-remote's handler reduced to a websocket on one secret path."""

    server: _HardenedServer
    timeout = HANDSHAKE_TIMEOUT_S  # a silent connection does not hold a thread for ever


    def _deny(self, code: int) -> None:
        self.server.stats["refused_http"] += 1
        self.send_response(code)
        self.send_header("Content-Length", "0")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True

    def do_GET(self) -> None:
        if self.headers.get("Origin") is not None:
            return self._deny(403)
        if self.headers.get("Upgrade", "").lower() != "websocket" or not hmac.compare_digest(
            self.path.encode(), self.server.secret_path.encode()
        ):
            return self._deny(404)
        if self.headers.get("Sec-WebSocket-Key") is None:
            return self._deny(400)
        if not self.server.admit():
            return self._deny(503)
        self.server.promoted(self.request)  # out of the handshake: its deadline no longer applies
        # the websocket waits with select; the kernel's timeouts bound one message's reading
        # once it has begun and each send (a client that stopped reading), never the waiting.
        # Kernel-side (SO_RCVTIMEO/SO_SNDTIMEO on a blocking socket), not Python's settimeout,
        # which polls before every recv and send: under a 20k frames/s flood that overhead
        # starved the ECU's relay into FAULT.
        self.request.settimeout(None)
        _kernel_timeouts(self.request, SEND_TIMEOUT_S)
        try:
            self.start_websocket()
        finally:
            self.server.leave()

    def do_POST(self) -> None:
        self._deny(404)

    do_PUT = do_DELETE = do_HEAD = do_OPTIONS = do_PATCH = do_CONNECT = do_TRACE = do_POST

    def send_trace_webpage(self) -> None:  # never serve files, whatever a caller does
        self._deny(404)

    def start_websocket(self) -> None:
        from can_remote.websocket import get_accept_key

        self.send_response(101)
        self.send_header("Upgrade", "WebSocket")
        self.send_header("Connection", "Upgrade")
        self.send_header("Sec-WebSocket-Accept", get_accept_key(self.headers["Sec-WebSocket-Key"]))
        offered = [p.strip() for p in self.headers.get("Sec-WebSocket-Protocol",
                                                       "can.json.v1").split(",")]
        chosen = "can.binary+json.v1" if "can.binary+json.v1" in offered else "can.json.v1"
        self.send_header("Sec-WebSocket-Protocol", chosen)
        self.end_headers()
        websocket = _BoundedWebSocket(None, chosen, sock=self.request)
        protocol = _make_protocol(self.server, websocket)
        if protocol is None:
            return
        self.server.clients.append(protocol)
        try:
            protocol.run()
        finally:
            self.server.clients.remove(protocol)


def _make_protocol(server: _HardenedServer, websocket: Any) -> _GuardedProtocol | None:
    """The protocol with the server's own bus config; the client may only ask for its own
    frames back. None (connection closed) when the client's first event is no bus request."""
    original, original_wait = websocket.read, websocket.wait

    def wait_first(timeout: float | None = None) -> bool:  # the bus request comes in time
        websocket.wait = original_wait
        return bool(original_wait(HANDSHAKE_TIMEOUT_S if timeout is None else timeout))

    def read_first() -> Any:  # filter the bus_request's config before the protocol sees it
        websocket.read = original
        data = original()
        try:
            event = json.loads(data)
            cfg = event["payload"]["config"]
            event["payload"]["config"] = {k: v for k, v in cfg.items()
                                          if k in _CLIENT_CONFIG_ALLOWED}
            return json.dumps(event)
        except Exception:
            return data

    websocket.read, websocket.wait = read_first, wait_first
    try:
        return server.protocol_class(server.config, websocket)
    except _Oversize:
        server.stats["refused_oversize"] += 1
        log.warning("bus client dropped: an oversized bus request")
    except Exception:
        server.stats["refused_handshake"] += 1
        log.debug("bus client sent no valid bus request in time", exc_info=True)
    _hang_up(websocket.socket)
    return None


class _HardenedServer(can_remote.RemoteServer):
    """The remote server with the hardened handler, a secret path and a client cap; minus
    socketserver's traceback on stderr when a node disconnects abruptly."""

    def __init__(self, host: str, port: int, *, secret_path: str, max_clients: int,
                 **config: Any) -> None:
        self.secret_path = secret_path
        self.max_clients = max_clients
        self._admitted = 0
        self._lock = threading.Lock()
        self.stats = {"refused_http": 0, "refused_events": 0, "refused_full": 0,
                      "refused_frames": 0, "unsendable_frames": 0, "clients": 0,
                      "refused_pending": 0, "refused_handshake": 0, "refused_oversize": 0,
                      "timed_out": 0, "dropped_slow": 0}
        self._pending: dict[Any, float] = {}  # socket -> deadline of its HTTP request
        self.protocol_class = type("_Protocol", (_GuardedProtocol,), {"server_stats": self.stats})
        super().__init__(host, port, **config)
        self.RequestHandlerClass = _HardenedHandler

    def process_request(self, request: Any, client_address: Any) -> None:
        """A new connection: refused at once beyond ``MAX_PENDING`` still in their request,
        else served in a thread with a deadline for the whole request (:meth:`reap`)."""
        with self._lock:
            self._reap_locked()
            full = len(self._pending) >= MAX_PENDING
            if full:
                self.stats["refused_pending"] += 1
            else:
                self._pending[request] = time.monotonic() + HANDSHAKE_TIMEOUT_S
        if full:
            self.shutdown_request(request)
            return
        super().process_request(request, client_address)

    def promoted(self, request: Any) -> None:
        with self._lock:
            self._pending.pop(request, None)

    def shutdown_request(self, request: Any) -> None:
        self.promoted(request)
        super().shutdown_request(request)

    def service_actions(self) -> None:  # serve_forever calls it every poll interval
        with self._lock:
            self._reap_locked()

    def _reap_locked(self) -> None:
        """Hang up on connections whose HTTP request is past its deadline: a per-read timeout
        alone lets a slow-loris hold a thread with one byte every few seconds."""
        now = time.monotonic()
        for sock, deadline in list(self._pending.items()):
            if now > deadline:
                del self._pending[sock]
                self.stats["timed_out"] += 1
                _hang_up(sock)

    def admit(self) -> bool:
        with self._lock:
            if self._admitted >= self.max_clients:
                self.stats["refused_full"] += 1
                return False
            self._admitted += 1
            self.stats["clients"] += 1
            return True

    def leave(self) -> None:
        with self._lock:
            self._admitted -= 1

    def handle_error(self, request: object, client_address: object) -> None:
        log.debug("bus client %s went away", client_address, exc_info=True)


class EmbeddedBus:
    """Context manager running the bus server in a daemon thread.

    ``url`` is what nodes pass as ``--channel`` with ``--interface remote``; it contains the
    run's secret and is the only way onto the bus. :meth:`local_bus` gives an in-process bus
    on the same channel (for logging).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0,
                 max_clients: int = MAX_CLIENTS) -> None:
        if host not in ("127.0.0.1", "::1", "localhost"):
            raise ValueError("the embedded bus listens on loopback only")
        self.channel = f"lcacc-{os.getpid()}-{next(_counter)}"
        self._token = secrets.token_urlsafe(TOKEN_BYTES)
        self._server = _HardenedServer(host, port, secret_path=f"/{self._token}",
                                       max_clients=max_clients, channel=self.channel,
                                       interface=INTERFACE)
        self.host = host
        self.port: int = self._server.server_port
        self._thread = threading.Thread(  # short poll: close() returns in ~50 ms, not 0.5 s
            target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
            name="lcacc-bus-server", daemon=True,
        )

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}/{self._token}"

    @property
    def stats(self) -> dict[str, int]:
        """Requests refused (HTTP, events, full) and clients admitted so far."""
        return dict(self._server.stats)

    def write_url(self, folder: Path) -> Path:
        """Write the URL to ``folder/bus.url``, readable by the owner only (0600)."""
        return write_private(folder / URL_FILE, self.url + "\n")

    def local_bus(self, **kwargs: object) -> can.BusABC:
        """A bus object in this process on the server's virtual channel."""
        return can.Bus(interface=INTERFACE, channel=self.channel, **kwargs)  # type: ignore[arg-type]

    def start(self) -> EmbeddedBus:
        self._thread.start()
        return self

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=2)

    def __enter__(self) -> EmbeddedBus:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
