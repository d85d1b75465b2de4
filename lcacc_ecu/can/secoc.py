"""Authenticated frames (AUTOSAR SecOC style) on CAN FD: an option of the contract.

The classic contract (8-byte frames, E2E profile 2 CRC and alive counter) detects corruption,
loss, repetition and a second sender of the same message. It cannot detect a *consistent*
forgery: an attacker who silences the real sender (unplugs a radar, holds its transceiver) and
sends well-formed frames of a fake world with the right CRC and counters, since the CRC's
algorithm and data IDs are public (docs/can.md). With a key, every E2E-protected message travels
instead as a 16-byte CAN FD frame, the Secured I-PDU layout of ``cantools.autosar.secoc``:

====== ===================================================================================
bytes  content
====== ===================================================================================
0-7    the classic payload, unchanged (E2E CRC and alive counter included)
8-11   freshness value: the sender's count of frames of this message, 32 bits, big-endian
12-15  authenticator: the first 32 bits of AES-128-CMAC(key, data ID (16 bit) | payload |
       freshness), data ID = the message's ``E2EDataID``
====== ===================================================================================

A receiver accepts a frame only when its MAC is right (kind ``auth``: a forged, corrupted or
unauthenticated frame, a classic frame of a secured message included) and its freshness value is
greater than the last one accepted for that message (kind ``freshness``: a replay, even of a
recorded authentic frame). A rejected frame is dropped and counted; the receive supervision never
sees it, so a forgery with the real sender silent ends as what it is to the ECU, the loss of that
input (timeout), with its own reactions (docs/security.md). Frames of other IDs (UDS, anything
outside the DBC) pass through untouched.

Choices where AUTOSAR leaves them to the manufacturer:

- **Freshness**: a per-message counter sent in full (32 bits last 6.8 years at 20 Hz), no
  truncation and no synchronisation message. It starts at 1 in each sending process and the
  receiver's last value lives as long as its process, so it survives an ECU reset over UDS.
  A sender process restarted within a run starts again at 1 and is refused as a replay until
  the run's key is renewed: keys are per run.
- **Keys**: one AES-128 key per run (``lcacc run --secoc`` writes it to the run folder's
  ``secoc.key``, 0600, and gives it to the nodes in :data:`KEY_ENV`). Every node of the rig holds
  it, so a node could forge another's frames; per-sender keys would need a key server, which the
  rig does not have.
- **MAC length**: 32 bits, the SecOC profiles' range (24-32 bits). A forger guesses one frame in
  2^32, and every wrong guess is counted.

Cost: ~4 us to sign or verify a frame (``python tools/bench_encode.py``, docs/security.md).
"""

from __future__ import annotations

import hmac
import struct
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import can
from cantools.database.can import Database, Message
from cantools.database.can.formats.arxml import AutosarSecOCProperties

from lcacc_ecu.can import e2e

KEY_ENV = "LCACC_SECOC_KEY"  # the run's key, hex, in the nodes' environment
KEY_FILE = "secoc.key"  # ... and in the run folder (0600) for the tools that join the run
KEY_BYTES = 16  # AES-128
FRESHNESS_BITS = 32
MAC_BITS = 32
AUTH_ALGORITHM = "AES-128-CMAC"
FRESHNESS_ALGORITHM = "per-message frame counter, sent in full"
KINDS = ("auth", "freshness")
_FRESHNESS_MAX = (1 << FRESHNESS_BITS) - 1
_TRAILER = (FRESHNESS_BITS + MAC_BITS) // 8  # bytes after the payload: freshness, MAC


def secured_length(message: Message) -> int:
    """Bytes of the secured frame of ``message``: payload, freshness value, MAC (16)."""
    return message.length + _TRAILER


def attach_secoc(db: Database) -> None:
    """Give every E2E-protected message cantools' SecOC properties (the layout above)."""
    for message in db.messages:
        data_id = e2e.data_id(message)
        if data_id is None:
            continue
        assert message.autosar is not None
        message.autosar._secoc = AutosarSecOCProperties(  # cantools sets it only from ARXML
            auth_algorithm_name=AUTH_ALGORITHM,
            freshness_algorithm_name=FRESHNESS_ALGORITHM,
            payload_length=message.length,
            data_id=data_id,
            auth_tx_bit_length=MAC_BITS,
            freshness_bit_length=FRESHNESS_BITS,
            freshness_tx_bit_length=FRESHNESS_BITS,
        )


def parse_key(text: str, where: str) -> bytes:
    """The key written as 32 hex digits (``where`` names its source in the error)."""
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        raise ValueError(f"{where}: the SecOC key must be hex digits") from None
    if len(key) != KEY_BYTES:
        raise ValueError(f"{where}: the SecOC key must be {KEY_BYTES} bytes "
                         f"({2 * KEY_BYTES} hex digits), got {len(key)}")
    return key


def key_from_env(environ: Mapping[str, str]) -> bytes | None:
    """The key in :data:`KEY_ENV` (None when unset or empty; ValueError when malformed)."""
    text = environ.get(KEY_ENV, "")
    return parse_key(text, KEY_ENV) if text.strip() else None


@dataclass(slots=True)
class _Secured:
    message: Message
    name: str
    length: int  # the classic payload's
    prefix: bytes  # the data ID, as the MAC input begins
    sent: int = 0  # freshness value of the last frame sent
    accepted: int = 0  # ... of the last frame accepted (0: none yet)


@dataclass
class SecOc:
    """Signs the frames one node sends and verifies the frames it receives, with one key."""

    key: bytes
    db: Database
    rejected: dict[str, dict[str, int]] = field(default_factory=dict)  # message -> kind -> n

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"the SecOC key must be {KEY_BYTES} bytes (got {len(self.key)})")
        from cryptography.hazmat.primitives.ciphers import algorithms  # only when secured
        from cryptography.hazmat.primitives.cmac import CMAC

        self._cipher = algorithms.AES128(self.key)
        self._cmac = CMAC
        self._by_id: dict[int, _Secured] = {}
        for message in self.db.messages:
            props = message.autosar.secoc if message.autosar is not None else None
            if props is None:
                continue
            self._by_id[message.frame_id] = _Secured(message, message.name, message.length,
                                                     struct.pack(">H", props.data_id))
        self.rejected = {s.name: dict.fromkeys(KINDS, 0) for s in self._by_id.values()}

    def _mac(self, secured: _Secured, payload: bytes, freshness: bytes) -> bytes:
        return self.authenticator(secured.message, secured.prefix + payload + freshness,
                                  0)[:MAC_BITS // 8]

    def authenticator(self, message: Message, auth_data: bytes, freshness: int) -> bytes:
        """The full CMAC of ``auth_data``, in the signature ``cantools.autosar.secoc`` calls
        (its ``apply_authenticator`` with this function gives the same frames; tests compare)."""
        cmac = self._cmac(self._cipher)
        cmac.update(auth_data)
        return cmac.finalize()

    def sign(self, msg: can.Message) -> can.Message:
        """The secured CAN FD frame of a classic frame of a secured message (others as given)."""
        secured = self._by_id.get(msg.arbitration_id)
        if secured is None or msg.is_extended_id or len(msg.data) != secured.length:
            return msg
        if secured.sent >= _FRESHNESS_MAX:
            raise OverflowError(f"{secured.name}: SecOC freshness exhausted; renew the key")
        secured.sent += 1
        payload = bytes(msg.data)
        freshness = secured.sent.to_bytes(FRESHNESS_BITS // 8, "big")
        data = payload + freshness + self._mac(secured, payload, freshness)
        return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, data=data,
                           dlc=len(data), is_fd=True, bitrate_switch=True,
                           timestamp=msg.timestamp)

    def open(self, msg: can.Message) -> can.Message | None:
        """The classic frame inside a verified secured frame; None (counted) for a frame of a
        secured message that fails; any other frame as given."""
        secured = self._by_id.get(msg.arbitration_id)
        if secured is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return msg
        data = bytes(msg.data)
        n = secured.length
        if not msg.is_fd or len(data) != n + _TRAILER:
            self._reject(secured, "auth")
            return None
        f = n + FRESHNESS_BITS // 8
        payload, freshness, mac = data[:n], data[n:f], data[f:]
        if not hmac.compare_digest(mac, self._mac(secured, payload, freshness)):
            self._reject(secured, "auth")
            return None
        value = int.from_bytes(freshness, "big")
        if value <= secured.accepted:
            self._reject(secured, "freshness")
            return None
        secured.accepted = value
        return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                           data=payload, dlc=n, timestamp=msg.timestamp, channel=msg.channel)

    def _reject(self, secured: _Secured, kind: str) -> None:
        self.rejected[secured.name][kind] += 1

    def totals(self) -> dict[str, int]:
        """Rejected frames per kind over all secured messages."""
        return {k: sum(counts[k] for counts in self.rejected.values()) for k in KINDS}

    def report(self) -> dict[str, Any]:
        """What stats and summaries carry: totals and the messages with rejections."""
        return {"rejected": self.totals(),
                "by_message": {m: c for m, c in self.rejected.items() if any(c.values())}}


def is_secured(msg: can.Message, db: Database) -> bool:
    """True when ``msg`` has the ID and length of a secured frame of ``db``'s contract."""
    try:
        message = db.get_message_by_frame_id(msg.arbitration_id)
    except KeyError:
        return False
    return message.autosar is not None and message.autosar.secoc is not None \
        and not msg.is_extended_id and len(msg.data) == secured_length(message)


class SecuredBus:
    """A bus that signs what is sent and verifies what is received (:class:`SecOc`); frames
    that fail are dropped and counted, and :meth:`recv` goes on waiting for the next one."""

    def __init__(self, bus: can.BusABC, secoc: SecOc) -> None:
        self.bus = bus
        self.secoc = secoc

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(self.secoc.sign(msg), timeout=timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            msg = self.bus.recv(timeout=remaining)
            if msg is None:
                return None
            opened = self.secoc.open(msg)
            if opened is not None:
                return opened  # else: dropped; past the deadline, drain what is queued

    def shutdown(self) -> None:
        self.bus.shutdown()

    def __getattr__(self, name: str) -> Any:  # channel_info, state, filters: the bus's own
        return getattr(self.bus, name)
