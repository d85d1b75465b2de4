"""The physical range of a contract signal, read from the DBC: the one owner of such ranges.

A value outside its signal's ``[minimum|maximum]`` cannot travel on the bus: the encoder would
clip it (a scenario's ``style = 5`` reached the ECU as 2.5). Whoever accepts such a value from a
user - the scenario schema, ``lcacc inject`` - checks it against this range and refuses it where
it is given, naming the range and the signal. What the ECU then does with a value inside the
range but outside what it supports (a time gap of 4 s is clamped to 2.2 s) is the ECU's
documented behaviour, judged by the ``time_gap`` check, not an input error.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.names import signal_name


@dataclass(frozen=True)
class SignalRange:
    """``minimum``..``maximum`` in the signal's physical ``unit``, as the DBC declares them."""

    message: str
    signal: str
    minimum: float
    maximum: float
    unit: str

    def problem(self, value: float, scale: float = 1.0, unit: str | None = None) -> str | None:
        """Why ``value`` (in ``unit``: the signal's value is ``value / scale``) cannot be
        sent, or None. ``scale`` converts the bounds for a user who gives km/h (3.6)."""
        if self.minimum <= value / scale <= self.maximum:
            return None
        return (f"must be within {self.minimum * scale:g}..{self.maximum * scale:g}"
                f"{' ' + (unit or self.unit) if (unit or self.unit) else ''} (got {value:g}): "
                f"the range {self.message}.{self.signal} carries on the bus")


@functools.cache
def signal_range(message: str, field: str) -> SignalRange:
    """The range of ``field`` (a field name or the DBC signal name) of ``message``."""
    msg = load_database().get_message_by_name(message)
    sig = msg.get_signal_by_name(signal_name(msg, field))
    if sig.minimum is None or sig.maximum is None:
        raise ValueError(f"{message}.{sig.name} declares no range in the DBC")
    return SignalRange(message, sig.name, float(sig.minimum), float(sig.maximum), sig.unit or "")


def set_speed() -> SignalRange:
    return signal_range("DRIVER_INPUTS", "SET_SPEED")


def time_gap() -> SignalRange:
    return signal_range("DRIVER_INPUTS", "TIME_GAP")


def style() -> SignalRange:
    return signal_range("DRIVER_INPUTS", "STYLE")
