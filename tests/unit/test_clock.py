"""Clocks: absolute deadlines, lateness and skipped cycles; lock-step ticks per sync frame."""

from __future__ import annotations

import itertools
import threading

import can
import pytest

from lcacc_ecu.clock import LockstepClock, RealTimeClock

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)


class FakeTime:
    """A monotonic clock that only moves when told to."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class ScriptedBus:
    """recv() advances fake time by the timeout (no traffic) or delivers scripted frames."""

    def __init__(self, clock: FakeTime, frames_at: dict[float, can.Message] | None = None):
        self.clock = clock
        self.frames_at = dict(frames_at or {})

    def recv(self, timeout: float | None = None) -> can.Message | None:
        start = self.clock.t
        due = sorted(t for t in self.frames_at if start <= t < start + (timeout or 0))
        if due:
            self.clock.t = due[0]
            return self.frames_at.pop(due[0])
        self.clock.t = start + (timeout or 0)
        return None


def take(it, n):
    return list(itertools.islice(it, n))


def test_realtime_ticks_on_absolute_deadlines_without_drift():
    now = FakeTime()
    clock = RealTimeClock(0.05, now=now)
    ticks = take(clock.ticks(ScriptedBus(now), threading.Event()), 5)
    assert [t.index for t in ticks] == [1, 2, 3, 4, 5]
    assert [t.t_s for t in ticks] == pytest.approx([0.05, 0.10, 0.15, 0.20, 0.25])
    assert all(t.lateness_s == pytest.approx(0.0) and t.skipped == 0 for t in ticks)


def test_realtime_overrun_reports_lateness_and_skips_missed_deadlines():
    now = FakeTime()
    clock = RealTimeClock(0.05, now=now)
    it = clock.ticks(ScriptedBus(now), threading.Event())
    first = next(it)
    now.t += 0.12  # the cycle's work took 120 ms: deadlines at 0.10 and 0.15 are missed
    late = next(it)
    assert first.t_s == pytest.approx(0.05)
    assert late.index == 2 and late.t_s == pytest.approx(0.10)
    assert late.lateness_s == pytest.approx(0.07)
    assert late.skipped == 1
    nxt = next(it)
    assert nxt.index == 4 and nxt.t_s == pytest.approx(0.20)  # back on the original grid


def test_realtime_collects_frames_received_while_waiting():
    now = FakeTime()
    msg = can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False)
    bus = ScriptedBus(now, {100.02: msg})
    tick = next(RealTimeClock(0.05, now=now).ticks(bus, threading.Event()))
    assert [(m.arbitration_id, t) for m, t in tick.frames] == [(0x123, pytest.approx(0.02))]


def _sync(step: int, t_ms: int) -> can.Message:
    return can.Message(arbitration_id=0x7F0, data=step.to_bytes(4, "little") +
                       t_ms.to_bytes(4, "little"), is_extended_id=False)


def _decode_sync(msg: can.Message) -> tuple[int, float] | None:
    if msg.arbitration_id != 0x7F0:
        return None
    return int.from_bytes(msg.data[:4], "little"), int.from_bytes(msg.data[4:], "little") / 1e3


def test_lockstep_one_tick_per_sync_with_preceding_frames_at_sim_time():
    channel = "test-lockstep-clock"
    with can.Bus(interface="virtual", channel=channel) as master, \
            can.Bus(interface="virtual", channel=channel) as ecu:
        sensor = can.Message(arbitration_id=0x100, data=b"\x00", is_extended_id=False)
        master.send(sensor)
        master.send(_sync(7, 350))
        master.send(_sync(8, 400))
        it = LockstepClock(_decode_sync, 0.05).ticks(ecu, threading.Event())
        a, b = next(it), next(it)
    assert (a.step, a.t_s) == (7, pytest.approx(0.35))
    assert [(m.arbitration_id, t) for m, t in a.frames] == [
        (0x100, pytest.approx(0.35)), (0x7F0, pytest.approx(0.35))]
    assert (b.step, b.t_s) == (8, pytest.approx(0.40))
    assert [m.arbitration_id for m, _ in b.frames] == [0x7F0]


def test_lockstep_free_runs_on_wall_time_when_master_is_silent():
    """The first tick is at once (the ECU announces itself: the plant waits for that frame);
    the master then gets the silence timeout before the clock free-runs at the period. A later
    ``ticks`` (a reconnected bus) does not announce again: it waits the timeout first."""
    now = FakeTime()
    clock = LockstepClock(_decode_sync, 0.05, silence_timeout_s=0.5, now=now)
    it = clock.ticks(ScriptedBus(now), threading.Event())
    announce, first, second = next(it), next(it), next(it)
    assert announce.step is None and announce.t_s == pytest.approx(0.0)
    assert first.step is None and first.t_s == pytest.approx(0.5)
    assert second.step is None and second.t_s == pytest.approx(0.55)
    again = next(clock.ticks(ScriptedBus(now), threading.Event()))
    assert again.step is None and again.t_s == pytest.approx(0.5)


def test_stop_event_ends_iteration():
    now = FakeTime()
    stop = threading.Event()
    stop.set()
    assert take(RealTimeClock(0.05, now=now).ticks(ScriptedBus(now), stop), 3) == []
