"""`lcacc replay`: a recorded drive's inputs through a fresh ECU, its commands diffed.

openpilot's process_replay idea on a CAN log: the frames the ECU consumes (sensor, V2V, host,
camera, driver frames and, in lock-step, HIL_SYNC) are fed in log order through an
:class:`lcacc_ecu.node.EcuNode` in this process - the node's own cycle, supervision and clock,
not a copy - and the ECU_CMD/ECU_STATUS it sends are compared signal by signal with the
recorded ones (their E2E CRC and alive counter excluded: the counter's phase depends on how
many cycles the recorded ECU ran before the log began).

Two ways to cut the log into ECU cycles:

- lock-step (the log has genuine HIL_SYNC frames): the node's :class:`LockstepClock` reads
  the log as its bus, one cycle per sync; the recorded answer to sync k is the ECU_CMD/
  ECU_STATUS between sync k and sync k+1. The comparison is exact.
- real time (no answered sync: a real-time run or a foreign peer): one cycle per recorded
  ECU_CMD, at its timestamp, on the frames logged since the previous one. Reception times are
  the logger's, not the ECU's: a frame that reached the ECU just after its deadline but
  before it sent the command sits in the wrong cycle, and the cycle times carry the
  commands' jitter (compute time, bus latency). A real-time replay is close, not guaranteed
  exact: on a quiet machine a foreign peer's session replayed identically (200/200), on a
  loaded one half the commands differed slightly; use ``--tolerance``.

Frames with the ECU's own IDs are never fed (the log cannot tell a spoofer from the ECU).
"""

from __future__ import annotations

import gzip
import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from hil.bus.log import open_reader
from lcacc_ecu.can import e2e, secoc
from lcacc_ecu.can.codec import signals_of
from lcacc_ecu.can.contract import ECU_CONSUMED, message_id, sync_decoder
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.clock import LockstepClock, Tick
from lcacc_ecu.core.params import Params
from lcacc_ecu.node import UNSYNCED_STEP, EcuNode

COMPARED = ("ECU_CMD", "ECU_STATUS")


class ReplayError(ValueError):
    """The log cannot be replayed (unreadable, unknown format, no ECU commands in it)."""


def read_log(path: Path) -> list[can.Message]:
    """Every frame of a log python-can reads (.blf .asc .log .trc .csv .mf4, text also .gz)."""
    if not path.is_file():
        raise ReplayError(f"{path}: no such file")
    try:
        with open_reader(path) as reader:
            frames = [m for m in reader if not (m.is_error_frame or m.is_remote_frame)]
            problem = truncation(path, reader)
    except Exception as exc:  # unknown suffix, corrupt file: each reader raises its own kinds
        raise ReplayError(f"{path}: not a readable CAN log ({type(exc).__name__}: {exc})") from exc
    if problem is not None:  # a cut log replays "identical" on what is left: refuse it
        raise ReplayError(f"{path}: truncated: {problem}")
    return frames


def truncation(path: Path, reader: Any) -> str | None:
    """Why the log is cut short, where its format can tell: a BLF smaller than its header's
    file size (or whose writer never filled it in), an ASC without its closing
    ``End TriggerBlock``. Formats without a header or footer (.log, .trc, .csv) cannot tell."""
    name = path.name.lower()
    if isinstance(reader, can.BLFReader) and not name.endswith(".gz"):
        size = path.stat().st_size
        if reader.file_size == 0:
            return "the BLF writer never closed it (no file size in its header)"
        if size < reader.file_size:
            return f"{size} bytes of the {reader.file_size} its header announces"
    if name.endswith((".asc", ".asc.gz")) and \
            b"end triggerblock" not in _tail(path, name.endswith(".gz")).lower():
        return "no 'End TriggerBlock' line at its end"
    return None


def _tail(path: Path, gzipped: bool, size: int = 4096) -> bytes:
    """The last ``size`` bytes of the (uncompressed) file."""
    if gzipped:
        with gzip.open(path, "rb") as fh:
            data = b""
            while chunk := fh.read(1 << 20):
                data = (data + chunk)[-size:]
            return data
    with path.open("rb") as fh:
        fh.seek(0, 2)
        fh.seek(max(0, fh.tell() - size))
        return fh.read()


@dataclass
class Cycle:
    """One ECU cycle: its time and the recorded and replayed frames per compared message."""

    t_s: float
    recorded: dict[str, can.Message] = field(default_factory=dict)
    replayed: dict[str, can.Message] = field(default_factory=dict)


class _LogBus:
    """The log as the ECU's bus: ``recv`` returns the consumed frames in order, ``send``
    files the ECU's frames under the current cycle. Sets ``stop`` at the end of the log."""

    def __init__(self, frames: list[can.Message], stop: threading.Event,
                 cycles: list[Cycle]) -> None:
        self._frames: Iterator[can.Message] = iter(frames)
        self._stop = stop
        self._cycles = cycles
        self._names = {message_id(n): n for n in COMPARED}

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = next(self._frames, None)
        if msg is None:
            self._stop.set()
        return msg

    def send(self, msg: can.Message) -> None:
        name = self._names.get(msg.arbitration_id)
        if name is not None and self._cycles:
            self._cycles[-1].replayed.setdefault(name, msg)

    def shutdown(self) -> None:
        pass


def _step(cmd: Any, msg: can.Message) -> int | None:
    """ECU_CMD.ECU_CMD_STEP of ``msg``; None for a malformed frame."""
    try:
        return int(signals_of(cmd, msg.data, decode_choices=False)["ECU_CMD_STEP"])
    except Exception:
        return None


def _split(frames: list[can.Message]) -> tuple[list[can.Message], list[Cycle], bool]:
    """The frames to feed, the recorded cycles (without replayed frames yet), lock-step?

    An ECU_STATUS belongs to the cycle of the ECU_CMD after it: the ECU sends the command last,
    it closes the cycle (one sender keeps order). Lock-step: an ECU_CMD belongs to the cycle of
    the sync its STEP echoes; real time: each ECU_CMD makes a cycle.
    """
    consumed = {message_id(n) for n in ECU_CONSUMED}
    compared = {message_id(n): n for n in COMPARED}
    sync_id = message_id("HIL_SYNC")
    decode = sync_decoder()
    feed = [m for m in frames if m.arbitration_id in consumed and not m.is_extended_id]
    cmd = load_database().get_message_by_name("ECU_CMD")
    # lock-step: the log has genuine syncs and the recorded ECU answered them (a real-time
    # plant sends syncs too, a real-time ECU answers no step)
    lockstep = any(decode(m) is not None for m in feed if m.arbitration_id == sync_id) and any(
        _step(cmd, m) not in (None, UNSYNCED_STEP) for m in frames
        if m.arbitration_id == cmd.frame_id and not m.is_extended_id)
    cycles: list[Cycle] = []
    steps: list[int] = []
    pending: dict[str, can.Message] = {}  # the frames sent before this cycle's ECU_CMD
    decode = sync_decoder()
    for m in frames:
        if m.is_extended_id:
            continue
        if lockstep and m.arbitration_id == sync_id:
            sync = decode(m)
            if sync is not None:
                cycles.append(Cycle(sync[1]))
                steps.append(sync[0] % 65536)
            continue
        name = compared.get(m.arbitration_id)
        if name is None:
            continue
        if name != "ECU_CMD":
            pending.setdefault(name, m)
            continue
        owner: Cycle | None = None
        if not lockstep:
            cycles.append(Cycle(m.timestamp))
            owner = cycles[-1]
        else:
            step = _step(cmd, m)
            for i in range(len(cycles) - 1, max(-1, len(cycles) - 4), -1):
                if steps[i] == step:
                    owner = cycles[i]
                    break
        if owner is not None:
            owner.recorded.setdefault(name, m)
            for other, frame in pending.items():
                owner.recorded.setdefault(other, frame)
        pending = {}
    return feed, cycles, lockstep


def replay(frames: list[can.Message], params: Params) -> tuple[list[Cycle], bool]:
    """Feed ``frames`` through a fresh ECU; the cycles with recorded and replayed frames."""
    feed, recorded, lockstep = _split(frames)
    if not any(c.recorded for c in recorded):
        raise ReplayError("no ECU_CMD/ECU_STATUS in the log: nothing to compare")
    if not feed:
        raise ReplayError("no frame the ECU consumes in the log: nothing to replay")
    stop = threading.Event()
    cycles: list[Cycle] = []
    bus = _LogBus(feed, stop, cycles)
    if lockstep:
        clock = LockstepClock(sync_decoder(), params.timing.T, master_timeout_s=math.inf)
        node = EcuNode(bus, params, clock)  # type: ignore[arg-type]
        original = node.cycle

        def cycle(tick: Tick) -> None:
            cycles.append(Cycle(tick.t_s))
            original(tick)

        node.cycle = cycle  # type: ignore[method-assign]
        node.run(stop)
        # the n-th sync's recorded answer against the n-th replayed cycle
        for rec, rep in zip(recorded, cycles, strict=False):
            rec.replayed = rep.replayed
        return recorded[:len(cycles)], True
    node = EcuNode(bus, params, clock=None)  # type: ignore[arg-type]
    t0 = frames[0].timestamp
    pending = iter(feed)
    nxt = next(pending, None)
    for i, rec in enumerate(recorded):
        batch = []
        while nxt is not None and nxt.timestamp <= rec.t_s:
            batch.append((nxt, nxt.timestamp - t0))
            nxt = next(pending, None)
        cycles.append(Cycle(rec.t_s - t0))
        node.cycle(Tick(i + 1, rec.t_s - t0, batch))
        rec.replayed = cycles[-1].replayed
        rec.t_s -= t0
    return recorded, False


def diff(cycles: list[Cycle], tolerance: float = 0.0) -> dict[str, Any]:
    """{cycles, commands_compared, commands_identical, max_abs_diff, first_divergence}."""
    db = load_database()
    messages = {n: db.get_message_by_name(n) for n in COMPARED}
    max_abs: dict[str, float] = {}
    compared = identical = missing = 0
    first: dict[str, Any] | None = None
    for c in cycles:
        for name, msg in messages.items():
            rec, rep = c.recorded.get(name), c.replayed.get(name)
            if rec is None and rep is None:
                continue
            if rec is None or rep is None:
                missing += 1
                if first is None:
                    first = {"t_s": round(c.t_s, 6), "signal": name,
                             "recorded": None if rec is None else "frame",
                             "replayed": None if rep is None else "frame"}
                continue
            compared += 1
            a = signals_of(msg, rec.data, decode_choices=False)
            b = signals_of(msg, rep.data, decode_choices=False)
            same = True
            for sig, va in a.items():
                if e2e.is_e2e_signal(msg, sig):
                    continue
                d = abs(float(b[sig]) - float(va))
                key = f"{name}.{sig}"
                max_abs[key] = max(max_abs.get(key, 0.0), d)
                if d > tolerance:
                    same = False
                    if first is None:
                        first = {"t_s": round(c.t_s, 6), "signal": key,
                                 "recorded": va, "replayed": b[sig]}
            identical += same
    return {
        "cycles": len(cycles),
        "commands_compared": compared,
        "commands_identical": identical,
        "commands_missing": missing,
        "tolerance": tolerance,
        "max_abs_diff": {k: round(v, 9) for k, v in sorted(max_abs.items())},
        "first_divergence": first,
        "identical": first is None,
    }


def opened_frames(frames: list[can.Message], key: bytes | None) -> list[can.Message]:
    """The log's frames as the ECU reads them: a secured log (``lcacc run --secoc``) verified
    with the run's ``key`` and its frames unwrapped (a frame that fails is left out, as the
    ECU drops it); a classic log as it is."""
    db = load_database()
    secured = [m for m in frames if m.is_fd and secoc.is_secured(m, db)]
    if not secured:
        return frames
    if key is None:
        raise ReplayError(f"its frames are SecOC-authenticated (lcacc run --secoc): set "
                          f"{secoc.KEY_ENV} to the run's key (its {secoc.KEY_FILE})")
    verifier = secoc.SecOc(key, db)
    opened = [o for m in frames if (o := verifier.open(m)) is not None]
    if verifier.totals()["auth"] == len(secured):
        raise ReplayError(f"no secured frame verifies with the key in {secoc.KEY_ENV}: it is "
                          "not this log's run's key")
    return opened


def replay_log(path: Path, params: Params, tolerance: float = 0.0,
               secoc_key: bytes | None = None) -> dict[str, Any]:
    """Read, replay and diff one log (verified with ``secoc_key`` when it is secured); raises
    :class:`ReplayError` for an unusable log."""
    try:
        frames = opened_frames(read_log(path), secoc_key)
    except ReplayError as exc:
        raise ReplayError(f"{path}: {exc}") from None
    cycles, lockstep = replay(frames, params)
    return {"log": str(path), "lockstep": lockstep, **diff(cycles, tolerance)}
