"""Receive supervision of consumed messages (after opendbc's CANParser and the panda model).

Every received frame of a consumed message passes, in this order:

1. **dlc**: the data length must equal the DBC length;
2. **crc**: E2E profile 2 CRC with the message's data ID (protected messages);
3. **counter**: alive-counter sequence (protected *cyclic* messages), ``delta = (c - last) % 16``:
   ``delta == 1`` is in sequence; ``delta == 0`` is a repeat and is rejected; a jump of
   ``2 .. 1 + max_lost_frames`` (default 2 lost frames, so delta 2 or 3) is *tolerated*: the frame
   is applied and the missed frames are added to :attr:`Supervisor.lost_frames`, as opendbc
   tolerates a few lost frames; a larger jump is rejected and the counter re-synchronises on it,
   so the next in-sequence frame passes. After a timeout (or before the first frame) any counter
   value is accepted as the new reference. Event messages (no cycle time, e.g. HIL_INJECT from a
   short-lived injector process) get no counter check, only the CRC;
4. **range**: every raw signal value must lie in its DBC ``[min, max]`` (enum signals included);
   a multiplexer value the DBC does not define counts as range too.

A frame failing any check is *not applied* and counted under that kind. Frames whose ID is not
consumed (or that are extended, remote or error frames) are ignored and counted as **unknown**.
A cyclic message **times out** when no good frame arrived for ``timeout_cycles`` times its
``GenMsgCycleTime``; the default 2.5 tolerates one lost frame plus jitter but flags two lost
frames in a row (at 50 ms: invalid after 125 ms). Each timeout is counted once.

**Validity** of a message = received, not timed out, and enough good frames in a row: the first
good frame makes a message valid at start-up (there is nothing to distrust yet); after any
rejection or timeout it takes ``recover_frames`` (default 2) consecutive good frames again,
because 2 is the least number for which the recovered stream's counter has itself been checked.

**E2E state machine** (AUTOSAR E2E_SM, opendbc/panda's "too many bad counters"): besides the
per-frame rule above, each protected message keeps a sliding window of its last
``window_frames`` (M, default 10) received frames, each marked good or bad (crc, counter, dlc).
``window_errors`` (N, default 3) bad frames within that window make the message *invalid* (an
E2E trip, counted in :attr:`Supervisor.e2e_trips`) until the window holds fewer than N errors
again *and* ``recover_frames`` good frames came in a row. M = 10 frames is 0.5 s at the
contract's 50 ms: a single corrupted or lost frame (noise, a scheduling hiccup) and even two
within half a second stay tolerated as before, so the trip does not change the outcome of an
isolated fault; three in half a second are no longer noise on a bus whose frames are CRC-checked
by CAN itself: a second sender (a replay in counter order interleaved with the real stream, a
spoofer) or a flood. panda and opendbc use 5 bad counters on a leaky count (MAX_WRONG_COUNTERS);
3 in 10 is stricter because our streams are 50 ms, not 10 ms, and the ECU must react within the
driver's reaction time. Repeated (delta 0) and stale or out-of-window counters are errors.

Time enters as a value: the caller passes ``now_s`` (wall clock in real time, simulated time in
lock-step). Nothing here reads a clock.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import can
from cantools.database.can import Database

from lcacc_ecu.can import e2e
from lcacc_ecu.can.codec import (
    MessageSpec,
    checked_physical,
    decode_raw,
    message_specs,
    unpack_checked,
)

KINDS: tuple[str, ...] = ("crc", "counter", "dlc", "range", "timeout", "unknown")
WINDOW_FRAMES = 10  # M: the E2E state machine's window (0.5 s at 50 ms), see the docstring
WINDOW_ERRORS = 3  # N: bad frames within the window that make a message invalid
_WINDOWED = frozenset({"crc", "counter", "dlc"})


@dataclass(frozen=True, slots=True)
class Received:
    """Latest accepted values of one message with their validity and age (``inf``: never)."""

    values: Mapping[str, float]
    valid: bool
    age_s: float


@dataclass(slots=True)
class _State:
    spec: MessageSpec
    timeout_s: float | None
    values: dict[str, float] = field(default_factory=dict)
    last_rx_s: float | None = None
    last_counter: int | None = None
    streak: int = 0
    needed: int = 1
    timed_out: bool = False
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))
    lost: int = 0
    window: deque[bool] = field(default_factory=deque)  # True = a bad frame (E2E state machine)
    window_bad: int = 0  # bad frames in ``window``
    tripped: bool = False  # N bad frames within the window: invalid until it clears
    trips: int = 0


class Supervisor:
    """Checks, counts and stores the consumed messages of one node.

    ``consumed``: message names to accept; ``timeout_cycles``: timeout as a multiple of each
    message's cycle time; ``recover_frames``: good frames in a row needed after a fault;
    ``max_lost_frames``: largest tolerated counter gap (frames lost in between).
    """

    def __init__(
        self,
        consumed: Iterable[str],
        timeout_cycles: float = 2.5,
        db: Database | None = None,
        *,
        recover_frames: int = 2,
        max_lost_frames: int = 2,
        window_frames: int = WINDOW_FRAMES,
        window_errors: int = WINDOW_ERRORS,
    ) -> None:
        if not timeout_cycles > 1.0:
            raise ValueError(f"timeout_cycles must be > 1 (got {timeout_cycles!r})")
        if recover_frames < 1:
            raise ValueError(f"recover_frames must be >= 1 (got {recover_frames!r})")
        if not 0 <= max_lost_frames <= e2e.COUNTER_MODULO - 3:
            raise ValueError(f"max_lost_frames must be in 0..13 (got {max_lost_frames!r})")
        if not 1 <= window_errors <= window_frames:
            raise ValueError(f"need 1 <= window_errors <= window_frames (got {window_errors!r}, "
                             f"{window_frames!r})")
        self._window_frames = window_frames
        self._window_errors = window_errors
        specs = message_specs(db)
        by_name = {s.name: s for s in specs.values()}
        self._states: dict[int, _State] = {}
        self._by_name: dict[str, _State] = {}
        for name in consumed:
            if name not in by_name:
                raise KeyError(f"unknown message {name!r}")
            spec = by_name[name]
            timeout = None if spec.cycle_s is None else timeout_cycles * spec.cycle_s
            state = _State(spec, timeout)
            self._states[spec.frame_id] = state
            self._by_name[name] = state
        self._recover = recover_frames
        self._max_delta = 1 + max_lost_frames
        self._unknown: dict[int, int] = {}
        self.timeout_cycles = timeout_cycles

    @property
    def consumed(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    # -- receiving -------------------------------------------------------------------------

    def feed(self, msg: can.Message, now_s: float) -> bool:
        """Check one received frame; apply it and return True if it passed every check."""
        state = self._states.get(msg.arbitration_id)
        if state is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            self._unknown[msg.arbitration_id] = self._unknown.get(msg.arbitration_id, 0) + 1
            return False
        self._check_timeout(state, now_s)
        spec = state.spec
        if len(msg.data) != spec.length:
            return self._reject(state, "dlc")
        data = bytes(msg.data)
        if spec.protected:
            if spec.data_id is not None:
                crc_ok = e2e.crc_ok_id(data, spec.data_id)
            else:
                crc_ok = e2e.crc_ok(data, spec.message)
            if not crc_ok:
                return self._reject(state, "crc")
            if spec.cycle_s is not None and not self._counter_ok(state, e2e.counter_of(data)):
                return False
        if spec.checked is not None:  # a plain message: unpacked and checked in one pass
            physical = unpack_checked(spec, data)
        else:
            try:
                raw = decode_raw(spec, data)
            except Exception:  # an undefined multiplexer value: the frame carries nothing
                return self._reject(state, "range")
            physical = checked_physical(spec, raw)
        if physical is None:
            return self._reject(state, "range")
        if spec.protected:
            self._window(state, False)
        # a new dict, never one mutated: get() hands the last one out without a copy; a
        # plain frame carries every signal, a page of a multiplexed one only its own
        state.values = physical if spec.checked is not None else {**state.values, **physical}
        state.last_rx_s = now_s
        state.timed_out = False
        state.streak += 1
        return True

    def _counter_ok(self, state: _State, counter: int) -> bool:
        last = state.last_counter
        if last is None:
            state.last_counter = counter
            return True
        delta = (counter - last) % e2e.COUNTER_MODULO
        if delta == 1:
            state.last_counter = counter
            return True
        if delta == 0:
            self._reject(state, "counter")
            return False
        if delta <= self._max_delta:
            state.lost += delta - 1
            state.last_counter = counter
            return True
        state.last_counter = counter  # re-synchronise: the next in-sequence frame passes
        self._reject(state, "counter")
        return False

    def _reject(self, state: _State, kind: str) -> bool:
        state.counts[kind] += 1
        state.streak = 0
        state.needed = self._recover
        if kind in _WINDOWED and state.spec.protected:
            self._window(state, True)
        return False

    def _window(self, state: _State, bad: bool) -> None:
        """The E2E state machine: slide the window by one received frame."""
        w = state.window
        w.append(bad)
        state.window_bad += bad
        if len(w) > self._window_frames:
            state.window_bad -= w.popleft()
        if bad and not state.tripped and state.window_bad >= self._window_errors:
            state.tripped = True
            state.trips += 1
        elif state.tripped and state.window_bad < self._window_errors \
                and state.streak + 1 >= self._recover:
            state.tripped = False  # this good frame completes the recovery streak

    def _check_timeout(self, state: _State, now_s: float) -> None:
        if state.timeout_s is None or state.last_rx_s is None or state.timed_out:
            return
        if now_s - state.last_rx_s > state.timeout_s:
            state.timed_out = True
            state.counts["timeout"] += 1
            state.streak = 0
            state.needed = self._recover
            state.last_counter = None  # the sender kept counting while we heard nothing

    # -- reading ---------------------------------------------------------------------------

    def get(self, name: str, now_s: float) -> Received:
        """Latest accepted values of ``name`` with validity and age at ``now_s``.

        ``values`` is empty until a first good frame arrived; after a fault it keeps the last
        good values (with ``valid`` False), so a consumer can still show them. It is the
        supervisor's own mapping, read-only: a later frame replaces it, never changes it.
        """
        state = self._by_name[name]
        self._check_timeout(state, now_s)
        if state.last_rx_s is None:
            return Received({}, False, math.inf)
        valid = not state.timed_out and state.streak >= state.needed and not state.tripped
        return Received(state.values, valid, max(0.0, now_s - state.last_rx_s))

    def valid(self, name: str, now_s: float) -> bool:
        """Shorthand for ``get(name, now_s).valid``."""
        return self.get(name, now_s).valid

    @property
    def counters(self) -> dict[str, dict[str, int]]:
        """Per consumed message: count per failure kind (``unknown`` stays 0 here)."""
        return {name: dict(s.counts) for name, s in self._by_name.items()}

    @property
    def totals(self) -> dict[str, int]:
        """Count per failure kind over all messages, unknown IDs included."""
        out = dict.fromkeys(KINDS, 0)
        for state in self._by_name.values():
            for kind, n in state.counts.items():
                out[kind] += n
        out["unknown"] = sum(self._unknown.values())
        return out

    @property
    def unknown_ids(self) -> dict[int, int]:
        """Frames ignored per arbitration ID that is not consumed."""
        return dict(self._unknown)

    @property
    def e2e_trips(self) -> dict[str, int]:
        """Per consumed message: how often the E2E window made it invalid."""
        return {name: s.trips for name, s in self._by_name.items()}

    def e2e_tripped(self, name: str) -> bool:
        """``name`` is invalid now because of too many bad frames within the window."""
        return self._by_name[name].tripped

    def bad_in_window(self, name: str) -> int:
        """Bad frames among the last ``window_frames`` received frames of ``name``."""
        return self._by_name[name].window_bad

    @property
    def lost_frames(self) -> dict[str, int]:
        """Frames missed per message according to tolerated counter jumps."""
        return {name: s.lost for name, s in self._by_name.items()}
