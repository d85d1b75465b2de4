"""The ECU's two clocks behind one interface: real time on absolute deadlines, or lock-step.

Both turn a bus into a stream of :class:`Tick` s. A tick carries the cycle's time as a value
and the frames received since the previous tick, so the node loop is the same for both:
feed frames -> supervise -> controller step -> send.

- :class:`RealTimeClock`: cycle k starts at ``t0 + k*period`` (absolute deadlines, never
  ``sleep(period)``); frames are received while waiting; lateness and skipped deadlines are
  reported per tick. An ``on_slack(seconds_left)`` hook is offered each cycle's remaining time
  once the cycle's work is done (``--rt`` collects garbage there, ``lcacc_ecu.rt``).
- :class:`LockstepClock`: the plant is the time master; a tick is one HIL sync frame, carrying
  the plant's step counter and simulated time. A master that pauses (debugger, SIGSTOP, an
  overloaded machine) is waited for up to ``master_timeout_s`` (``--lockstep-timeout``), so
  the result never depends on wall time; past it the clock ticks on wall time
  (``step=None``) so supervision can time inputs out and the ECU can command its safe state
  instead of freezing with the last command.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

import can

from lcacc_ecu.can.bus import FrameBus
from lcacc_ecu.process import Stop


@dataclass(slots=True)
class Tick:
    """One controller cycle: its time, what arrived since the last one, how late it started."""

    index: int
    t_s: float
    frames: list[tuple[can.Message, float]] = field(default_factory=list)  # (frame, rx time)
    lateness_s: float = 0.0
    skipped: int = 0  # deadlines passed without a cycle (real time only)
    step: int | None = None  # lock-step counter of the sync frame; None = free-running


class Clock(Protocol):
    """What the ECU node needs from a clock."""

    def ticks(self, bus: FrameBus, stop: Stop) -> Iterator[Tick]: ...


class RealTimeClock:
    """Cycles on absolute deadlines ``t0 + k*period``; receives frames while it waits."""

    def __init__(self, period_s: float, now: Callable[[], float] = time.monotonic,
                 on_slack: Callable[[float], None] | None = None) -> None:
        if period_s <= 0:
            raise ValueError("period_s must be > 0")
        self.period_s = period_s
        self._now = now
        self.on_slack = on_slack

    def ticks(self, bus: FrameBus, stop: Stop) -> Iterator[Tick]:
        now = self._now
        t0 = now()
        k = 1
        frames: list[tuple[can.Message, float]] = []
        while not stop.is_set():
            deadline = t0 + k * self.period_s
            t = now()
            if t < deadline:
                msg = bus.recv(timeout=deadline - t)
                if msg is not None:
                    frames.append((msg, now() - t0))
                continue
            lateness = t - deadline
            skipped = int(lateness // self.period_s)
            yield Tick(k, deadline - t0, frames, lateness, skipped)
            frames = []
            k += 1 + skipped
            if self.on_slack is not None:
                self.on_slack(t0 + k * self.period_s - now())


class LockstepClock:
    """One tick per sync frame from the time master; wall-time ticks if the master is silent.

    ``decode_sync`` returns ``(step, sim_time_s)`` for a sync frame and ``None`` for any other
    frame. Frames before a sync belong to that sync's step (CAN keeps order on one bus).

    Silence: the clock's very first tick is at once, so the ECU announces itself on the bus
    (a lock-step plant starts its syncs on the ECU's first frame: waiting for silence first
    cost every two-process run 0.5 s); without a sync ``silence_timeout_s`` later, or from
    the start of a later ``ticks`` (a reconnected bus), it free-runs at the period. Once the
    master has ticked, a silent master is
    *paused* (debugger, SIGSTOP, an overloaded machine), not gone: the clock waits up to
    ``master_timeout_s`` without ticking, so the run's result does not depend on wall time.
    Past that it free-runs on wall time (``step=None``): supervision times the inputs out and
    the ECU commands its safe state; ``on_master_lost(silent_s)`` is called once per silence.
    """

    def __init__(
        self,
        decode_sync: Callable[[can.Message], tuple[int, float] | None],
        period_s: float,
        silence_timeout_s: float = 0.5,
        now: Callable[[], float] = time.monotonic,
        master_timeout_s: float = 10.0,
        on_master_lost: Callable[[float], None] | None = None,
    ) -> None:
        self._decode_sync = decode_sync
        self.period_s = period_s
        self.silence_timeout_s = silence_timeout_s
        self.master_timeout_s = master_timeout_s
        self.on_master_lost = on_master_lost
        self.master_losses = 0  # silences longer than master_timeout_s
        self.longest_silence_s = 0.0  # the longest wait for a sync once the master had ticked
        self._now = now
        self._announced = False  # the first tick (the ECU's announcement) has happened

    @property
    def syncs_ignored(self) -> int:
        """HIL_SYNC frames the decoder refused (forged, replayed: ECU_DIAG.SYNC_IGNORED)."""
        return getattr(self._decode_sync, "ignored", 0)

    def ticks(self, bus: FrameBus, stop: Stop) -> Iterator[Tick]:
        now = self._now
        frames: list[tuple[can.Message, float]] = []
        index = 0
        last_sim = 0.0
        last_wall = now()
        synced = False  # the master has ticked at least once
        lost = False  # free-running after a silence past master_timeout_s
        # the announcement (once per clock): the plant waits for it before its first sync
        next_free = last_wall if not self._announced else last_wall + self.silence_timeout_s
        while not stop.is_set():
            msg = bus.recv(timeout=max(0.0, min(self.period_s, next_free - now())))
            if msg is not None:
                sync = self._decode_sync(msg)
                if sync is None:
                    frames.append((msg, last_sim))
                    continue
                step, last_sim = sync
                index += 1
                wall = now()
                if synced:
                    self.longest_silence_s = max(self.longest_silence_s, wall - last_wall)
                synced, lost, last_wall = True, False, wall
                next_free = last_wall + self.master_timeout_s
                frames.append((msg, last_sim))  # the sync frame is supervised like any input
                yield Tick(index, last_sim, [(m, last_sim) for m, _ in frames], step=step)
                frames = []
                continue
            t = now()
            if t >= next_free:
                if synced and not lost:
                    lost = True
                    self.master_losses += 1
                    self.longest_silence_s = max(self.longest_silence_s, t - last_wall)
                    if self.on_master_lost is not None:
                        self.on_master_lost(t - last_wall)
                # Master silent: extrapolate simulated time on the wall clock.
                index += 1
                sim = last_sim + (t - last_wall)
                yield Tick(index, sim, [(m, sim) for m, _ in frames])
                frames = []
                # just announced: the master gets silence_timeout_s to start
                next_free = t + (self.period_s if self._announced
                                 else self.silence_timeout_s)
                self._announced = True
