"""`lcacc run --inproc`: the plant and the ECU in one process on a virtual bus.

The same :class:`~hil.rig.plant_node.PlantNode` and :class:`~lcacc_ecu.node.EcuNode` as the
two-process run, each on its own end of a virtual bus (python-can's virtual bus for one
thread: :mod:`hil.bus.inproc_bus`; a channel name unique to the run) with
the same receive filters, so every frame is still encoded, sent, received, supervised and
decoded through the DBC contract. What replaces the second process is the scheduling: no
threads, one deterministic order.

- Time is a :class:`VirtualTime` shared by both nodes: a receive that finds nothing advances it
  by its timeout instead of sleeping, so a timeout costs no wall time and means the same as
  between processes (nothing else can arrive: there is no other sender).
- The ECU runs its own :class:`~lcacc_ecu.clock.LockstepClock`; its ticks are pulled whenever
  the plant is about to receive and a HIL_SYNC is waiting for the ECU, which is exactly when the
  ECU process would wake up on the sync and answer.
- Start-up: the ECU's clock free-runs once (it announces itself with a command frame, as the
  ECU process does before the plant joins), then the plant's lock-step loop takes over.

A sync that the ECU's clock would not tick on (dropped, delayed or forged) makes the two-process
ECU wait on wall time, which one process cannot reproduce; scenarios with faults on HIL_SYNC are
refused (run them without ``--inproc``). ``bus.blf`` is not written: there is no bus to log
beyond the two nodes' ends (summary ``frames.on_bus`` counts the frames both sent).
"""

from __future__ import annotations

import secrets
import time
import traceback
import uuid
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import can

from hil.analysis.summary import RunSummary, clean_json
from hil.bus.inproc_bus import INTERFACE
from hil.progress import Progress, Watch
from hil.rig.launcher import (
    RunConfig,
    RunResult,
    build_summary,
    preflight,
    publish,
    run_label,
    trace_rows,
    write_report,
)
from hil.rig.plant_node import PlantNode
from hil.rig.run_params import run_params
from hil.scenario.schema import load_scenario
from lcacc_ecu.can.bus import BusOptions, open_bus
from lcacc_ecu.can.contract import ECU_RECEIVE, PLANT_CONSUMED, SyncGuard, message_id
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.secoc import KEY_BYTES, SecOc
from lcacc_ecu.cli_options import ConfigError, load_ecu_params
from lcacc_ecu.clock import LockstepClock, Tick
from lcacc_ecu.node import EcuNode, write_json_atomic
from lcacc_ecu.process import StopFlag

SYNC_ID = message_id("HIL_SYNC")


class VirtualTime:
    """The wall clock both nodes see: advanced by waits that find nothing, never by sleeping."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def advance(self, dt: float | None) -> None:
        if dt:
            self.t += dt


class Port:
    """One node's end of the virtual bus: ``recv`` never blocks.

    ``before_recv`` runs first (the plant's end: let the ECU answer what is waiting for it).
    An empty receive advances the virtual time by its timeout; with ``strict`` it is an error
    instead (the ECU is only ever asked to receive while a sync is waiting for it)."""

    def __init__(self, bus: can.BusABC, clock: VirtualTime,
                 before_recv: Callable[[], None] | None = None) -> None:
        self.bus = bus
        self.channel_info = bus.channel_info
        self._clock = clock
        self._before = before_recv
        self._buffer: deque[can.Message] = deque()
        self._syncs = 0  # HIL_SYNC frames in the buffer
        self.strict = False
        self.sent = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg)
        self.sent += 1

    def _drain(self) -> None:
        recv, buffer = self.bus.recv, self._buffer
        while (msg := recv(0.0)) is not None:
            buffer.append(msg)
            self._syncs += msg.arbitration_id == SYNC_ID

    def sync_waiting(self) -> bool:
        self._drain()
        return self._syncs > 0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self._before is not None:
            self._before()
        if not self._buffer:
            self._drain()
        if self._buffer:
            msg = self._buffer.popleft()
            self._syncs -= msg.arbitration_id == SYNC_ID
            return msg
        if self.strict:
            raise RuntimeError("in-process run: the ECU would wait for the plant with no sync "
                               "pending (a sync its clock does not tick on)")
        self._clock.advance(timeout)
        return None

    def shutdown(self) -> None:
        self.bus.shutdown()


class _Loop:
    """The ECU's side: its clock's ticks, pulled while a HIL_SYNC waits for it."""

    def __init__(self, ecu: EcuNode, port: Port, ticks: Iterator[Tick]) -> None:
        self.ecu, self.port, self.ticks = ecu, port, ticks

    def start(self) -> None:
        """The ECU's first (free-running) cycle: its command frame announces it to the plant."""
        self.ecu.cycle(next(self.ticks))
        self.port.strict = True

    def answer(self) -> None:
        while self.port.sync_waiting():
            self.ecu.cycle(next(self.ticks))


def check_inproc(cfg: RunConfig) -> None:
    """What ``--inproc`` cannot run the same as two processes; :class:`ConfigError` (exit 2)."""
    if any(f.message == "HIL_SYNC" for f in cfg.scenario.faults):
        raise ConfigError(f"{cfg.scenario.source}: a fault on HIL_SYNC makes the two-process ECU "
                          "wait on wall time, which --inproc cannot reproduce: run it without "
                          "--inproc")
    if cfg.bus.interface or cfg.bus.channel or cfg.bus.config:
        raise ConfigError("--inproc brings its own virtual bus: drop -i/-c/--can-config")
    if cfg.clock != "lockstep":
        raise ConfigError("--inproc runs lock-step only (--clock lockstep)")
    if cfg.logs:
        raise ConfigError("--inproc writes no bus log: drop --log, or run without --inproc")


def run_inproc(cfg: RunConfig, stop: StopFlag | None = None) -> RunResult:
    """Run one scenario with both nodes in this process; results as :func:`launcher.run`."""
    check_inproc(cfg)
    stop = stop or StopFlag()
    started = time.monotonic()
    work = preflight(cfg, bus_log=False).work  # no bus named: preflight opens none
    cfg = replace(cfg, bus=BusOptions(INTERFACE, f"lcacc-inproc-{uuid.uuid4().hex}", None))
    ecu_params = load_ecu_params(cfg.params_file, cfg.controller, cfg.solver, cfg.profile)
    vt = VirtualTime()
    key = secrets.token_bytes(KEY_BYTES) if cfg.secoc else None  # each node its own verifier
    ecu_secoc, plant_secoc = ((SecOc(key, load_database()), SecOc(key, load_database()))
                              if key else (None, None))
    ecu_bus = open_bus(cfg.bus, consumed=ECU_RECEIVE, secoc=ecu_secoc)
    plant_bus = open_bus(cfg.bus, consumed=PLANT_CONSUMED, secoc=plant_secoc)
    error: str | None = None
    plant = ecu = None
    try:
        ecu_port = Port(ecu_bus, vt)
        clock = LockstepClock(SyncGuard(now=vt.now), ecu_params.timing.T, now=vt.now,
                              master_timeout_s=cfg.lockstep_timeout_s)
        ecu = EcuNode(ecu_port, ecu_params, clock, secoc=ecu_secoc)
        loop = _Loop(ecu, ecu_port, clock.ticks(ecu_port, stop))
        plant_port = Port(plant_bus, vt, before_recv=loop.answer)
        plant = PlantNode(plant_port, cfg.scenario,
                          run_params(cfg.params_file, cfg.profile).modes.lane_done_offset_m,
                          clock="lockstep", watchdog_s=cfg.watchdog_s,
                          trace_path=work / "trace.csv", now=vt.now, secoc=plant_secoc)
        loop.start()
        sim = plant.sim
        bar = Progress(f"{cfg.scenario.name} [{run_label(cfg)}]", cfg.scenario.duration_s, "s",
                   enabled=cfg.progress)
        with Watch(bar, lambda: sim.t_s, "simulated"):
            plant.run(stop)
    except Exception as exc:  # a node's failure is the run's error, as a dead process is
        error = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=-3)}"
    finally:
        frames = 0
        if plant is not None:
            plant.close(work / "plant.json")
            frames += getattr(plant.bus, "sent", 0)  # its Port
        if ecu is not None:
            ecu.write_stats(work / "ecu_stats.json")
            frames += getattr(ecu.bus.bus, "sent", 0)  # GuardedBus(Port)
        ecu_bus.shutdown()
        plant_bus.shutdown()
    if stop.is_set():
        error = None  # interrupted, as a signalled two-process run reports it
    rows = trace_rows(work)
    summary = build_summary(cfg, cfg.bus, work, time.monotonic() - started, frames, error, rows)
    summary["inproc"] = True
    summary["interrupted"] = stop.signal_name if stop.is_set() else None
    write_report(cfg, work, summary, rows)
    write_json_atomic(work / "summary.json", clean_json(summary))
    publish(work, cfg.out_dir)
    code = 0 if summary["passed"] else 1
    if stop.is_set():
        code = 128 + (stop.signum or 2)
    return RunResult(summary, code, error)



def run_summary(scenario_ref: str, out_dir: str, controller: str = "lcacc") -> RunSummary:
    """The summary of ``lcacc run SCENARIO --inproc --controller C --out DIR``, run in this
    process. A module-level function, so a process pool runs many scenarios without a Python
    start and the imports for each (the battery: ~1.4 s of 4 per run)."""
    cfg = RunConfig(load_scenario(scenario_ref), scenario_ref, controller=controller,
                    out_dir=Path(out_dir), progress=False, report=False)
    return run_inproc(cfg).summary
