"""DTC memory (ISO 14229-1 Annex D status bits): pure state machine, time enters as a value.

One :class:`DtcMemory` holds every DTC the ECU can set. A monitor reports, once per controller
cycle, a *pre-failed* or *pre-passed* result per DTC (or nothing: the test did not run). A
counter-based debounce (AUTOSAR Dem style, with jump-up and jump-down to 0) turns those into
test results: the fault detection counter moves +1 per pre-failed and -1 per pre-passed report
within ``[-pass_threshold, fail_threshold]``, restarting from 0 when the direction changes, so
``fail_threshold`` pre-failed reports in a row are a *failed* test and ``pass_threshold``
pre-passed reports in a row a *passed* one. The status byte then follows ISO 14229-1:

=====  ==============================================  ==========================================
bit    name                                            set / cleared
=====  ==============================================  ==========================================
0x01   testFailed                                      failed / passed, clear
0x02   testFailedThisOperationCycle                    failed / new operation cycle, clear
0x04   pendingDTC                                      failed / clear, or an operation cycle that
                                                       completed the test without failing
0x08   confirmedDTC                                    failed (confirmation threshold: one
                                                       operation cycle) / clear only (no aging)
0x10   testNotCompletedSinceLastClear                  clear / first test result
0x20   testFailedSinceLastClear                        failed / clear
0x40   testNotCompletedThisOperationCycle              new operation cycle, clear / test result
=====  ==============================================  ==========================================

warningIndicatorRequested (0x80) is not supported (:data:`AVAILABILITY_MASK` = 0x7F). Each
transition to testFailed counts one *occurrence*; the first one since the last clear stores a
*snapshot* (the caller's values: speed, mode, time, input validity). Only the status byte,
occurrence counter and snapshot are persistent (:meth:`DtcMemory.to_dict`); the debounce
counters are RAM and restart at 0, as in a real ECU. An operation cycle is one ECU power-up
(process start) or hard reset (:meth:`DtcMemory.start_operation_cycle`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from enum import IntFlag
from typing import Any

FORMAT_VERSION = 1


class Status(IntFlag):
    """ISO 14229-1 DTC status bits."""

    TEST_FAILED = 0x01
    TEST_FAILED_THIS_OPERATION_CYCLE = 0x02
    PENDING = 0x04
    CONFIRMED = 0x08
    TEST_NOT_COMPLETED_SINCE_LAST_CLEAR = 0x10
    TEST_FAILED_SINCE_LAST_CLEAR = 0x20
    TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE = 0x40


AVAILABILITY_MASK = 0x7F
#: Status of a DTC after ClearDiagnosticInformation (and of a memory that never ran).
CLEARED = (Status.TEST_NOT_COMPLETED_SINCE_LAST_CLEAR
           | Status.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE)


@dataclass(frozen=True, slots=True)
class DtcDef:
    """One DTC: its 3-byte number, a name for people, and its debounce thresholds."""

    number: int
    name: str
    fail_threshold: int = 3
    pass_threshold: int = 3

    def __post_init__(self) -> None:
        if not 0 < self.number <= 0xFFFFFF:
            raise ValueError(f"DTC number must be 3 bytes (got {self.number:#x})")
        if self.fail_threshold < 1 or self.pass_threshold < 1:
            raise ValueError(f"{self.name}: debounce thresholds must be >= 1")


@dataclass(slots=True)
class DtcState:
    """Persistent part (status, occurrences, snapshot) and the RAM debounce counter."""

    status: int = int(CLEARED)
    occurrences: int = 0
    snapshot: dict[str, Any] | None = None
    fdc: int = 0  # fault detection counter (RAM only)


@dataclass
class DtcMemory:
    """Every DTC's state; :meth:`report` is called by the monitor, the rest by the server."""

    defs: tuple[DtcDef, ...]
    states: dict[int, DtcState] = field(default_factory=dict)
    revision: int = 0  # bumped on every change of the persistent part (the store saves it)

    def __post_init__(self) -> None:
        numbers = [d.number for d in self.defs]
        if len(set(numbers)) != len(numbers):
            raise ValueError("duplicate DTC numbers")
        self.by_number = {d.number: d for d in self.defs}
        for n in numbers:
            self.states.setdefault(n, DtcState())

    # -- monitor side ------------------------------------------------------------------------

    def report(self, number: int, failed: bool,
               snapshot: Callable[[], dict[str, Any]] | None = None) -> None:
        """One pre-failed (``failed``) or pre-passed report of DTC ``number``. ``snapshot`` is
        called only when a snapshot is stored (the first failure since the last clear)."""
        d = self.by_number[number]
        s = self.states[number]
        if failed:
            s.fdc = min(max(s.fdc, 0) + 1, d.fail_threshold)
            if s.fdc >= d.fail_threshold:
                self.failed(s, snapshot)
        else:
            s.fdc = max(min(s.fdc, 0) - 1, -d.pass_threshold)
            if s.fdc <= -d.pass_threshold:
                self._passed(s)

    def failed(self, s: DtcState, snapshot: Callable[[], dict[str, Any]] | None) -> None:
        old = s.status
        new = (old | Status.TEST_FAILED | Status.TEST_FAILED_THIS_OPERATION_CYCLE
               | Status.PENDING | Status.CONFIRMED | Status.TEST_FAILED_SINCE_LAST_CLEAR)
        new &= ~(Status.TEST_NOT_COMPLETED_SINCE_LAST_CLEAR
                 | Status.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE)
        if not old & Status.TEST_FAILED:
            s.occurrences = min(s.occurrences + 1, 255)
            if s.snapshot is None and snapshot is not None:
                s.snapshot = dict(snapshot())
            self.revision += 1
        if new != old:
            s.status = int(new)
            self.revision += 1

    def _passed(self, s: DtcState) -> None:
        new = s.status & ~(Status.TEST_FAILED | Status.TEST_NOT_COMPLETED_SINCE_LAST_CLEAR
                           | Status.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE)
        if new != s.status:
            s.status = int(new)
            self.revision += 1

    def start_operation_cycle(self) -> None:
        """Power-up or hard reset: pending clears where the last cycle completed the test
        without a failure; the this-operation-cycle bits restart; debounce restarts."""
        for s in self.states.values():
            st = s.status
            completed_clean = not st & (Status.TEST_FAILED_THIS_OPERATION_CYCLE
                                        | Status.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE)
            if completed_clean:
                st &= ~Status.PENDING
            st = (st & ~Status.TEST_FAILED_THIS_OPERATION_CYCLE) \
                | Status.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE
            if st != s.status:
                s.status = int(st)
                self.revision += 1
            s.fdc = 0

    # -- server side -------------------------------------------------------------------------

    def clear(self) -> None:
        """ClearDiagnosticInformation (group 0xFFFFFF): every DTC back to :data:`CLEARED`."""
        for s in self.states.values():
            s.status, s.occurrences, s.snapshot, s.fdc = int(CLEARED), 0, None, 0
        self.revision += 1

    def matching(self, mask: int) -> list[tuple[int, int]]:
        """(number, status) of every DTC with ``status & mask`` (ISO: mask & availability)."""
        mask &= AVAILABILITY_MASK
        return [(d.number, self.states[d.number].status) for d in self.defs
                if self.states[d.number].status & mask]

    def status(self, number: int) -> int:
        return self.states[number].status

    # -- persistence -------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The persistent part, JSON-ready (DTC numbers as 6-digit hex)."""
        return {"version": FORMAT_VERSION, "dtcs": {
            f"{n:06X}": {"status": s.status, "occurrences": s.occurrences,
                         "snapshot": s.snapshot}
            for n, s in self.states.items()
            if s.status != CLEARED or s.occurrences or s.snapshot is not None}}

    @classmethod
    def from_dict(cls, defs: Iterable[DtcDef], data: Mapping[str, Any]) -> DtcMemory:
        """A memory restored from :meth:`to_dict` output; DTCs this software no longer knows
        are dropped, unknown fields ignored. Raises ValueError on a malformed file."""
        if data.get("version") != FORMAT_VERSION:
            raise ValueError(f"unsupported DTC memory version {data.get('version')!r}")
        mem = cls(tuple(defs))
        for key, entry in dict(data.get("dtcs", {})).items():
            number = int(key, 16)
            if number not in mem.states:
                continue
            status = int(entry["status"])
            occurrences = int(entry.get("occurrences", 0))
            if not 0 <= status <= AVAILABILITY_MASK or not 0 <= occurrences <= 255:
                raise ValueError(f"DTC {key}: status/occurrences out of range")
            snap = entry.get("snapshot")
            mem.states[number] = DtcState(status, occurrences,
                                          dict(snap) if snap is not None else None)
        return mem
