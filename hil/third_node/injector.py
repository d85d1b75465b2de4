"""`lcacc inject`: driver inputs and frame faults for the plant, as HIL_INJECT frames; floods.

The injector never sends DRIVER_INPUTS itself (that would clash with the plant's alive
counter); it commands the rig, and the plant's driver model applies the input, or the plant's
frame faults (``hil.rig.frame_faults``) disturb the named message. A flood is the one thing
the injector puts on the bus itself: random frames at a given rate, bounded in rate, time and count.
"""

from __future__ import annotations

import math
import random
import time

import can

from hil.scenario.faults import PLANT_SENT, FaultError, FaultSpec, check_fault
from lcacc_ecu.can import limits
from lcacc_ecu.can.contract import (
    ECU_TRANSMITTED,
    Contract,
    FaultKind,
    InjectCommand,
    message_id,
)
from lcacc_ecu.process import Stop
from lcacc_ecu.units import KMH_PER_MPS, mps


class InjectError(ValueError):
    """A value that does not fit the input; the message says what would."""


_TURN = {"off": 0.0, "left": 1.0, "right": 2.0}
_ON_OFF = {"off": 0.0, "on": 1.0}
_PEDALS = {"brake": InjectCommand.PEDAL_BRAKE, "gas": InjectCommand.PEDAL_GAS}


def _number(what: str, value: str, signal: limits.SignalRange, unit: str,
            scale: float = 1.0) -> float:
    """``value`` as a number within the range ``signal`` carries on the bus (in ``unit``,
    ``scale`` x the signal's), the same range a scenario file is held to."""
    try:
        x = float(value)
    except ValueError:
        raise InjectError(f"{what} needs a number in {unit}, got {value!r}") from None
    if not math.isfinite(x):
        raise InjectError(f"{what} must be a finite number in {unit}, got {value!r}")
    if (problem := signal.problem(x, scale, unit)) is not None:
        raise InjectError(f"{what} {problem}")
    return x


def parse(what: str, value: str) -> tuple[InjectCommand, float]:
    """CLI words -> (rig command, value in SI units) as HIL_INJECT carries them and the plant's
    ``Simulation.inject`` takes them; the set speed is given in km/h and converted here, once."""
    v = value.strip().lower()
    if what == "turn-signal":
        if v not in _TURN:
            raise InjectError(f"turn-signal takes left, right or off, not {value!r}")
        return InjectCommand.TURN_SIGNAL, _TURN[v]
    if what == "set-speed":
        kmh_set = _number(what, v, limits.set_speed(), "km/h", KMH_PER_MPS)
        return InjectCommand.SET_SPEED, mps(kmh_set)
    if what == "time-gap":
        return InjectCommand.TIME_GAP, _number(what, v, limits.time_gap(), "s")
    if what == "style":
        return InjectCommand.STYLE, _number(what, v, limits.style(), "(c_style)")
    if what == "acc":
        if v not in _ON_OFF:
            raise InjectError(f"acc takes on or off, not {value!r}")
        return InjectCommand.ACC_MAIN, _ON_OFF[v]
    if what == "pedal":
        if v == "release":
            return InjectCommand.RELEASE_PEDALS, 0.0
        if v in _PEDALS:
            return _PEDALS[v], 1.0
        raise InjectError(f"pedal takes brake, gas or release, not {value!r}")
    raise InjectError(f"unknown input {what!r}")


def inject_frames(what: str, value: str) -> list[can.Message]:
    """The frames that carry one injected input."""
    command, number = parse(what, value)
    return [Contract().encode_inject(command, number)]


# -- faults -------------------------------------------------------------------------------
FAULT_KIND_NAMES = tuple(k.name.lower() for k in FaultKind)


def fault_frames(kind: str, message: str, duration_s: float = 0.0,
                 value: float = 0.0) -> list[can.Message]:
    """HIL_INJECT with COMMAND=fault: the plant disturbs ``message`` the way ``kind`` says for
    ``duration_s`` (0: until ``kind`` none on the same message releases it)."""
    k = kind.strip().lower()
    if k not in FAULT_KIND_NAMES:
        raise InjectError(f"fault kind must be one of {', '.join(FAULT_KIND_NAMES)}, "
                          f"not {kind!r}")
    name = message.strip().upper()
    if not 0.0 <= duration_s <= 655.35:
        raise InjectError(f"--duration must be within 0..655.35 s, got {duration_s:g}")
    if not 0.0 <= value <= 655.35:
        raise InjectError(f"--value must be within 0..655.35, got {value:g}")
    spec = FaultSpec(name, FaultKind[k.upper()], 0.0, duration_s, value)
    if spec.kind is not FaultKind.NONE:
        try:
            check_fault(spec)
        except FaultError as exc:
            raise InjectError(str(exc)) from None
    elif name not in PLANT_SENT + ECU_TRANSMITTED:
        raise InjectError(f"unknown message {message!r}")
    return [Contract().encode_inject(InjectCommand.FAULT, value, fault_kind=spec.kind,
                                     target_id=name, duration_s=duration_s)]


# -- bus flood ----------------------------------------------------------------------------
MAX_FLOOD_RATE_HZ = 20_000.0  # about a saturated 500 kbit/s bus of 8-byte frames (3700/s) x 5
MAX_FLOOD_DURATION_S = 60.0
MAX_FLOOD_FRAMES = 200_000
#: Test-equipment channels the flood leaves alone: HIL_SYNC is the lock-step clock (a random
#: frame there is rejected by its E2E and sequence check, docs/security.md, but the flood is a
#: vehicle-bus disturbance, not an attack on the rig's clock) and HIL_INJECT commands the rig.
FLOOD_EXCLUDED_IDS = frozenset({message_id("HIL_SYNC"), message_id("HIL_INJECT")})


def flood_plan(rate_hz: float, duration_s: float, seed: int = 0) -> list[tuple[float, can.Message]]:
    """(send offset in s, frame) of a flood: random 11-bit IDs (rig channels excluded), random
    DLC 0..8 and payload, evenly spaced at ``rate_hz``; bounded in rate, time and count."""
    if not 0.0 < rate_hz <= MAX_FLOOD_RATE_HZ:
        raise InjectError(f"flood rate must be within 0..{MAX_FLOOD_RATE_HZ:g} frames/s, "
                          f"got {rate_hz:g}")
    if not 0.0 < duration_s <= MAX_FLOOD_DURATION_S:
        raise InjectError(f"flood --duration must be within 0..{MAX_FLOOD_DURATION_S:g} s, "
                          f"got {duration_s:g}")
    count = min(MAX_FLOOD_FRAMES, max(1, round(rate_hz * duration_s)))
    rng = random.Random(seed)
    plan = []
    for i in range(count):
        frame_id = rng.randrange(0x800)
        while frame_id in FLOOD_EXCLUDED_IDS:
            frame_id = rng.randrange(0x800)
        dlc = rng.randrange(9)
        data = bytes(rng.randrange(256) for _ in range(dlc))
        plan.append((i / rate_hz, can.Message(arbitration_id=frame_id, is_extended_id=False,
                                              data=data, dlc=dlc)))
    return plan


def send_flood(bus: can.BusABC, plan: list[tuple[float, can.Message]],
               stop: Stop | None = None, burst_s: float = 0.01) -> int:
    """Send ``plan`` on absolute deadlines, a burst every ``burst_s``; returns frames sent."""
    start = time.monotonic()
    sent = 0
    while sent < len(plan) and not (stop is not None and stop.is_set()):
        now = time.monotonic() - start
        while sent < len(plan) and plan[sent][0] <= now:
            bus.send(plan[sent][1])
            sent += 1
        if sent < len(plan):
            time.sleep(max(0.0, min(burst_s, plan[sent][0] - (time.monotonic() - start))))
    return sent
