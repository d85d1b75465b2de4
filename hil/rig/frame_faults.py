"""Fault injection at the frame layer: the plant's frames of one step in -> disturbed frames out.

A :class:`FrameFaults` holds the faults of a run (from the scenario's ``[[faults]]`` and live
``lcacc inject fault``) and applies the active ones to each step's outgoing frames; time and
step enter as values, randomness comes from each fault's seed, so a run is reproducible. The
kinds (``lcacc_ecu.can.contract.FaultKind``), all on the frames of one message:

- ``drop``: not sent (the receiver times out); ``delay``: held back ``value`` steps (default 3)
  and released in order, the backlog at the fault's end before that step's frame;
- ``duplicate``: sent twice; ``dlc``: one byte short; ``crc``: CRC byte inverted;
- ``counter``: the alive counter stuck at its value when the fault began (CRC recomputed, so
  only the sequence check can see it); ``stuck``: the payload frozen at the fault's first frame,
  re-sent with each fresh counter and a valid CRC (a sensor that froze, invisible to E2E);
- ``range``: the first signal that has raw room beyond its DBC maximum is set to maximum + 1
  (CRC recomputed); ``noise``: ``value`` (default 1) random bits flipped in each payload;
- ``spoof``: a forged frame with an ECU transmit ID (valid CRC, neutral values) added per step.

Frames the faults do not target pass unchanged and in order.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import can
from cantools.database.can import Database, Message

from hil.scenario.faults import (
    DEFAULT_DELAY_STEPS,
    DEFAULT_NOISE_BITS,
    FaultError,
    FaultSpec,
    check_fault,
    range_signal,
)
from lcacc_ecu.can import e2e
from lcacc_ecu.can.codec import Encoder, signals_of
from lcacc_ecu.can.contract import FaultKind
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.names import field_name


def _frame(message: Message, data: bytes) -> can.Message:
    return can.Message(arbitration_id=message.frame_id, is_extended_id=False, data=data,
                       dlc=len(data))


def _protected(message: Message, payload: bytes) -> bytes:
    return e2e.protect(payload, message) if e2e.is_protected(message) else payload


def _neutral(message: Message) -> dict[str, float]:
    """Physical values nearest 0 within range for every field (multiplexer page 0)."""
    out: dict[str, float] = {}
    for sig in message.signals:
        if e2e.is_e2e_signal(message, sig.name):
            continue
        if sig.multiplexer_ids and 0 not in sig.multiplexer_ids:
            continue
        lo = sig.minimum if sig.minimum is not None else -math.inf
        hi = sig.maximum if sig.maximum is not None else math.inf
        out[field_name(message, sig.name)] = min(max(0.0, lo), hi)
    return out


@dataclass
class _Active:
    """One fault with its run-time memory and what it did."""

    spec: FaultSpec
    message: Message
    rng: random.Random
    affected: int = 0
    first_s: float | None = None
    frozen: bytes | None = None  # stuck: the frozen payload; counter: the stuck counter byte
    queue: deque[tuple[int, can.Message]] = field(default_factory=deque)
    done: bool = False

    def hit(self, t_s: float, n: int = 1) -> None:
        self.affected += n
        if self.first_s is None:
            self.first_s = t_s


class FrameFaults:
    """The faults of one run, applied to each step's outgoing frames (see the module doc)."""

    def __init__(self, faults: Iterable[FaultSpec] = (), db: Database | None = None) -> None:
        self._db = db or load_database()
        self._spoofer = Encoder(self._db)
        self._faults: list[_Active] = []
        for spec in faults:
            self.add(spec)

    def add(self, spec: FaultSpec) -> None:
        """Schedule one more fault (validated: :class:`FaultError`)."""
        message = check_fault(spec, self._db)
        self._faults.append(_Active(spec, message, random.Random(spec.seed)))

    def release(self, message: str, t_s: float) -> None:
        """End every open-ended fault on ``message`` at ``t_s`` (live "fault none")."""
        for i, f in enumerate(self._faults):
            s = f.spec
            if s.message == message and s.active(t_s) and s.duration_s <= 0.0:
                ended = FaultSpec(s.message, s.kind, s.at_s, max(t_s - s.at_s, 1e-6), s.value,
                                  s.seed)
                self._faults[i] = _Active(ended, f.message, f.rng, f.affected, f.first_s,
                                          f.frozen, f.queue)

    def apply(self, frames: list[can.Message], step: int, t_s: float) -> list[can.Message]:
        """The frames to send at ``step`` (time ``t_s``) after every active fault."""
        out = frames
        for f in self._faults:
            if f.done:
                continue
            out = self._apply_one(f, out, step, t_s)
        return out

    # -- one fault -------------------------------------------------------------------------
    def _apply_one(self, f: _Active, frames: list[can.Message], step: int,
                   t_s: float) -> list[can.Message]:
        spec, fid = f.spec, f.message.frame_id
        if spec.ended(t_s):
            f.done = True
            if f.queue:  # the delayed backlog goes out before this step's frames
                backlog = [m for _, m in f.queue]
                f.queue.clear()
                return backlog + frames
            return frames
        if not spec.active(t_s):
            return frames
        if spec.kind is FaultKind.SPOOF:
            f.hit(t_s)
            return [*frames, self._spoofer.encode(f.message.name, _neutral(f.message))]
        if spec.kind is FaultKind.DELAY:
            return self._delay(f, frames, step, t_s)
        out: list[can.Message] = []
        for msg in frames:
            if msg.arbitration_id != fid:
                out.append(msg)
                continue
            f.hit(t_s)
            out += self._disturb(f, bytes(msg.data))
        return out

    def _delay(self, f: _Active, frames: list[can.Message], step: int,
               t_s: float) -> list[can.Message]:
        steps = int(f.spec.value) or DEFAULT_DELAY_STEPS
        out: list[can.Message] = []
        for msg in frames:
            if msg.arbitration_id == f.message.frame_id:
                f.hit(t_s)
                f.queue.append((step + steps, msg))
            else:
                out.append(msg)
        while f.queue and f.queue[0][0] <= step:
            out.append(f.queue.popleft()[1])
        return out

    def _disturb(self, f: _Active, data: bytes) -> list[can.Message]:
        kind, message = f.spec.kind, f.message
        if kind is FaultKind.DROP:
            return []
        if kind is FaultKind.DUPLICATE:
            return [_frame(message, data), _frame(message, data)]
        if kind is FaultKind.DLC:
            return [_frame(message, data[:-1])]
        if kind is FaultKind.CRC:
            return [_frame(message, bytes((data[0] ^ 0xFF,)) + data[1:])]
        if kind is FaultKind.COUNTER:
            if f.frozen is None:
                f.frozen = bytes((data[1] & 0x0F,))
            payload = data[:1] + bytes(((data[1] & 0xF0) | f.frozen[0],)) + data[2:]
            return [_frame(message, e2e.protect(payload, message))]
        if kind is FaultKind.STUCK:
            if f.frozen is None:
                f.frozen = data
            if not e2e.is_protected(message):
                return [_frame(message, f.frozen)]
            frozen = f.frozen
            payload = frozen[:1] + bytes(((frozen[1] & 0xF0) | (data[1] & 0x0F),)) + frozen[2:]
            return [_frame(message, e2e.protect(payload, message))]
        if kind is FaultKind.RANGE:
            name, raw = range_signal(message)  # type: ignore[misc]  # checked in add()
            values: dict[str, Any] = signals_of(message, data, decode_choices=False,
                                                 scaling=False)
            values[name] = raw
            payload = message.encode(values, scaling=False, padding=False, strict=False)
            return [_frame(message, _protected(message, bytes(payload)))]
        if kind is FaultKind.NOISE:
            bits = int(f.spec.value) or DEFAULT_NOISE_BITS
            buf = bytearray(data)
            for pos in f.rng.sample(range(8 * len(buf)), min(bits, 8 * len(buf))):
                buf[pos // 8] ^= 1 << (pos % 8)
            return [_frame(message, bytes(buf))]
        raise FaultError(f"unhandled fault kind {kind!r}")  # pragma: no cover

    # -- reporting -------------------------------------------------------------------------
    def report(self) -> list[dict[str, Any]]:
        """Per fault: message, kind, window, frames affected and when the first one was."""
        return [
            {"message": f.spec.message, "kind": f.spec.kind.name.lower(),
             "at_s": round(f.spec.at_s, 3), "duration_s": round(f.spec.duration_s, 3),
             "value": f.spec.value, "frames_affected": f.affected,
             "first_s": None if f.first_s is None else round(f.first_s, 3)}
            for f in self._faults
        ]
