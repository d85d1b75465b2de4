"""Progress of long work on stderr: a bar redrawn in place on a terminal, a line every few
seconds when stderr is a file or a pipe (CI logs, ``| tee``), so no run is silent.

stdout keeps only the results (verdict lines, tables); progress never goes there.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

BAR_WIDTH = 24
LINE_EVERY_S = 5.0  # not a terminal: one line this often
REDRAW_EVERY_S = 0.2  # a terminal: redraw at most this often


class Progress:
    """``[#####.....] label: done / total unit (pct %)``; :meth:`update`, then :meth:`close`.

    ``enabled`` False: nothing is written (``--quiet``)."""

    def __init__(self, label: str, total: float, unit: str = "", enabled: bool = True,
                 stream: TextIO | None = None, every_s: float = LINE_EVERY_S,
                 now: Callable[[], float] = time.monotonic) -> None:
        self.label, self.total, self.unit = label, total, unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = enabled and self.stream.isatty()
        self.every_s = REDRAW_EVERY_S if self.tty else every_s
        self._now = now
        self.started = now()
        self._last = self.started  # the first plain line comes after every_s, not at once
        self._drawn = False
        self.done = 0.0

    def text(self, done: float, note: str = "") -> str:
        """The progress line without the bar (what a log gets); ``note`` names what ``done``
        counts (``simulated``, ``runs``)."""
        pct = 100.0 * min(1.0, done / self.total) if self.total > 0 else 100.0
        unit = f" {self.unit}" if self.unit else ""
        fmt = ".1f" if self.unit == "s" else ".0f"
        wall = self._now() - self.started
        what = f" {note}" if note else ""
        return (f"{self.label}: {done:{fmt}} / {self.total:{fmt}}{unit}{what} ({pct:.0f} %), "
                f"{wall:.0f} s elapsed")

    def update(self, done: float, note: str = "", force: bool = False) -> None:
        """Report ``done`` of ``total``; written when its interval has passed (or ``force``)."""
        self.done = done
        if not self.enabled:
            return
        now = self._now()
        if not force and now - self._last < self.every_s:
            return
        self._last = now
        if self.tty:
            frac = min(1.0, done / self.total) if self.total > 0 else 1.0
            filled = round(frac * BAR_WIDTH)
            bar = "#" * filled + "." * (BAR_WIDTH - filled)
            self.stream.write(f"\r[{bar}] {self.text(done, note)}\x1b[K")
            self._drawn = True
        else:
            self.stream.write(self.text(done, note) + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line on a terminal (a log has whole lines already)."""
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False


class Watch:
    """Polls ``read()`` from a thread and reports it: progress of work that blocks its caller
    (an in-process run's plant loop). Use as a context manager."""

    def __init__(self, progress: Progress, read: Callable[[], float], note: str = "",
                 poll_s: float = REDRAW_EVERY_S) -> None:
        self.progress, self.read, self.note, self.poll_s = progress, read, note, poll_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="progress", daemon=True)

    def _loop(self) -> None:
        while not self._stop.wait(self.poll_s):
            self.progress.update(self.read(), self.note)

    def __enter__(self) -> Watch:
        if self.progress.enabled:
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self.progress.close()
