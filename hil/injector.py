"""`lcacc inject`: driver inputs for the plant's driver model, as HIL_INJECT frames.

The injector never sends DRIVER_INPUTS itself (that would clash with the plant's alive
counter); it commands the rig, and the plant's driver model applies the input.
"""

from __future__ import annotations

import can

from lcacc_ecu.can.contract import Contract


class InjectError(ValueError):
    """A value that does not fit the input; the message says what would."""


_TURN = {"off": 0.0, "left": 1.0, "right": 2.0}
_ON_OFF = {"off": 0.0, "on": 1.0}


def _number(what: str, value: str, low: float, high: float, unit: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise InjectError(f"{what} needs a number in {unit}, got {value!r}") from None
    if not low <= x <= high:
        raise InjectError(f"{what} must be within {low:g}..{high:g} {unit}, got {x:g}")
    return x


def parse(what: str, value: str) -> tuple[str, float]:
    """CLI words -> (rig command, value) as the plant's ``Simulation.inject`` takes them."""
    v = value.strip().lower()
    if what == "turn-signal":
        if v not in _TURN:
            raise InjectError(f"turn-signal takes left, right or off, not {value!r}")
        return "turn_signal", _TURN[v]
    if what == "set-speed":
        return "set_speed", _number(what, v, 0.0, 180.0, "km/h")
    if what == "time-gap":
        return "time_gap", _number(what, v, 0.8, 3.0, "s")
    if what == "style":
        return "style", _number(what, v, 0.5, 2.0, "(c_style)")
    if what == "acc":
        if v not in _ON_OFF:
            raise InjectError(f"acc takes on or off, not {value!r}")
        return "acc_main", _ON_OFF[v]
    if what == "pedal":
        if v == "release":
            return "release_pedals", 0.0
        if v in ("brake", "gas"):
            return f"pedal_{v}", 1.0
        raise InjectError(f"pedal takes brake, gas or release, not {value!r}")
    raise InjectError(f"unknown input {what!r}")


def inject_frames(what: str, value: str) -> list[can.Message]:
    """The frames that carry one injected input."""
    command, number = parse(what, value)
    return [Contract().encode_inject(command, number)]
