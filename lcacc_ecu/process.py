"""What every process of the rig needs to stop well: a signal-safe stop flag, the handlers that
set it, and the one-line reason of a disk error. Both command lines (``lcacc``, ``lcacc-ecu``)
and the rig's launcher use them; nothing here imports click or python-can.
"""

from __future__ import annotations

import signal
import time
from typing import Protocol


class Stop(Protocol):
    """What a loop polls to end: :class:`StopFlag` and ``threading.Event`` both are one."""

    def is_set(self) -> bool: ...

    def wait(self, timeout: float | None = None) -> bool: ...


class StopFlag:
    """What loops poll to stop: ``is_set()`` / ``wait()`` like :class:`threading.Event`.

    A signal handler may only *set a flag*: ``Event.set()`` takes a lock, and a second signal
    arriving while the first handler holds it re-enters ``set()`` and deadlocks the process
    (seen with SIGTERM sent to the whole process group). Assigning an attribute is atomic
    and re-entrant, so any number of signals is harmless. ``signum`` is the first signal.
    """

    POLL_S = 0.05

    def __init__(self) -> None:
        self.signum: int | None = None
        self._set = False

    def set(self, signum: int | None = None) -> None:
        if self.signum is None:
            self.signum = signum
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float | None = None) -> bool:
        """Sleep until set or ``timeout`` seconds passed; returns whether it is set."""
        end = None if timeout is None else time.monotonic() + timeout
        while not self._set:
            left = self.POLL_S if end is None else min(self.POLL_S, end - time.monotonic())
            if left <= 0:
                break
            time.sleep(left)
        return self._set

    @property
    def signal_name(self) -> str | None:
        return None if self.signum is None else signal.Signals(self.signum).name


def stop_on_signals() -> StopFlag:
    """A flag set by SIGINT/SIGTERM, so loops finish their cycle and shut down cleanly; the
    handler only assigns attributes (async-signal-safe, re-entrant: repeated signals are fine)."""
    stop = StopFlag()

    def handler(signum: int, _frame: object) -> None:
        stop.set(signum)  # attribute assignments only, no lock

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def disk_error_text(exc: OSError) -> str:
    """'disk full' for ENOSPC/EDQUOT, else the OS's reason."""
    import errno

    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return "disk full"
    return exc.strerror or str(exc)
