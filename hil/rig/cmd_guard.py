"""The actuator side obeys only the ECU (docs/security.md): the plant's guard over ECU_CMD.

panda's model on the actuator side: ECU_CMD passes E2E supervision (CRC, counter, the windowed
state machine of ``lcacc_ecu.can.supervision``), and a *second sender* of the ECU's command is a
lockout, not a warning. Evidence of a second sender, each a CRC-valid anomaly (a frame with a
bad CRC commands nothing and is only rejected):

- a counter error on a CRC-valid ECU_CMD (a repeated, stale or jumping counter: two streams);
- more than one CRC-valid ECU_CMD answering one lock-step step, or (real time) more ECU_CMD
  than ECU_STATUS frames by ``EXTRA_FRAMES`` (the ECU sends them as a pair every cycle; a
  spoofer, or commands while the ECU is known silent, break the pairing).

``ANOMALIES`` (2) such anomalies within the last ``WINDOW`` (10) ECU_CMD frames latch the
lockout: from then on the ECU's commands are rejected and the actuators fade out exactly as on
the watchdog (``hil.rig.watchdog``). A single spoofed frame in lock-step gives two (the extra
answer and the real command's repeated counter), so it is caught on the step it arrives.
"""

from __future__ import annotations

from collections import deque
from typing import Any

ANOMALIES = 2
WINDOW = 10
EXTRA_FRAMES = 3


class CommandGuard:
    """Counts ECU_CMD anomalies; ``latched`` once a second sender is evident."""

    def __init__(self) -> None:
        self._window: deque[bool] = deque(maxlen=WINDOW)
        self.latched_at_s: float | None = None
        self.reason: str | None = None
        self.anomalies: dict[str, int] = {"counter": 0, "extra": 0, "unpaired": 0, "crc": 0}
        self._balance = 0  # ECU_CMD minus ECU_STATUS frames (CRC-valid), floored at 0

    @property
    def latched(self) -> bool:
        return self.latched_at_s is not None

    def command_frame(self, crc_ok: bool, counter_ok: bool, now_s: float) -> None:
        """One received ECU_CMD: its CRC verdict and, if CRC-valid, its counter verdict."""
        if not crc_ok:
            self.anomalies["crc"] += 1  # commands nothing: rejected by supervision, not counted
            return
        self._balance += 1
        self._mark(not counter_ok, "counter", now_s)
        if self._balance > EXTRA_FRAMES:
            self._balance = 0
            self._mark(True, "unpaired", now_s)

    def status_frame(self, crc_ok: bool) -> None:
        if crc_ok:
            self._balance = max(0, self._balance - 1)

    def extra_answer(self, now_s: float) -> None:
        """Lock-step: a second CRC-valid ECU_CMD within one step."""
        self._mark(True, "extra", now_s)

    def _mark(self, bad: bool, kind: str, now_s: float) -> None:
        self._window.append(bad)
        if not bad:
            return
        self.anomalies[kind] += 1
        if self.latched_at_s is None and sum(self._window) >= ANOMALIES:
            self.latched_at_s = now_s
            self.reason = kind

    def report(self) -> dict[str, Any]:
        return {"latched_at_s": None if self.latched_at_s is None else round(self.latched_at_s, 3),
                "reason": self.reason, "anomalies": dict(self.anomalies)}
