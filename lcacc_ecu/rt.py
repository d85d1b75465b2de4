"""Real-time settings of a node process (``--rt``): SCHED_FIFO, locked memory, CPU, gc.

Real HIL rigs run their nodes under a real-time policy with locked memory; a normal process on
a loaded machine wakes up to tens of milliseconds late (docs/realtime.md). :func:`apply` asks
the kernel, for the calling thread (threads started later inherit it), for

- ``SCHED_FIFO`` at the requested priority (the ECU 50 by default, the plant one below),
- ``mlockall(MCL_CURRENT | MCL_FUTURE)`` (no page fault in the loop),
- the CPU affinity of ``--cpu N`` (also without ``--rt``).

Where a setting is not permitted (no CAP_SYS_NICE, RLIMIT_RTPRIO 0, a container) the node runs
normally: :func:`apply` says so once, with the fix, and the report records why
(``fallback_reason``). :class:`SlackGc` is the garbage collector's part: after start-up the
heap is frozen (``gc.freeze``) and automatic collection is off; the clock offers each cycle's
slack and a collection runs there only when the allocation counters are past Python's own
thresholds and the slack is long enough, so a collection never delays a deadline and memory
stays bounded as with the default collector.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

DEFAULT_PRIORITY = 50  # the ECU's; the plant runs one below
MCL_CURRENT, MCL_FUTURE = 1, 2
#: A collection starts only with at least this much of the cycle left (young collections of a
#: frozen heap take well under 1 ms here).
GC_MIN_SLACK_S = 0.010
FIX_HINT = ("to allow it, give the interpreter the capabilities "
            "(setcap cap_sys_nice,cap_ipc_lock+ep on the real python binary) or the user a "
            "real-time limit (/etc/security/limits.conf: 'USER - rtprio 99' and "
            "'USER - memlock unlimited', then log in again)")


class RtError(ValueError):
    """A real-time request that cannot work (a CPU the process may not use, a bad priority)."""


@dataclass(frozen=True)
class RtRequest:
    """What the command line asked for: ``rt`` (policy, memory, gc) and/or a CPU."""

    rt: bool = False
    priority: int = DEFAULT_PRIORITY
    cpu: int | None = None


@dataclass
class SlackGc:
    """Garbage collection only in a cycle's slack (module docstring)."""

    min_slack_s: float = GC_MIN_SLACK_S
    collections: int = 0
    max_ms: float = 0.0
    active: bool = False
    _thresholds: tuple[int, ...] = (700, 10, 10)

    def start(self) -> None:
        """After start-up: collect once, freeze what survived, stop automatic collection."""
        self._thresholds = gc.get_threshold()
        gc.collect()
        gc.freeze()
        gc.disable()
        self.active = True

    def stop(self) -> None:
        if self.active:
            gc.unfreeze()
            gc.enable()
            self.active = False

    def slack(self, left_s: float) -> None:
        """Called by the clock with the time left before the next deadline."""
        if not self.active or left_s < self.min_slack_s:
            return
        counts = gc.get_count()
        generation = -1
        for g in range(3):  # the oldest generation whose counter passed its threshold
            if counts[g] >= self._thresholds[g] > 0:
                generation = g
        if generation < 0:
            return
        started = time.perf_counter()
        gc.collect(generation)
        self.collections += 1
        self.max_ms = max(self.max_ms, (time.perf_counter() - started) * 1e3)

    def report(self) -> dict[str, Any]:
        if not self.active and not self.collections:
            return {"mode": "default"}
        return {"mode": "frozen, collected in slack", "collections": self.collections,
                "max_ms": round(self.max_ms, 3)}


@dataclass
class RtState:
    """What the node actually runs with (read back from the kernel where it can be)."""

    policy: str = "SCHED_OTHER"
    priority: int = 0
    memory_locked: bool = False
    cpu: int | None = None
    fallback_reason: str | None = None
    gc: SlackGc = field(default_factory=SlackGc)

    def as_dict(self) -> dict[str, Any]:
        return {"policy": self.policy, "priority": self.priority,
                "memory_locked": self.memory_locked, "cpu": self.cpu, "gc": self.gc.report(),
                "fallback_reason": self.fallback_reason}


def check(request: RtRequest) -> None:
    """Raise :class:`RtError` for a request that is wrong whatever the permissions."""
    if not 1 <= request.priority <= 99:
        raise RtError(f"--rt-priority {request.priority}: SCHED_FIFO priorities are 1..99")
    if request.cpu is not None:
        allowed = sorted(os.sched_getaffinity(0))
        if request.cpu not in allowed:
            raise RtError(f"--cpu {request.cpu}: this process may run on CPUs "
                          f"{','.join(map(str, allowed))} only")


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def _why(exc: OSError) -> str:
    return errno.errorcode.get(exc.errno or 0, str(exc.errno))


def apply(request: RtRequest, log: Callable[[str], None], who: str = "node") -> RtState:
    """Apply ``request`` to the calling thread; refusals fall back (logged once, recorded)."""
    check(request)
    state = RtState()
    if request.cpu is not None:
        os.sched_setaffinity(0, {request.cpu})
        state.cpu = request.cpu
    if not request.rt:
        return state
    refused: list[str] = []
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(request.priority))
    except OSError as exc:
        refused.append(f"SCHED_FIFO {request.priority} refused ({_why(exc)})")
    if _libc().mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        refused.append(f"mlockall refused ({errno.errorcode.get(ctypes.get_errno(), '?')})")
    else:
        state.memory_locked = True
    policy = os.sched_getscheduler(0)
    state.policy = "SCHED_FIFO" if policy == os.SCHED_FIFO else "SCHED_OTHER"
    state.priority = os.sched_getparam(0).sched_priority
    if refused:
        state.fallback_reason = "; ".join(refused)
        log(f"{who}: --rt: {state.fallback_reason}: running with "
            f"{'normal scheduling' if state.policy != 'SCHED_FIFO' else 'unlocked memory'}; "
            f"{FIX_HINT}")
    return state


def revert(state: RtState) -> None:
    """Back to normal scheduling, unlocked memory and the default collector (rt-check)."""
    state.gc.stop()
    if state.policy == "SCHED_FIFO":
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    if state.memory_locked:
        _libc().munlockall()
