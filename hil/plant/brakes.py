"""Actuator dynamics of the plant: transport delay and first-order lag at a fixed step.

The brake line pressure follows the command through a dead time (a whole number of internal
steps) and then a first-order lag; the throttle plate uses the same lag without dead time. The
lag is discretised exactly for a command held over the step: y += (1 - exp(-dt/tau)) (u - y).
"""

from __future__ import annotations

import math
from collections import deque


class DeadTime:
    """Delays a sampled signal by ``steps`` samples (0 = pass-through); starts filled with 0."""

    def __init__(self, steps: int, initial: float = 0.0) -> None:
        if steps < 0:
            raise ValueError("dead time steps must be >= 0")
        self._buf: deque[float] = deque([initial] * steps)

    def step(self, u: float) -> float:
        """Push this step's input, return the input of ``steps`` steps ago."""
        if not self._buf:
            return u
        self._buf.append(u)
        return self._buf.popleft()


class FirstOrderLag:
    """y' = (u - y) / tau, exact for zero-order-hold input; tau = 0 passes straight through."""

    def __init__(self, tau_s: float, dt_s: float, initial: float = 0.0) -> None:
        if tau_s < 0.0 or dt_s <= 0.0:
            raise ValueError("lag needs tau_s >= 0 and dt_s > 0")
        self._alpha = 1.0 if tau_s == 0.0 else 1.0 - math.exp(-dt_s / tau_s)
        self.value = initial

    def step(self, u: float) -> float:
        """Advance one step with input ``u``; return the new output."""
        self.value += self._alpha * (u - self.value)
        return self.value


class BrakeActuator:
    """Commanded line pressure -> actual pressure (dead time, then lag) -> total brake force."""

    def __init__(self, dead_time_s: float, lag_s: float, dt_s: float, gain_n_per_pa: float) -> None:
        self._delay = DeadTime(round(dead_time_s / dt_s))
        self._lag = FirstOrderLag(lag_s, dt_s)
        self._gain = gain_n_per_pa

    @property
    def pressure_pa(self) -> float:
        """Actual line pressure now."""
        return self._lag.value

    def step(self, command_pa: float) -> float:
        """Advance one internal step; return the (uncapped) brake force in N."""
        return self._gain * self._lag.step(self._delay.step(command_pa))
