"""Bus logs of a run in the formats CAN tools read, stamped in simulated time in lock-step.

`lcacc run` logs every frame on its bus to ``bus.blf`` and to each ``--log FILE``; python-can's
:func:`can.Logger` picks the writer from the extension (.blf .asc .log .trc .csv, .mf4 with
the optional ``asammdf``; the text formats also as ``.gz``).

Timestamps: in real time the wall clock of reception. In lock-step the run's start on the wall
clock (``epoch_s``, summary.json ``bus_log.epoch_s``) plus the drive's simulated time
(HIL_SYNC.SIM_TIME): every tool's time axis and file header show when the run happened
(stamped at 1970 + t_s, can-utils' log2asc repeated its header and asammdf put the axis at
-1.8e9 s), ``python -m can.player`` replays a lock-step log at the drive's pace, and a frame's
time minus ``epoch_s`` is the trace's ``t_s``: the plant sends step k's sensor frames, then
sync k; the ECU answers sync k. A frame between sync k and sync k+1 therefore belongs to step k
(the ECU's answer) until the first frame the plant sends for step k+1, and from there on to
step k+1. Frames are held until the next sync decides (one step at most) and written in bus
order, so times never go back. Only genuine syncs count (the ECU's own sync guard).

Channel and direction: every frame carries the bus's channel (a SocketCAN device name, else
``can0``: channel 1 in BLF/ASC). The log is written from the rig's side of the bus: frames
with an ID the rig (plant, injector) transmits are ``Tx``, the ECU's and anyone else's ``Rx``,
in the formats that have a direction field (BLF, ASC, TRC, canutils .log). The direction is
decided by ID: no interface tells which process sent a frame.
"""

from __future__ import annotations

import gzip
import importlib.util
from collections.abc import Iterable
from pathlib import Path

import can
from can.io.generic import TextIOMessageReader, TextIOMessageWriter

from lcacc_ecu.can.contract import ECU_CONSUMED, message_id, sync_decoder

#: Formats --log accepts (python-can writers); the text ones also with a .gz suffix.
LOG_SUFFIXES = (".blf", ".asc", ".log", ".trc", ".csv", ".mf4")
_NO_GZIP = (".blf", ".mf4")
#: What the rig sends: everything the ECU consumes (plant sensors, HIL_SYNC) and HIL_INJECT.
RIG_SENT = frozenset(message_id(n) for n in (*ECU_CONSUMED, "HIL_INJECT"))
_PLANT_STEP = frozenset(message_id(n) for n in ECU_CONSUMED)


class LogFormatError(ValueError):
    """A --log file name whose format no writer supports (or whose writer is not installed)."""


def log_format(path: Path) -> str:
    """The format suffix of ``path`` ('.asc' for 'x.asc.gz'); raises :class:`LogFormatError`."""
    suffixes = [s.lower() for s in path.suffixes]
    gz = bool(suffixes) and suffixes[-1] == ".gz"
    fmt = suffixes[-2] if gz and len(suffixes) >= 2 else (suffixes[-1] if suffixes else "")
    if fmt not in LOG_SUFFIXES or (gz and fmt in _NO_GZIP):
        shown = "".join(path.suffixes) or "(none)"
        raise LogFormatError(f"--log {path}: unknown log format {shown}; use one of "
                             f"{' '.join(LOG_SUFFIXES)} (text formats also .gz)")
    if fmt == ".mf4" and importlib.util.find_spec("asammdf") is None:
        raise LogFormatError(f"--log {path}: MF4 needs asammdf: pip install 'lcacc-hil[mf4]'")
    return fmt


def open_writer(path: Path) -> can.Listener:
    """python-can's writer for ``path`` by its extension; ``NAME.x.asc.gz`` works too (python-can
    alone takes a .gz name with exactly two suffixes)."""
    fmt = log_format(path)
    if path.suffix.lower() != ".gz":
        return can.Logger(path)
    from can.io.logger import MESSAGE_WRITERS

    writer = MESSAGE_WRITERS[fmt]
    mode = "wt" if issubclass(writer, TextIOMessageWriter) else "wb"
    return writer(file=gzip.open(path, mode))  # type: ignore[arg-type]  # takes a file object


def open_reader(path: Path) -> can.io.generic.MessageReader:
    """python-can's reader for ``path`` by its extension, ``NAME.x.asc.gz`` included."""
    if path.suffix.lower() != ".gz" or len(path.suffixes) == 2:
        return can.LogReader(path)
    from can.io.player import MESSAGE_READERS

    fmt = path.suffixes[-2].lower()
    if fmt not in MESSAGE_READERS:
        raise ValueError(f"No read support for unknown log format {''.join(path.suffixes)}")
    reader = MESSAGE_READERS[fmt]
    mode = "rt" if issubclass(reader, TextIOMessageReader) else "rb"
    return reader(gzip.open(path, mode))  # type: ignore[arg-type]  # takes a file object


def channel_name(interface: str | None, channel: str | None) -> str:
    """The channel frames are logged on: the SocketCAN device, else ``can0``."""
    if interface == "socketcan" and channel:
        return str(channel)
    return "can0"


class BusLog(can.Listener):
    """Writes every received frame to each writer, restamped (module docstring)."""

    def __init__(self, paths: Iterable[Path], *, lockstep: bool, channel: str = "can0",
                 epoch_s: float = 0.0) -> None:
        self.writers: list[can.Listener] = []
        try:
            for path in paths:
                self.writers.append(open_writer(path))
        except BaseException:
            self.stop()
            raise
        self.lockstep = lockstep
        self.channel = channel
        self.epoch_s = epoch_s  # lock-step: a frame's time is epoch_s + simulated time
        self._decode_sync = sync_decoder()
        self._held: list[can.Message] = []
        self._sync_t: float | None = None  # simulated time of the last genuine sync

    def on_message_received(self, msg: can.Message) -> None:
        # restamped in place, not copied (a copy costs more than the BLF write): the other
        # listeners of the launcher's notifier read only IDs and payloads
        out = msg
        out.channel = self.channel
        out.is_rx = msg.arbitration_id not in RIG_SENT or msg.is_extended_id
        if not self.lockstep:
            self._write(out)
            return
        sync = self._decode_sync(msg)
        if sync is None:
            self._held.append(out)
            return
        t = self.epoch_s + sync[1]
        stamp = t if self._sync_t is None else self._sync_t
        for held in self._held:
            if held.arbitration_id in _PLANT_STEP and not held.is_extended_id:
                stamp = t  # the plant's frames of the new step: from here on, step k+1
            held.timestamp = stamp
            self._write(held)
        self._held = []
        out.timestamp = self._sync_t = t
        self._write(out)

    def _write(self, msg: can.Message) -> None:
        for writer in self.writers:
            writer.on_message_received(msg)

    def stop(self) -> None:
        """Write the frames after the last sync (stamped with its time) and close the files."""
        for held in self._held:
            held.timestamp = self._sync_t if self._sync_t is not None else self.epoch_s
            self._write(held)
        self._held = []
        for writer in self.writers:
            writer.stop()
