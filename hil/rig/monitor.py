"""`lcacc monitor`: live DBC decode of a bus with per-ID rates and ages."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import cantools

from lcacc_ecu.can.dbc import load_database


@dataclass
class IdStats:
    """Per arbitration ID: frame count in the current window, total, last frame and time."""

    count_window: int = 0
    total: int = 0
    last: can.Message | None = None
    last_rx: float = 0.0
    rate_hz: float = 0.0


class BusStatistics(can.Listener):
    """Counts frames per ID; :meth:`roll` turns the window's counts into rates."""

    def __init__(self, now: Callable[[], float] = time.monotonic) -> None:
        self.ids: dict[int, IdStats] = {}
        self._now = now
        self._window_start = now()
        self._lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            st = self.ids.setdefault(msg.arbitration_id, IdStats())
            st.count_window += 1
            st.total += 1
            st.last = msg
            st.last_rx = self._now()

    def roll(self) -> None:
        now = self._now()
        span = max(1e-9, now - self._window_start)
        with self._lock:
            for st in self.ids.values():
                st.rate_hz = st.count_window / span
                st.count_window = 0
        self._window_start = now


def render(stats: BusStatistics, db: cantools.database.Database, now: float) -> str:
    """One table: ID, name, rate, age, decoded signals (or the raw bytes if undecodable)."""
    lines = [f"{'ID':>5}  {'message':<14} {'rate Hz':>8} {'age ms':>8}  signals"]
    for frame_id in sorted(stats.ids):
        st = stats.ids[frame_id]
        msg = st.last
        assert msg is not None
        try:
            dbc_msg = db.get_message_by_frame_id(frame_id)
            name = dbc_msg.name
            values = dbc_msg.decode(msg.data, decode_choices=True)
            text = " ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                            for k, v in values.items())
        except KeyError:
            name, text = "(unknown)", msg.data.hex(" ")
        except Exception as exc:  # a malformed frame is shown, not fatal
            name, text = db.get_message_by_frame_id(frame_id).name, f"undecodable: {exc}"
        age_ms = (now - st.last_rx) * 1e3
        lines.append(f"0x{frame_id:03X}  {name:<14} {st.rate_hz:8.1f} {age_ms:8.0f}  {text}")
    return "\n".join(lines)


def monitor(
    bus: can.BusABC,
    stop: threading.Event,
    duration_s: float | None,
    interval_s: float,
    echo: Callable[[str], None],
    clear: bool = False,
) -> BusStatistics:
    """Print the table every ``interval_s`` until ``stop`` or ``duration_s``."""
    db = load_database()
    stats = BusStatistics()
    notifier = can.Notifier(bus, [stats])
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while not stop.is_set() and (end is None or time.monotonic() < end):
            wait = interval_s if end is None else min(interval_s, max(0.0, end - time.monotonic()))
            stop.wait(wait)
            stats.roll()
            table = render(stats, db, time.monotonic())
            echo(("\x1b[2J\x1b[H" if clear else "") + table + "\n")
    finally:
        notifier.stop()
    return stats
