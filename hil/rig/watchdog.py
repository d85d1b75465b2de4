"""The plant's watchdog over the ECU's commands (docs/faults.md).

No ECU command for ``timeout_s`` (lock-step: the step's answer did not come within the step's
wait; real time: the last good ECU_CMD is older than that) -> the throttle is released at once
and the ECU's last brake request is ramped out linearly over ``release_s`` (an ESC fading out
an external deceleration request: neither a sudden release behind a braking leader nor a dead
ECU's brake held forever). The ECU coming back is picked up on its next command. The default
timeout is the scenario's ``watchdog_s`` (0.3 s: six ECU periods, beyond the ~130 ms bus stalls
seen in real time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lcacc_ecu.can.contract import EcuCommand

WATCHDOG_BRAKE_RELEASE_S = 1.0  # a tripped watchdog fades the last ECU brake out over this
TRIPS_KEPT = 100  # trip times kept for plant.json


@dataclass
class Watchdog:
    """No ECU command for ``timeout_s`` -> throttle 0, the last brake request ramped out.

    Pure: ``update`` gets whether a command is current and the simulated time as values.
    """

    timeout_s: float
    release_s: float = WATCHDOG_BRAKE_RELEASE_S
    trips: int = 0
    first_trip_s: float | None = None
    trips_s: list[float] = field(default_factory=list)  # when each trip began (first TRIPS_KEPT)
    steps_tripped: int = 0
    recoveries: int = 0
    tripped_at_s: float | None = None
    _brake_pa: float = 0.0  # last brake request of a current command

    @property
    def tripped(self) -> bool:
        return self.tripped_at_s is not None

    def update(self, current: bool, cmd: EcuCommand, t_s: float) -> tuple[float, float]:
        """(throttle, brake) to apply at ``t_s``; ``current``: the ECU's command is current."""
        if current:
            if self.tripped:
                self.recoveries += 1
            self.tripped_at_s = None
            self._brake_pa = cmd.brake_pressure_pa
            return cmd.throttle_deg, cmd.brake_pressure_pa
        if not self.tripped:
            self.trips += 1
            self.tripped_at_s = t_s
            if self.first_trip_s is None:
                self.first_trip_s = t_s
            if len(self.trips_s) < TRIPS_KEPT:
                self.trips_s.append(round(t_s, 3))
        self.steps_tripped += 1
        fade = 1.0 - (t_s - self.tripped_at_s) / self.release_s  # type: ignore[operator]
        return 0.0, self._brake_pa * min(1.0, max(0.0, fade))

    def report(self) -> dict[str, Any]:
        """The watchdog's part of plant.json: trips, the first trip's time and each one's (the
        first 100), steps without command, recoveries."""
        return {"timeout_s": self.timeout_s, "trips": self.trips,
                "first_trip_s": None if self.first_trip_s is None else round(self.first_trip_s, 3),
                "trips_s": list(self.trips_s),
                "steps_without_command": self.steps_tripped, "recoveries": self.recoveries}
