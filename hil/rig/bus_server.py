"""The embedded default bus: a python-can-remote server on loopback, shared by separate processes.

The server bridges websocket clients (``interface="remote"``, ``channel=url``) onto one
in-process python-can ``virtual`` channel; the launcher's own logger joins that channel
directly. Bound to 127.0.0.1 on an ephemeral port: nothing leaves the machine, and two runs
never collide.
"""

from __future__ import annotations

import itertools
import logging
import os
import threading
from types import TracebackType

import can
import can_remote

_counter = itertools.count()
log = logging.getLogger(__name__)


class _QuietServer(can_remote.RemoteServer):
    """The remote server, minus socketserver's traceback on stderr when a node disconnects
    abruptly (a node killed or stopped mid-frame is expected here; the launcher reports it)."""

    def handle_error(self, request: object, client_address: object) -> None:
        log.debug("bus client %s went away", client_address, exc_info=True)


class EmbeddedBus:
    """Context manager running the bus server in a daemon thread.

    ``url`` is what nodes pass as ``--channel`` with ``--interface remote``;
    :meth:`local_bus` gives an in-process bus on the same channel (for logging).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.channel = f"lcacc-{os.getpid()}-{next(_counter)}"
        self._server = _QuietServer(host, port, channel=self.channel, interface="virtual")
        self.host = host
        self.port: int = self._server.server_port
        self._thread = threading.Thread(  # short poll: close() returns in ~50 ms, not 0.5 s
            target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
            name="lcacc-bus-server", daemon=True,
        )

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}/"

    def local_bus(self, **kwargs: object) -> can.BusABC:
        """A bus object in this process on the server's virtual channel."""
        return can.Bus(interface="virtual", channel=self.channel, **kwargs)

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
