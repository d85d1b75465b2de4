"""The ECU process: clock -> receive supervision -> controller step -> command frames.

A thin imperative shell around the pure controller. Every cycle, in one direction:
frames -> decode + supervise -> Inputs -> Controller.step -> Outputs -> encode -> frames.
Diagnostics (compute time, lateness, deadline misses, rejected frames, input validity, spoofed
frames) go out on ECU_DIAG at its DBC cycle time and, at exit, into a JSON stats file for the
launcher.

Spoofing: the bus filter also passes the ECU's own transmit IDs (``ECU_RECEIVE``). Neither
SocketCAN (by default) nor the embedded bus loops a node's own frames back, so every received
frame with one of those IDs was sent by someone else: it is counted (ECU_DIAG.SPOOFED, stats
``spoofed``) and never fed to supervision.
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from lcacc_ecu.can.contract import (
    ECU_CONSUMED,
    ECU_TRANSMITTED,
    Contract,
    EcuDiagnostics,
    inputs_from,
)
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.clock import Clock, Tick
from lcacc_ecu.core.controller import Controller
from lcacc_ecu.core.params import Params
from lcacc_ecu.stats import percentiles

SAMPLES_KEPT = 72_000  # timing samples kept per series: one hour at 20 Hz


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

    def as_dict(self, supervisor: Supervisor) -> dict[str, Any]:
        from statistics import median

        periods = [b - a for a, b in itertools.pairwise(self.tick_times_s)]
        return {
            "cycles": self.cycles,
            "lockstep_cycles": self.lockstep_cycles,
            "frames_sent": self.frames_sent,
            "deadline_misses": self.deadline_misses,
            "compute_us": percentiles(self.compute_us, 1),
            "lateness_us": percentiles(self.lateness_us, 1),
            "period_mean_ms": (1e3 * sum(periods) / len(periods)) if periods else None,
            "period_median_ms": (1e3 * median(periods)) if periods else None,
            "modes": self.modes,
            "spoofed": {"count": self.spoofed, "first_s": self.first_spoof_s},
            "degraded_cycles": self.degraded_cycles,
            "frames": {
                "received": self.frames_received,
                "accepted": self.frames_accepted,
                "rejected": self.frames_received - self.frames_accepted
                - supervisor.totals["unknown"],
            },
            "rejected_by_kind": supervisor.totals,
            "rejected_by_message": supervisor.counters,
        }


class EcuNode:
    """Runs the controller on a bus with a given clock until ``stop`` is set."""

    def __init__(self, bus: can.BusABC, params: Params, clock: Clock) -> None:
        self.bus = bus
        self.clock = clock
        self.params = params
        self.controller = Controller(params)
        self.contract = Contract()
        self.supervisor = Supervisor(ECU_CONSUMED)
        self.stats = EcuStats()
        diag = load_database().get_message_by_name("ECU_DIAG")
        self._diag_every = max(1, round((diag.cycle_time or 100) / 1e3 / params.timing.T))
        db = load_database()
        self._own_ids = frozenset(db.get_message_by_name(n).frame_id for n in ECU_TRANSMITTED)

    def run(self, stop: threading.Event, max_cycles: int | None = None) -> EcuStats:
        for tick in self.clock.ticks(self.bus, stop):
            self.cycle(tick)
            if max_cycles is not None and self.stats.cycles >= max_cycles:
                break
        return self.stats

    def cycle(self, tick: Tick) -> None:
        """One controller cycle on the frames of ``tick``."""
        started = time.perf_counter_ns()
        stats = self.stats
        own = self._own_ids
        for msg, rx_t in tick.frames:
            if msg.arbitration_id in own and not msg.is_extended_id:
                stats.spoofed += 1
                if stats.first_spoof_s is None:
                    stats.first_spoof_s = rx_t
                continue
            stats.frames_accepted += self.supervisor.feed(msg, rx_t)
            stats.frames_received += 1
        inputs = inputs_from(self.supervisor, tick.t_s)
        outputs = self.controller.step(inputs)
        frames = self.contract.encode_outputs(outputs, tick.step if tick.step is not None else 0)
        compute_us = (time.perf_counter_ns() - started) / 1e3
        if stats.cycles % self._diag_every == 0:
            frames += self.contract.encode_diag(
                EcuDiagnostics.from_supervisor(
                    self.supervisor,
                    tick.t_s,
                    compute_time_us=compute_us,
                    lateness_us=tick.lateness_s * 1e6,
                    deadline_misses=stats.deadline_misses + tick.skipped,
                    spoofed=stats.spoofed,
                )
            )
        for frame in frames:
            self.bus.send(frame)
        stats.cycles += 1
        stats.lockstep_cycles += tick.step is not None
        stats.frames_sent += len(frames)
        stats.deadline_misses += tick.skipped
        stats.compute_us.append(compute_us)
        stats.lateness_us.append(tick.lateness_s * 1e6)
        stats.tick_times_s.append(time.monotonic())
        stats.modes[outputs.mode.name] = stats.modes.get(outputs.mode.name, 0) + 1
        stats.degraded_cycles += outputs.degraded != 0

    def write_stats(self, path: Path) -> None:
        path.write_text(json.dumps(self.stats.as_dict(self.supervisor), indent=1))
