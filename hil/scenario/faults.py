"""Fault specs: which message to disturb, how and when (``[[faults]]``, ``lcacc inject fault``).

:func:`check_fault` says whether a fault can apply to its message; the frame-layer injection
that carries the faults out is :mod:`hil.rig.frame_faults`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cantools.database.can import Database, Message

from lcacc_ecu.can import e2e
from lcacc_ecu.can.contract import ECU_CONSUMED, ECU_TRANSMITTED, FaultKind
from lcacc_ecu.can.dbc import load_database

#: Messages the plant sends, so the only ones it can disturb (spoof targets the ECU's): the
#: plant sends exactly what the ECU consumes.
PLANT_SENT: tuple[str, ...] = ECU_CONSUMED
_NEEDS_E2E = frozenset({FaultKind.CRC, FaultKind.COUNTER})
DEFAULT_DELAY_STEPS = 3
DEFAULT_NOISE_BITS = 1


class FaultError(ValueError):
    """A fault that cannot be applied; ``field`` names the culprit (message, kind or value)."""

    def __init__(self, problem: str, field: str = "kind") -> None:
        super().__init__(problem)
        self.field = field


@dataclass(frozen=True)
class FaultSpec:
    """One fault: what (message, kind), when (``at_s`` for ``duration_s``; 0 = to the end)."""

    message: str
    kind: FaultKind
    at_s: float = 0.0
    duration_s: float = 0.0
    value: float = 0.0  # the kind's parameter: delay steps, noise bits per frame (0: default)
    seed: int = 0

    def active(self, t_s: float) -> bool:
        if t_s < self.at_s - 1e-9:
            return False
        return self.duration_s <= 0.0 or t_s < self.at_s + self.duration_s - 1e-9

    def ended(self, t_s: float) -> bool:
        return self.duration_s > 0.0 and t_s >= self.at_s + self.duration_s - 1e-9


def range_signal(message: Message) -> tuple[str, int] | None:
    """(signal, raw value just beyond its DBC maximum) for the first signal with raw room."""
    for sig in message.signals:
        if e2e.is_e2e_signal(message, sig.name) or sig.maximum is None:
            continue
        if sig.is_multiplexer or sig.multiplexer_ids:
            continue
        raw_max = round((sig.maximum - sig.offset) / sig.scale)
        top = 2 ** (sig.length - 1) - 1 if sig.is_signed else 2**sig.length - 1
        if raw_max < top:
            return sig.name, raw_max + 1
    return None


#: The rig's lock-step clock: E2E protected since docs/security.md, but not a vehicle-bus
#: message, so its CRC/counter are not fault-injection targets.
RIG_CLOCK = frozenset({"HIL_SYNC"})

def check_fault(spec: FaultSpec, db: Database | None = None) -> Message:
    """The target message of ``spec``; :class:`FaultError` if the fault cannot apply to it."""
    db = db or load_database()
    try:
        message = db.get_message_by_name(spec.message)
    except KeyError:
        raise FaultError(f"unknown message {spec.message!r}", "message") from None
    kind = FaultKind(spec.kind)
    if kind is FaultKind.NONE:
        raise FaultError("kind 'none' injects nothing")
    if kind is FaultKind.SPOOF:
        if spec.message not in ECU_TRANSMITTED:
            raise FaultError(f"spoof targets an ECU transmit ID ({', '.join(ECU_TRANSMITTED)}),"
                             f" not {spec.message!r}", "message")
        return message
    if spec.message not in PLANT_SENT:
        raise FaultError(f"the plant does not send {spec.message!r} (it sends "
                         f"{', '.join(PLANT_SENT)})", "message")
    if kind in _NEEDS_E2E and not e2e.is_protected(message):
        raise FaultError(f"{kind.name.lower()} needs an E2E-protected message; "
                         f"{spec.message} has no CRC/counter")
    if kind in _NEEDS_E2E and spec.message in RIG_CLOCK:
        raise FaultError(f"{spec.message} is the rig's lock-step clock: a {kind.name.lower()} "
                         "fault on it is an attack on the rig (docs/security.md), not a frame "
                         "fault of the vehicle bus")
    if kind is FaultKind.RANGE and range_signal(message) is None:
        raise FaultError(f"{spec.message} has no signal with raw room beyond its range")
    if not (math.isfinite(spec.value) and spec.value >= 0.0):
        raise FaultError(f"value must be a finite number >= 0 (got {spec.value!r})", "value")
    return message
