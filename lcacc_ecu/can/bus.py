"""Opening a python-can bus from command-line options and python-can's own configuration.

:func:`open_bus` merges, in python-can's order of precedence, the explicit :class:`BusOptions`
(``--interface/--channel/--bitrate``), ``can.rc``, the ``CAN_INTERFACE`` / ``CAN_CHANNEL`` /
``CAN_BITRATE`` environment variables and python-can's config files (``opts.config`` if given,
else ``~/.canrc`` etc.), all through ``can.util.load_config``, so the ECU behaves like any
python-can program. The node's receive filters (``can_filters``: kernel filters on SocketCAN,
server-side filters on ``remote``, software filters on ``virtual``) pass exactly the IDs it
consumes (:func:`filters_for`).

Bad options raise :class:`BusError` (a ValueError) naming what is missing or wrong. Failures
to reach the bus itself (``ConnectionRefusedError`` of a remote server that is not up yet,
``can.CanInitializationError`` of a missing device) propagate unchanged, so a launcher can retry.

The ``remote`` interface (python-can-remote) works as any other: ``BusOptions("remote",
"ws://127.0.0.1:PORT/", None)``; the filters travel with the bus request to the server.
"""

from __future__ import annotations

import re
import socket
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:  # python-can and cantools load when a bus is opened, not with the CLI
    import can
    from cantools.database.can import Database

    from lcacc_ecu.can.secoc import SecOc

#: Interfaces that cannot guess a channel; a missing one is reported before python-can fails.
NEEDS_CHANNEL: frozenset[str] = frozenset({"remote", "socketcan", "udp_multicast"})

#: A filter no frame of the 11-bit contract matches (extended ID 0): "consume nothing".
_NOTHING = {"can_id": 0, "can_mask": 0x1FFFFFFF, "extended": True}


_URL_SECRET = re.compile(r"(wss?://[^/\s]+/)[^\s,;'\")]+")


def redact(text: str) -> str:
    """``text`` with the path of every websocket URL in it replaced by ``<secret>``: the
    embedded bus's path is its capability, and logs, banners and error messages are read by
    more eyes than the owner's (docs/security.md)."""
    return _URL_SECRET.sub(r"\1<secret>", text)


class FrameBus(Protocol):
    """What the nodes use of a bus: a python-can bus, or a wrapper of one (SecOC, the UDS tap,
    the in-process port)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None: ...

    def recv(self, timeout: float | None = None) -> can.Message | None: ...

    def shutdown(self) -> None: ...


class BusError(ValueError):
    """Bus options are missing or wrong; the message says which and how to fix it."""


@dataclass(frozen=True, slots=True)
class BusOptions:
    """What the user asked for; None = let python-can's configuration decide."""

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    config: str | None = None  # path of a python-can config file


def filters_for(names: Iterable[str], db: Database | None = None) -> list[dict[str, Any]]:
    """Exact-match 11-bit ``can_filters`` for the named messages (an empty list of names gives
    a filter that matches no frame of the contract, not python-can's "everything")."""
    from lcacc_ecu.can.dbc import load_database

    db = db or load_database()
    filters: list[dict[str, Any]] = []
    for name in names:
        try:
            frame_id = db.get_message_by_name(name).frame_id
        except KeyError:
            raise BusError(f"cannot filter for unknown message {name!r}") from None
        filters.append({"can_id": frame_id, "can_mask": 0x7FF, "extended": False})
    return filters or [dict(_NOTHING)]


def _configured_interface(opts: BusOptions) -> Any:
    """The interface python-can would see, for error messages only."""
    import can

    if opts.interface is not None:
        return opts.interface
    for source in (can.rc, can.util.load_environment_config(), can.util.load_file_config(
            opts.config)):
        if source.get("interface") or source.get("bustype"):
            return source.get("interface") or source.get("bustype")
    return None


def resolve_config(opts: BusOptions) -> dict[str, Any]:
    """The merged python-can configuration the bus would be opened with."""
    import can

    if opts.config is not None and not Path(opts.config).is_file():
        raise BusError(f"python-can config file {opts.config!r} does not exist")
    given: dict[str, Any] = {}
    if opts.interface is not None:
        given["interface"] = opts.interface
    if opts.channel is not None:
        given["channel"] = opts.channel
    if opts.bitrate is not None:
        if isinstance(opts.bitrate, bool) or not isinstance(opts.bitrate, int) \
                or opts.bitrate <= 0:
            raise BusError(f"bitrate must be a positive integer in bit/s (got {opts.bitrate!r})")
        given["bitrate"] = opts.bitrate
    try:
        cfg = dict(can.util.load_config(path=opts.config, config=given))
    except can.CanInterfaceNotImplementedError:
        iface = _configured_interface(opts)
        if iface is None:
            raise BusError(
                "no CAN interface given: pass --interface, set CAN_INTERFACE or write a "
                "python-can config file") from None
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise BusError(f"unknown CAN interface {iface!r} (python-can knows: {known})") from None
    except (TypeError, ValueError) as exc:
        raise BusError(f"invalid python-can configuration: {exc}") from exc
    if cfg.get("channel") is None and cfg["interface"] in NEEDS_CHANNEL:
        hint = " (ws://127.0.0.1:PORT/)" if cfg["interface"] == "remote" else ""
        raise BusError(f"interface {cfg['interface']!r} needs a channel{hint}: pass --channel "
                       "or set CAN_CHANNEL")
    bitrate = cfg.get("bitrate")
    if bitrate is not None and (not isinstance(bitrate, int) or bitrate <= 0):
        raise BusError(f"bitrate must be a positive integer in bit/s (got {bitrate!r})")
    return cfg


def open_bus(
    opts: BusOptions,
    consumed: Iterable[str] | None = None,
    receive_own_messages: bool = False,
    ids: Iterable[int] | None = None,
    secoc: SecOc | None = None,
    fd: bool = False,
) -> can.BusABC:
    """Open the bus; with ``consumed`` (message names) or ``ids`` (11-bit IDs outside the DBC,
    e.g. diagnostics), receive only those frames (neither: everything). With ``secoc`` the
    contract's frames are signed and verified (:class:`lcacc_ecu.can.secoc.SecuredBus`, CAN FD:
    a SocketCAN socket is opened with ``fd=True``, as with ``fd`` alone: a raw reader of a
    secured bus, the run's log)."""
    import can

    cfg = resolve_config(opts)
    if (secoc is not None or fd) and cfg["interface"] == "socketcan":
        cfg["fd"] = True
    id_filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids or ()]
    if consumed is not None:
        cfg["can_filters"] = filters_for(consumed) + id_filters
    elif ids is not None:
        cfg["can_filters"] = id_filters
    cfg["receive_own_messages"] = receive_own_messages
    try:
        bus = can.Bus(ignore_config=True, **cfg)
    except can.CanInterfaceNotImplementedError as exc:
        raise BusError(f"CAN interface {cfg['interface']!r} is not usable here: {exc}") from exc
    except TypeError as exc:
        raise BusError(f"interface {cfg['interface']!r} rejected the options: {exc}") from exc
    _enlarge_socket_buffer(bus)
    if secoc is not None:
        from lcacc_ecu.can.secoc import SecuredBus

        return SecuredBus(bus, secoc)  # type: ignore[return-value]  # a BusABC's send/recv
    return bus


#: Receive queue for SocketCAN sockets. The kernel default (~200 KB, about 250 frames once
#: its per-frame overhead is counted) overflows when a busy node reads a lock-step burst late;
#: a lost frame would make the run differ from the same run on another bus.
SOCKET_RCVBUF_BYTES = 4 << 20


def _enlarge_socket_buffer(bus: can.BusABC) -> None:
    """Give a SocketCAN socket a deep receive queue (forced as root, else up to rmem_max)."""
    sock = getattr(bus, "socket", None)
    if not isinstance(sock, socket.socket):
        return
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, SOCKET_RCVBUF_BYTES)
            return
        except OSError:
            continue
