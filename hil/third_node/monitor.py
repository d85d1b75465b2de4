"""`lcacc monitor`: live DBC decode of a bus, one row per message (per page if multiplexed).

Per row: the rate against the DBC cycle time (``!`` when more than ``RATE_TOLERANCE`` off),
the age of the last frame, the E2E CRC and alive-counter errors seen (counted by the ECU's own
:class:`~lcacc_ecu.can.supervision.Supervisor`), and the last decoded values.

Time base of the rates: a lock-step run goes faster than real time, so while genuine HIL_SYNC
frames arrive, rates are per *simulated* second (the SIM_TIME advanced in the window) - the
cycle times of the DBC are simulated time there; without syncs they are per wall second.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import cantools

from lcacc_ecu.can.codec import signals_of
from lcacc_ecu.can.contract import sync_decoder
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.names import field_name
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.process import Stop

RATE_TOLERANCE = 0.2  # flag a rate more than 20 % off the DBC cycle time


@dataclass
class RowStats:
    """Per message, or per page of a multiplexed message: window count, total, last frame."""

    count_window: int = 0
    total: int = 0
    last: can.Message | None = None
    last_rx: float = 0.0
    rate_hz: float = 0.0


Key = tuple[int, int | None]  # (arbitration ID, page of a multiplexed message or None)


class BusStatistics(can.Listener):
    """Counts frames per row; :meth:`roll` turns the window's counts into rates."""

    def __init__(self, db: cantools.database.Database | None = None,
                 now: Callable[[], float] = time.monotonic) -> None:
        self.db = db or load_database()
        self.rows: dict[Key, RowStats] = {}
        self.supervisor = Supervisor([m.name for m in self.db.messages], db=self.db)
        self._mux = {m.frame_id: _multiplexer(m) for m in self.db.messages}
        self._now = now
        self._window_start = now()
        self._sync = sync_decoder()
        self._sim: float | None = None  # latest genuine SIM_TIME
        self._sim_start: float | None = None  # SIM_TIME at the start of the window
        self.time_base = "wall"
        self._lock = threading.Lock()

    def key(self, msg: can.Message) -> Key:
        mux = self._mux.get(msg.arbitration_id)
        if mux is None or msg.is_extended_id:
            return (msg.arbitration_id, None)
        start, length = mux
        raw = int.from_bytes(bytes(msg.data).ljust(8, b"\0"), "little")
        return (msg.arbitration_id, (raw >> start) & ((1 << length) - 1))

    def on_message_received(self, msg: can.Message) -> None:
        now = self._now()
        with self._lock:
            st = self.rows.setdefault(self.key(msg), RowStats())
            st.count_window += 1
            st.total += 1
            st.last = msg
            st.last_rx = now
            self.supervisor.feed(msg, now)
            sync = self._sync(msg)
            if sync is not None:
                self._sim = sync[1]
                if self._sim_start is None:
                    self._sim_start = self._sim

    def roll(self) -> None:
        now = self._now()
        with self._lock:
            span = now - self._window_start
            self.time_base = "wall"
            if self._sim is not None and self._sim_start is not None \
                    and self._sim > self._sim_start:
                span = self._sim - self._sim_start
                self.time_base = "simulated"
            span = max(1e-9, span)
            for st in self.rows.values():
                st.rate_hz = st.count_window / span
                st.count_window = 0
            self._sim_start = self._sim
        self._window_start = now

    def e2e_errors(self, name: str) -> tuple[int, int]:
        """(CRC errors, alive-counter errors) seen on message ``name``."""
        counts = self.supervisor.counters.get(name, {})
        return counts.get("crc", 0), counts.get("counter", 0)


def _show(value: object) -> str:
    return f"{value:.3g}" if isinstance(value, float) else f"{value}"


def _multiplexer(message: cantools.database.can.Message) -> tuple[int, int] | None:
    """(start bit, length) of a little-endian multiplexer signal, None if not multiplexed."""
    for sig in message.signals:
        if sig.is_multiplexer and sig.byte_order == "little_endian":
            return sig.start, sig.length
    return None


def expected_hz(message: cantools.database.can.Message) -> float | None:
    """Frames per second of a row of ``message`` by its DBC cycle time (per page if
    multiplexed: each page is sent once per cycle); None for an event message."""
    return 1000.0 / message.cycle_time if message.cycle_time else None


def rate_flag(rate_hz: float, want_hz: float | None) -> str:
    """'!' when the rate is more than RATE_TOLERANCE off the DBC's, else ''."""
    if want_hz is None:
        return ""
    return "!" if abs(rate_hz - want_hz) > RATE_TOLERANCE * want_hz else ""


def render(stats: BusStatistics, now: float) -> str:
    """One table: ID, message[page], rate vs DBC, age, E2E errors, decoded signals."""
    db = stats.db
    lines = [f"rates per {stats.time_base} second; ! = more than "
             f"{RATE_TOLERANCE:.0%} off the DBC cycle time",
             f"{'ID':>5}  {'message':<18} {'rate Hz':>8} {'dbc Hz':>6} {'':1} {'age ms':>7} "
             f"{'crc':>4} {'cnt':>4}  signals"]
    for key in sorted(stats.rows, key=lambda k: (k[0], -1 if k[1] is None else k[1])):
        frame_id, page = key
        st = stats.rows[key]
        msg = st.last
        assert msg is not None
        want = None
        crc = cnt = "-"
        try:
            dbc_msg = db.get_message_by_frame_id(frame_id)
        except KeyError:
            name, text = "(unknown)", msg.data.hex(" ")
        else:
            name = dbc_msg.name
            want = expected_hz(dbc_msg)
            c, k = stats.e2e_errors(name)
            crc, cnt = str(c), str(k)
            try:
                values = signals_of(dbc_msg, msg.data, decode_choices=True)
                # fields, not OBJ_LO_GAP: the row already names the message
                text = " ".join(f"{field_name(dbc_msg, k)}={_show(v)}" for k, v in values.items())
            except Exception as exc:  # a malformed frame is shown, not fatal
                text = f"undecodable: {exc}"
            if page is not None:
                name = f"{name}[{page}]"
        age_ms = (now - st.last_rx) * 1e3
        want_text = f"{want:6.1f}" if want else f"{'-':>6}"
        lines.append(f"0x{frame_id:03X}  {name:<18} {st.rate_hz:8.1f} {want_text} "
                     f"{rate_flag(st.rate_hz, want):1} {age_ms:7.0f} {crc:>4} {cnt:>4}  {text}")
    return "\n".join(lines)


def monitor(
    bus: can.BusABC,
    stop: Stop,
    duration_s: float | None,
    interval_s: float,
    echo: Callable[[str], None],
    clear: bool = False,
) -> BusStatistics:
    """Print the table every ``interval_s`` until ``stop`` or ``duration_s``."""
    stats = BusStatistics()
    notifier = can.Notifier(bus, [stats])
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while not stop.is_set() and (end is None or time.monotonic() < end):
            wait = interval_s if end is None else min(interval_s, max(0.0, end - time.monotonic()))
            stop.wait(wait)
            stats.roll()
            table = render(stats, time.monotonic())
            echo(("\x1b[2J\x1b[H" if clear else "") + table + "\n")
    finally:
        notifier.stop()
    return stats
