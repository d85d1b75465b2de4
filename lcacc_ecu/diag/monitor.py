"""Which DTCs the ECU has, and the monitor that reports their test results every cycle.

DTC numbers (3 bytes = ISO 15031-6 code + failure type byte, shown as ``U1100-87``):

- supervised inputs: ``U11nn`` with nn = the message's index in ``ECU_CONSUMED`` (the bit of
  ECU_DIAG.INPUT_VALID), failure type per supervision kind (:data:`FTB`): timeout 0x87
  (missing message), crc 0x83 (protection value incorrect), counter 0x82 (alive counter
  incorrect), dlc 0x81 (invalid serial data), range 0x86 (signal invalid), plausibility 0x64
  (signal plausibility failure, OBJ_xx tracks only: guard.Plausibility);
- ECU-internal: ``U1200-47`` deadline misses (``DEADLINE_MISSES`` within ``DEADLINE_WINDOW``
  cycles), ``U1201-49`` QP solver fallback, ``U121j-00`` a foreign sender of the ECU's own
  message ``ECU_TRANSMITTED[j]`` (spoofing).

Monitor rules per cycle (pre-failed / pre-passed reports to :class:`DtcMemory`, debounced
there): a frame-check kind fails in a cycle where its rejection count grew and passes in a
cycle with a good frame of that message and no new rejection; a timeout fails every cycle
from the supervisor's timeout until the next good frame (which passes it); plausibility fails
while the track is flagged and passes on a fresh unflagged frame; deadline, solver and spoof
monitors report every cycle. No frame and no fault: no report (the test did not run).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from lcacc_ecu.diag.dtc import DtcDef, DtcMemory

FTB: dict[str, int] = {"timeout": 0x87, "crc": 0x83, "counter": 0x82, "dlc": 0x81,
                       "range": 0x86, "plausibility": 0x64}
FRAME_KINDS = ("crc", "counter", "dlc", "range")
DEADLINE_MISSES = 3  # skipped deadlines ...
DEADLINE_WINDOW = 20  # ... within this many cycles (1 s at 20 Hz) fail the deadline test
DEADLINE_DTC = 0xD20047
SOLVER_DTC = 0xD20149
_LETTERS = "PCBU"


def input_dtc(index: int, kind: str) -> int:
    return ((0xD100 + index) << 8) | FTB[kind]


def spoof_dtc(index: int) -> int:
    return (0xD210 + index) << 8


def dtc_text(number: int) -> str:
    """ISO 15031-6 display form of a 3-byte DTC: ``U1100-87``."""
    hi = number >> 8
    return f"{_LETTERS[hi >> 14]}{(hi >> 12) & 3}{hi & 0xFFF:03X}-{number & 0xFF:02X}"


def dtc_table(consumed: Iterable[str], transmitted: Iterable[str],
              tracks: Iterable[str]) -> tuple[DtcDef, ...]:
    """Every DTC of an ECU consuming ``consumed``, sending ``transmitted``; ``tracks`` are the
    consumed messages with a plausibility check."""
    tracks = set(tracks)
    defs: list[DtcDef] = []
    for i, name in enumerate(consumed):
        for kind in ("timeout", *FRAME_KINDS):
            defs.append(DtcDef(input_dtc(i, kind), f"{name} {kind}"))
        if name in tracks:
            defs.append(DtcDef(input_dtc(i, "plausibility"), f"{name} plausibility", 1, 3))
    defs.append(DtcDef(DEADLINE_DTC, "deadline misses", 1, 3))
    defs.append(DtcDef(SOLVER_DTC, "solver fallback", 3, 3))
    for j, name in enumerate(transmitted):
        defs.append(DtcDef(spoof_dtc(j), f"{name} spoofed (foreign sender)", 1, 3))
    return tuple(defs)


def ecu_dtc_table() -> tuple[DtcDef, ...]:
    """The LCACC ECU's DTCs (its contract's consumed and transmitted messages)."""
    from lcacc_ecu.can.contract import ECU_CONSUMED, ECU_TRANSMITTED, OBJ_MESSAGES

    return dtc_table(ECU_CONSUMED, ECU_TRANSMITTED, OBJ_MESSAGES.values())


class DtcMonitor:
    """Turns what one node cycle saw into DTC reports (pure; the node passes values)."""

    def __init__(self, memory: DtcMemory, consumed: tuple[str, ...],
                 transmitted: tuple[str, ...], tracks: Mapping[str, Any]) -> None:
        self.memory = memory
        self._consumed = consumed
        self._transmitted = transmitted
        self._tracks = dict(tracks)  # message name -> role
        self._last: dict[str, dict[str, int]] = {}
        self._in_timeout: set[str] = set()
        self._misses: deque[int] = deque(maxlen=DEADLINE_WINDOW)

    def cycle(self, counts: Mapping[str, Mapping[str, int]], good: set[str],
              implausible: Mapping[Any, bool], fresh: Mapping[Any, bool], skipped: int,
              solver_fallback: bool, solver_ok: bool, spoofed: set[str],
              snapshot: Callable[[], dict[str, Any]]) -> None:
        """One cycle: ``counts`` the supervisor's rejection counts per message and kind,
        ``good`` the messages with a good frame this cycle, ``implausible``/``fresh`` per
        track role, ``skipped`` deadlines, solver flags, ``spoofed`` own messages received."""
        report = self.memory.report
        for i, name in enumerate(self._consumed):
            now = counts[name]
            last = self._last.get(name)
            self._last[name] = dict(now)
            ok = name in good
            if last is None:
                last = dict.fromkeys(now, 0)
            for kind in FRAME_KINDS:
                if now[kind] > last[kind]:
                    report(input_dtc(i, kind), True, snapshot)
                elif ok:
                    report(input_dtc(i, kind), False)
            if now["timeout"] > last["timeout"]:
                self._in_timeout.add(name)
            if ok:
                self._in_timeout.discard(name)
                report(input_dtc(i, "timeout"), False)
            elif name in self._in_timeout:
                report(input_dtc(i, "timeout"), True, snapshot)
            role = self._tracks.get(name)
            if role is not None:
                if implausible.get(role):
                    report(input_dtc(i, "plausibility"), True, snapshot)
                elif fresh.get(role):
                    report(input_dtc(i, "plausibility"), False)
        self._misses.append(skipped)
        report(DEADLINE_DTC, sum(self._misses) >= DEADLINE_MISSES, snapshot)
        if solver_fallback:
            report(SOLVER_DTC, True, snapshot)
        elif solver_ok:
            report(SOLVER_DTC, False)
        for j, name in enumerate(self._transmitted):
            report(spoof_dtc(j), name in spoofed, snapshot)
