"""What the plant sees of the ECU's own frames: the cycle it keeps and its end-to-end errors.

Fed by the plant for every ECU_CMD and ECU_STATUS frame. plant.json's ``device`` block is what
the judge holds a device under test to (``hil.judge.device``): the ECU_CMD periods measured on
the wall clock (every frame sent, good or bad: the cycle the device keeps), and every frame
the plant's supervisor rejected - bad CRC, a repeated or jumping alive counter, a wrong DLC, a
value outside the DBC's range - with the simulated time of the first.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from lcacc_ecu.stats import percentiles

E2E_KINDS = ("crc", "counter", "dlc", "range")
INTERVALS_KEPT = 20_000  # ECU_CMD intervals kept for the percentiles (16 min at 20 Hz)


class DeviceMonitor:
    """ECU_CMD arrival times and rejected ECU frames, as plant.json's ``device`` block."""

    def __init__(self) -> None:
        self.frames: dict[str, int] = {"ECU_CMD": 0, "ECU_STATUS": 0}
        self.rejected: dict[str, dict[str, int]] = {
            name: dict.fromkeys(E2E_KINDS, 0) for name in self.frames}
        self.first_reject: dict[str, Any] | None = None
        self.first_cmd_s: float | None = None
        self._last_wall: float | None = None
        self._intervals: list[float] = []  # ms between ECU_CMD frames (wall clock)

    def frame(self, name: str, before: Mapping[str, int], after: Mapping[str, int],
              sim_s: float, wall_s: float) -> None:
        """One ECU_CMD/ECU_STATUS frame; ``before``/``after``: the supervisor's counts of
        that message around its check (a count that moved is this frame's rejection)."""
        self.frames[name] += 1
        if name == "ECU_CMD":  # the cycle the device keeps: every frame it sent, good or bad
            if self.first_cmd_s is None:
                self.first_cmd_s = round(sim_s, 3)
            if self._last_wall is not None and len(self._intervals) < INTERVALS_KEPT:
                self._intervals.append((wall_s - self._last_wall) * 1e3)
            self._last_wall = wall_s
        for kind in E2E_KINDS:
            if after[kind] != before[kind]:
                self.rejected[name][kind] += 1
                if self.first_reject is None:
                    self.first_reject = {"t_s": round(sim_s, 3), "message": name, "kind": kind}
                return

    def report(self) -> dict[str, Any]:
        """plant.json's ``device`` block (periods in ms, wall clock)."""
        return {"frames": dict(self.frames), "rejected": {k: dict(v) for k, v in
                                                          self.rejected.items()},
                "rejected_total": sum(sum(v.values()) for v in self.rejected.values()),
                "first_reject": self.first_reject, "first_cmd_s": self.first_cmd_s,
                "cmd_period_ms": percentiles(self._intervals, 3)}
