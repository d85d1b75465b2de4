"""The ECU process: clock -> receive supervision -> controller step -> command frames.

A thin imperative shell around the pure controller. Every cycle, in one direction:
frames -> decode + supervise -> Inputs -> Controller.step -> Outputs -> encode -> frames.
Diagnostics (compute time, lateness, deadline misses, rejected frames, input validity, spoofed
frames) go out on ECU_DIAG at its DBC cycle time and, at exit, into a JSON stats file for the
launcher.

Bus loss: every receive and send goes through :class:`GuardedBus`, which turns whatever the
interface raises (a closed websocket, ``ENETDOWN`` of a SocketCAN device that went away) into
:class:`BusLost`. With a ``reopen`` function the node then keeps cycling its controller
without a bus (inputs time out: it takes its safe state, nothing is sent), reopens the bus with
exponential backoff and carries on; losses and reconnections are counted in the stats.

Statistics are written atomically (a temporary file renamed into place) at exit and every
``STATS_FLUSH_S`` while running (from a writer thread, :class:`BackgroundJson`, so the disk
never blocks a cycle), so a node killed with SIGKILL still leaves its last stats.

Radar + V2V fusion (``lcacc_ecu.core.fusion``, docs/v2v.md) turns each role's OBJ_xx and V2V_xx
into one track; the node keeps the radar filters and measures the V2V loss rate (ECU_DIAG).

Bus security (``lcacc_ecu.guard``, docs/security.md) sits between supervision and the core:
implausible tracks are handed to the core as invalid; a CRC-valid foreign sender of the ECU's
own IDs locks the ECU out until restart (disengaged, takeover request, minimal-risk braking);
a bus disturbance (E2E window tripped on a needed input while engaged) is a hold with a
takeover request that ends, with a controller restart, when the bus is clean again.

Spoofing: the bus filter also passes the ECU's own transmit IDs (``ECU_RECEIVE``). Neither
SocketCAN (by default) nor the embedded bus loops a node's own frames back, so every received
frame with one of those IDs was sent by someone else: it is counted (ECU_DIAG.SPOOFED, stats
``spoofed``) and never fed to supervision.

Diagnostics (``lcacc_ecu.diag``, docs/diagnostics.md): with a ``diag`` link the node feeds the
DTC monitor and publishes its live values after sending the cycle's frames, and takes a
restart the UDS server requested (hard ECUReset, calibration write) at the start of a cycle.
The UDS server sits in ``wrap_bus`` (``lcacc_ecu.diag.service.DiagTap``): it serves the
diagnostic frames inside the clock's ``recv``, between cycles, and passes every other frame on.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from lcacc_ecu import guard
from lcacc_ecu.can.bus import FrameBus, redact
from lcacc_ecu.can.codec import message_specs
from lcacc_ecu.can.contract import (
    ECU_CONSUMED,
    ECU_RECEIVE,
    ECU_TRANSMITTED,
    OBJ_MESSAGES,
    V2V_MESSAGES,
    Contract,
    EcuDiagnostics,
    inputs_from,
    valid_mask,
)
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.secoc import SecOc
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.clock import Clock, LockstepClock, Tick
from lcacc_ecu.core.controller import Controller
from lcacc_ecu.core.fusion import source_mask
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Inputs, Outputs, Role
from lcacc_ecu.diag.link import DiagLink, Live
from lcacc_ecu.fsutil import BackgroundJson, write_json_atomic
from lcacc_ecu.fuzzy_map import load_map
from lcacc_ecu.perception import Perception
from lcacc_ecu.process import Stop
from lcacc_ecu.rt import RtState
from lcacc_ecu.stats import SAMPLES_KEPT, histogram_ms, percentiles

UNSYNCED_STEP = 0xFFFF  # ECU_CMD_STEP of a cycle that answers no HIL_SYNC
STATS_FLUSH_S = 2.0  # wall seconds between periodic stats writes (--stats-out)
RECONNECT_FIRST_S, RECONNECT_MAX_S = 0.1, 2.0  # backoff between attempts to reopen the bus


class BusLost(RuntimeError):
    """The bus failed under the node (the interface raised on receive or send)."""


class GuardedBus:
    """The node's view of its bus: ``recv``/``send`` raise :class:`BusLost` on any failure."""

    def __init__(self, bus: FrameBus) -> None:
        self.bus = bus

    def recv(self, timeout: float | None = None) -> can.Message | None:
        try:
            return self.bus.recv(timeout=timeout)
        except Exception as exc:
            raise BusLost(f"{type(exc).__name__}: {exc}") from exc

    def send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except can.CanOperationError as exc:
            # a full transmit queue (ENOBUFS) loses one frame, not the bus
            if "No buffer space" in str(exc) or getattr(exc, "error_code", None) == 105:
                return
            raise BusLost(f"{type(exc).__name__}: {exc}") from exc
        except Exception as exc:
            raise BusLost(f"{type(exc).__name__}: {exc}") from exc

    def shutdown(self) -> None:
        try:
            self.bus.shutdown()
        except Exception:
            # a lost connection fails its own close (python-can-remote's RemoteBus raises
            # OSError on the dead socket before python-can marks the bus shut down, and its
            # finaliser then tries again and prints a traceback): finish python-can's part
            with contextlib.suppress(Exception):
                if isinstance(self.bus, can.BusABC):
                    can.BusABC.shutdown(self.bus)


class _NoBus:
    """Stand-in while the bus is lost: sends go nowhere, nothing is received, and shutting it
    down (the ECU stopped before the bus came back) is a no-op."""

    channel_info = "no bus (lost, reconnecting)"

    def send(self, msg: can.Message) -> None:
        pass

    def recv(self, timeout: float | None = None) -> None:
        return None

    def shutdown(self) -> None:
        pass


@dataclass
class EcuStats:
    """What the node measured about itself; summarised into the run's summary.json."""

    cycles: int = 0
    lockstep_cycles: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    frames_accepted: int = 0
    deadline_misses: int = 0
    # the last hour of samples at 20 Hz: a node that runs for days keeps bounded memory
    compute_us: deque[float] = field(default_factory=lambda: deque(maxlen=SAMPLES_KEPT))
    lateness_us: deque[float] = field(default_factory=lambda: deque(maxlen=SAMPLES_KEPT))
    tick_times_s: deque[float] = field(default_factory=lambda: deque(maxlen=SAMPLES_KEPT))
    modes: dict[str, int] = field(default_factory=dict)
    spoofed: int = 0
    first_spoof_s: float | None = None
    degraded_cycles: int = 0
    bus_losses: int = 0
    reconnects: int = 0
    offline_cycles: int = 0  # cycles run without a bus (safe state, nothing sent)
    master_losses: int = 0  # lock-step: master silent past --lockstep-timeout
    longest_master_silence_s: float = 0.0
    security: dict[str, Any] = field(default_factory=dict)
    rt: RtState = field(default_factory=RtState)  # the process's scheduling (lcacc_ecu.rt)
    diag: dict[str, Any] = field(default_factory=dict)
    restarts: int = 0  # controller restarts requested by the diagnostic server

    def as_dict(self, supervisor: Supervisor, secoc: SecOc | None = None) -> dict[str, Any]:
        from statistics import median

        periods = [b - a for a, b in itertools.pairwise(self.tick_times_s)]
        return {
            "cycles": self.cycles,
            "lockstep_cycles": self.lockstep_cycles,
            "frames_sent": self.frames_sent,
            "deadline_misses": self.deadline_misses,
            "compute_us": percentiles(self.compute_us, 1),
            "lateness_us": percentiles(self.lateness_us, 1),
            "lateness_hist_ms": histogram_ms(self.lateness_us),
            "rt": self.rt.as_dict(),
            "period_mean_ms": (1e3 * sum(periods) / len(periods)) if periods else None,
            "period_median_ms": (1e3 * median(periods)) if periods else None,
            "modes": self.modes,
            "spoofed": {"count": self.spoofed, "first_s": self.first_spoof_s},
            "degraded_cycles": self.degraded_cycles,
            "bus": {"losses": self.bus_losses, "reconnects": self.reconnects,
                    "offline_cycles": self.offline_cycles},
            "lockstep": {"master_losses": self.master_losses,
                         "longest_master_silence_s": round(self.longest_master_silence_s, 3)},
            "security": self.security,
            "diag": {**self.diag, "restarts": self.restarts},
            "frames": {
                "received": self.frames_received,
                "accepted": self.frames_accepted,
                "rejected": self.frames_received - self.frames_accepted
                - supervisor.totals["unknown"],
            },
            "rejected_by_kind": supervisor.totals,
            "rejected_by_message": supervisor.counters,
            "secoc": secoc.report() if secoc is not None else None,
        }


@dataclass(slots=True)
class _Received:
    """What a cycle's frames said: IDs accepted, own IDs seen from others, fresh radar roles,
    accepted V2V frames."""

    good: set[int] = field(default_factory=set)
    spoofed: set[int] = field(default_factory=set)
    fresh: dict[Role, bool] = field(default_factory=dict)
    v2v_frames: int = 0


class EcuNode:
    """Runs the controller on a bus with a given clock until ``stop`` is set.

    ``reopen``: opens the bus again after a loss (None: a lost bus ends :meth:`run` with
    :class:`BusLost`). ``stats_path``: where :meth:`run` flushes the stats periodically.
    """

    def __init__(self, bus: FrameBus, params: Params, clock: Clock,
                 reopen: Callable[[], can.BusABC] | None = None,
                 stats_path: Path | None = None,
                 log: Callable[[str], None] | None = None,
                 diag: DiagLink | None = None,
                 wrap_bus: Callable[[Any], Any] | None = None,
                 secoc: SecOc | None = None) -> None:
        self._wrap = wrap_bus or (lambda guarded: guarded)  # the UDS server's tap (diag)
        self.secoc = secoc  # the bus's SecOC verifier (can.secoc), for the stats
        self.bus: Any = self._wrap(GuardedBus(bus))
        self.clock = clock
        self.params = params
        load_map()  # the shipped calibration's fuzzy table: no scikit-fuzzy at start-up
        self.controller = Controller(params, timer=time.perf_counter_ns)  # solver time
        self.contract = Contract()
        self.supervisor = Supervisor(ECU_CONSUMED)
        self.stats = EcuStats()
        self.reopen = reopen
        self.stats_path = stats_path
        self._log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self._next_flush = time.monotonic() + STATS_FLUSH_S
        self._writer = BackgroundJson()
        db = load_database()
        diag_cycle_ms = db.get_message_by_name("ECU_DIAG").cycle_time or 100
        self._diag_every = max(1, round(diag_cycle_ms / 1e3 / params.timing.T))
        self._lockstep = isinstance(clock, LockstepClock)
        if not self._lockstep:  # real time: no MPC is built inside the loop (~50 ms each)
            self.controller.prepare_for_real_time()
        self._own_ids = frozenset(db.get_message_by_name(n).frame_id for n in ECU_TRANSMITTED)
        self._last_t = 0.0
        specs = message_specs(db)
        self._obj_roles = {db.get_message_by_name(n).frame_id: r for r, n in OBJ_MESSAGES.items()}
        self._own_specs = {i: specs[i] for i in self._own_ids}
        self._names = {db.get_message_by_name(n).frame_id: n for n in ECU_RECEIVE}
        self.diag = diag
        self._v2v_ids = frozenset(db.get_message_by_name(n).frame_id
                                  for n in V2V_MESSAGES.values())
        v2v_cycle = db.get_message_by_name(V2V_MESSAGES[Role.LO]).cycle_time or 100
        self.perception = Perception(params, v2v_cycle / 1e3)
        self.foreign = guard.ForeignSender(self._own_specs)
        self.plausibility = guard.Plausibility()
        self.reaction = guard.SecurityReaction(params)

    def run(self, stop: Stop, max_cycles: int | None = None) -> EcuStats:
        while not stop.is_set():
            try:
                for tick in self.clock.ticks(self.bus, stop):
                    self.cycle(tick)
                    self._maybe_flush()
                    if max_cycles is not None and self.stats.cycles >= max_cycles:
                        return self.stats
                return self.stats
            except BusLost as exc:
                self.stats.bus_losses += 1
                if self.reopen is None:
                    raise
                self._log(f"ecu: bus lost ({redact(str(exc))}); safe state, reconnecting "
                          "with backoff")
                if not self._reconnect(stop):
                    return self.stats
                self.stats.reconnects += 1
                self._log("ecu: bus reconnected")
        return self.stats

    def _reconnect(self, stop: Stop) -> bool:
        """Keep the controller cycling offline (its inputs time out: safe state) while trying
        to reopen the bus with exponential backoff; False when stopped first."""
        self.bus.shutdown()
        self.bus = _NoBus()
        period = self.params.timing.T
        wait = RECONNECT_FIRST_S
        next_try = time.monotonic()
        t0, sim0 = time.monotonic(), self._last_t
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_try:
                try:
                    self.bus = self._wrap(GuardedBus(self.reopen()))  # type: ignore[misc]
                    return True
                except Exception:
                    next_try = now + wait
                    wait = min(2 * wait, RECONNECT_MAX_S)
            self.cycle(Tick(self.stats.cycles + 1, sim0 + (now - t0) + period))
            self.stats.offline_cycles += 1
            self._maybe_flush()
            time.sleep(period)
        return False

    def _maybe_flush(self) -> None:
        if self.stats_path is not None and time.monotonic() >= self._next_flush:
            self._next_flush = time.monotonic() + STATS_FLUSH_S
            self._writer.submit(self.stats_path, self._stats_doc())

    def cycle(self, tick: Tick) -> None:
        """One controller cycle on the frames of ``tick``."""
        started = time.perf_counter_ns()
        self._last_t = tick.t_s
        if self.diag is not None:
            self._take_restart()
        rx = self._receive(tick.frames)
        if tick.step is not None and self.stats.lockstep_cycles == 0:
            # the run starts at the master's first sync: forget the cycles run alone before it
            # (their number depends on machine load), so a lock-step run is deterministic
            self.controller.reset()
            self.perception.forget()
        tracks = self.perception.update(self.supervisor, tick.t_s, rx.v2v_frames)
        raw_inputs = inputs_from(self.supervisor, tick.t_s, tracks)
        self.plausibility.update(raw_inputs, tick.t_s, rx.fresh)
        inputs = self.plausibility.apply(raw_inputs)
        outputs = self._secure(inputs, self.controller.step(inputs))
        # a cycle without a sync answers no step (0xFFFF is never waited for while unsynced)
        frames = self.contract.encode_outputs(outputs, tick.step if tick.step is not None
                                              else UNSYNCED_STEP)
        compute_us = (time.perf_counter_ns() - started) / 1e3
        if self._diagnostics_due(tick):
            frames += self._diagnostics_frames(tick, compute_us)
        for frame in frames:
            self.bus.send(frame)
        self._count(tick, outputs, len(frames), compute_us)
        if self.diag is not None:
            self._diagnose(tick, inputs, outputs, rx.good, rx.spoofed, rx.fresh)

    def _receive(self, frames: Iterable[tuple[can.Message, float]]) -> _Received:
        """The cycle's frames through supervision; frames of the ECU's own IDs (someone else
        sent them) to the foreign-sender check instead."""
        stats, own, rx = self.stats, self._own_ids, _Received()
        for msg, rx_t in frames:
            if msg.arbitration_id in own and not msg.is_extended_id:
                rx.spoofed.add(msg.arbitration_id)
                stats.spoofed += 1
                if stats.first_spoof_s is None:
                    stats.first_spoof_s = rx_t
                self.foreign.frame(msg.arbitration_id, msg.data, rx_t)
                continue
            accepted = self.supervisor.feed(msg, rx_t)
            stats.frames_accepted += accepted
            stats.frames_received += 1
            if accepted:
                rx.good.add(msg.arbitration_id)
            role = self._obj_roles.get(msg.arbitration_id)
            if accepted and role is not None:
                self.plausibility.payload(role, msg.data)
                rx.fresh[role] = True
            rx.v2v_frames += accepted and msg.arbitration_id in self._v2v_ids
        return rx

    def _diagnostics_due(self, tick: Tick) -> bool:
        """ECU_DIAG at its cycle time. Lock-step: on the master's step count, so their phase
        does not depend on how many cycles the ECU ran on its own before the plant started
        (machine load); the +1 keeps the phase the pinned s1/s2 traces were recorded with.
        Lock-step before the first sync: none, since what they would report depends on
        whether the plant's first frames beat its first sync (a load race the plant's first
        trace row would record)."""
        stats = self.stats
        if self._lockstep and stats.lockstep_cycles == 0 and tick.step is None:
            return False
        n = tick.step + 1 if tick.step is not None else stats.cycles
        return n % self._diag_every == 0

    def _diagnostics_frames(self, tick: Tick, compute_us: float) -> list[can.Message]:
        stats, tracks = self.stats, self.perception.tracks
        return self.contract.encode_diag(EcuDiagnostics.from_supervisor(
            self.supervisor,
            tick.t_s,
            compute_time_us=compute_us,
            lateness_us=tick.lateness_s * 1e6,
            deadline_misses=stats.deadline_misses + tick.skipped,
            spoofed=stats.spoofed,
            implausible_mask=self.plausibility.mask,
            foreign=self.foreign.latched,
            bus_disturbed=self.reaction.disturbed_since_s is not None,
            sync_ignored=getattr(self.clock, "syncs_ignored", 0),
            v2v_age_s=tuple(t.v2v_age_s if t.usable else math.inf for t in tracks),
            v2v_loss=self.perception.loss,
            sources=source_mask(tracks),
        ))

    def _count(self, tick: Tick, outputs: Outputs, sent: int, compute_us: float) -> None:
        stats = self.stats
        stats.cycles += 1
        stats.lockstep_cycles += tick.step is not None
        stats.frames_sent += sent
        stats.deadline_misses += tick.skipped
        stats.compute_us.append(compute_us)
        stats.lateness_us.append(tick.lateness_s * 1e6)
        stats.tick_times_s.append(time.monotonic())
        stats.modes[outputs.mode.name] = stats.modes.get(outputs.mode.name, 0) + 1
        stats.degraded_cycles += outputs.degraded != 0

    def _diagnose(self, tick: Tick, inputs: Inputs, outputs: Outputs, good: set[int],
                  spoofed: set[int], fresh: dict[Role, bool]) -> None:
        """After the cycle's frames went out: live values and DTC monitor (module docstring)."""
        link = self.diag
        assert link is not None
        sup = self.supervisor
        last = link.live
        host = inputs.host
        speed = host.speed_mps if host.valid and math.isfinite(host.speed_mps) else \
            last.speed_mps
        a_des = outputs.a_des_mps2 if math.isfinite(outputs.a_des_mps2) else 0.0
        live = Live(int(outputs.mode), a_des, outputs.time_gap_s,
                    valid_mask(sup, tick.t_s), speed, tick.t_s)
        link.live = live

        def snapshot() -> dict[str, Any]:
            return {"speed": live.speed_mps, "mode": live.mode, "ecu_time": live.t_s,
                    "input_valid": live.input_valid}

        names = self._names
        implausible = {r: bool(self.plausibility.flags(r)) for r in Role}
        with link.lock:
            link.monitor.cycle(sup.counters, {names[i] for i in good}, implausible, fresh,
                               tick.skipped, outputs.solver_fallback, outputs.solver_ok,
                               {names[i] for i in spoofed}, snapshot)

    def _take_restart(self) -> None:
        """A hard ECUReset or a calibration write: the controller and the shell's security
        state start over as after power-up (supervision keeps its counts and inputs)."""
        assert self.diag is not None
        restart = self.diag.take_restart()
        if restart is None:
            return
        if restart.controller is not None:
            self.controller, self.params = restart.controller, restart.params
        self.controller.reset()
        # the foreign-sender lockout is kept: latched until the process restarts, so an
        # unauthenticated ECUReset neither lifts it nor erases it from the statistics; the
        # plausibility checks start over, their record of events stays
        events = self.plausibility.events
        self.plausibility = guard.Plausibility()
        self.plausibility.events = events
        self.reaction.restart(self.params)
        self.perception.params = self.params
        self.stats.restarts += 1

    def _secure(self, inputs: Inputs, outputs: Outputs) -> Outputs:
        """The shell's security reaction over the core's outputs (guard.SecurityReaction);
        when the bus is clean again after a disturbance the controller restarts (resume)."""
        out, resume = self.reaction.apply(inputs, outputs, self.supervisor, self.foreign.latched)
        if resume:
            self.controller.reset(resume=True)  # engaged before: it resumes at any speed
        return out

    def security_report(self) -> dict[str, Any]:
        return {
            "foreign_sender": {"latched_at_s": self.foreign.latched_at_s,
                               "valid_frames": self.foreign.valid_frames,
                               "corrupt_frames": self.foreign.corrupt_frames},
            "bus_disturbances": self.reaction.disturbances,
            "implausible": dict(self.plausibility.events),
            "e2e_trips": {k: v for k, v in self.supervisor.e2e_trips.items() if v},
            "sync_ignored": getattr(self.clock, "syncs_ignored", 0),
        }

    def _stats_doc(self) -> dict[str, Any]:
        clock = self.clock
        self.stats.master_losses = getattr(clock, "master_losses", 0)
        self.stats.longest_master_silence_s = getattr(clock, "longest_silence_s", 0.0)
        self.stats.security = self.security_report()
        if self.diag is not None:
            self.stats.diag = dict(self.diag.counters)
            serve = getattr(self.bus, "serve_us", None)
            if serve is not None:
                self.stats.diag["frames"] = len(serve)
                self.stats.diag["serve_us"] = percentiles(serve, 1)
        return self.stats.as_dict(self.supervisor, self.secoc)

    def write_stats(self, path: Path) -> None:
        """The final stats file, once and atomically (durable; periodic writes go through the
        writer thread), so a reader (the launcher, a test) never sees half a file."""
        self._writer.close()
        write_json_atomic(path, self._stats_doc())
