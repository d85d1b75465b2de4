"""The plant process: simulation <-> CAN frames; time master in lock-step.

A thin shell like the ECU's ``lcacc_ecu.node``. Every step: the sensors' readings go out as
frames (at their DBC cycle times), then a HIL sync frame with the step counter and simulated
time; the scenario's and live-injected frame faults (``hil.rig.frame_faults``) disturb them on
the way out. In lock-step the plant then waits up to the watchdog time (at least
``LOCKSTEP_MIN_WAIT_S``) for the ECU's command frame echoing that counter; in real time it paces
itself on absolute deadlines and applies the latest good command, once the ECU is up: the
first step waits for the ECU's first ECU_CMD, the frame that closes an ECU cycle (start-up
handshake, so the watchdog does not trip at t = 0 because the plant stepped before the ECU's
first command). The command passes the
plant's watchdog (``hil.rig.watchdog``) to the simulation; live ``lcacc inject`` frames are
applied by ``hil.rig.live_inject``; each step appends one row to the trace
(``hil.rig.trace_writer``). Statistics, watchdog and faults go to plant.json.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import can

from hil.plant.simulation import ActuatorCommand, SensorReadings, Simulation
from hil.rig.cmd_guard import CommandGuard
from hil.rig.device_monitor import DeviceMonitor
from hil.rig.frame_faults import FrameFaults
from hil.rig.live_inject import LiveInjections
from hil.rig.trace_writer import TraceWriter
from hil.rig.watchdog import Watchdog
from hil.scenario.schema import Scenario
from lcacc_ecu.can.bus import FrameBus
from lcacc_ecu.can.contract import (
    PLANT_CONSUMED,
    Contract,
    EcuCommand,
    command_from,
    diagnostics_from,
    injection_from,
)
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.secoc import SecOc
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.clock import RealTimeClock
from lcacc_ecu.core.types import Role
from lcacc_ecu.fsutil import BackgroundJson, write_json_atomic
from lcacc_ecu.process import Stop
from lcacc_ecu.rt import RtState
from lcacc_ecu.stats import SAMPLES_KEPT, histogram_ms, percentiles

ECU_START_TIMEOUT_S = 20.0  # an ECU process needs ~2 s to import and join
ECU_LOST_AFTER_S = 30.0  # lock-step: give up on an ECU silent this long (a restart takes ~3 s)
RESULT_FLUSH_S = 2.0  # wall seconds between periodic writes of --result (a killed plant)
LOCKSTEP_MIN_WAIT_S = 1.0  # lock-step answers take ~1 ms; 1 s is only ever a dead or stuck ECU
UNANSWERED_START_STEPS = 5  # lock-step: an ECU that answers none of these does not do lock-step


class EcuMissing(RuntimeError):
    """Lock-step cannot go on: no ECU answers on the bus."""


_ROLE_MESSAGES = {Role.LO: "OBJ_LO", Role.LD: "OBJ_LD", Role.RO: "OBJ_RO", Role.RD: "OBJ_RD"}


@dataclass
class PlantStats:
    steps: int = 0
    ecu_timeouts: int = 0
    frames_sent: int = 0
    completed: bool = False
    wait_us: list[float] = field(default_factory=list)
    loop_started: float | None = None  # perf_counter at the first step (after start-up)
    loop_s: float = 0.0  # wall time of the stepping loop alone
    # real time: step lateness against the absolute deadlines, as the ECU's (lcacc_ecu.node)
    deadline_misses: int = 0
    lateness_us: deque[float] = field(default_factory=lambda: deque(maxlen=SAMPLES_KEPT))
    tick_times_s: deque[float] = field(default_factory=lambda: deque(maxlen=SAMPLES_KEPT))
    rt: RtState = field(default_factory=RtState)  # the process's scheduling (lcacc_ecu.rt)

    def timing(self) -> dict[str, object]:
        """The real-time step timing part of plant.json."""
        from itertools import pairwise

        periods = [b - a for a, b in pairwise(self.tick_times_s)]
        return {"lateness_us": percentiles(self.lateness_us, 1),
                "lateness_hist_ms": histogram_ms(self.lateness_us),
                "deadline_misses": self.deadline_misses,
                "period_mean_ms": (1e3 * sum(periods) / len(periods)) if periods else None}


class PlantNode:
    """Runs a scenario's simulation, with the run's parameters, against an ECU on ``bus``."""

    def __init__(
        self,
        bus: FrameBus,
        scenario: Scenario,
        lane_done_offset_m: float,
        clock: str = "lockstep",
        watchdog_s: float | None = None,
        trace_path: Path | None = None,
        result_path: Path | None = None,
        rt: RtState | None = None,
        now: Callable[[], float] = time.monotonic,
        hold: bool = False,
        secoc: SecOc | None = None,
    ) -> None:
        self.bus = bus
        self.secoc = secoc  # the bus's SecOC verifier (lcacc_ecu.can.secoc), for plant.json
        self.hold = hold  # keep the rig up after the scenario (lcacc run --hold)
        self.held_since: float | None = None  # monotonic time the hold began
        self._now = now  # the lock-step waits' clock (hil.rig.inproc: the bus's virtual time)
        self.result_path = result_path  # flushed every RESULT_FLUSH_S while running
        self._next_flush = time.monotonic() + RESULT_FLUSH_S
        self._writer = BackgroundJson()
        self.scenario = scenario
        self.clock = clock
        timeout = watchdog_s if watchdog_s is not None else scenario.watchdog_s
        self.watchdog = Watchdog(timeout)
        # lock-step: a step waits for its answer at least LOCKSTEP_MIN_WAIT_S of wall time, so a
        # busy machine does not turn a deterministic run into one with a missed command
        self.step_timeout_s = max(timeout, LOCKSTEP_MIN_WAIT_S)
        self.sim = Simulation(scenario, lane_done_offset_m)
        self.contract = Contract()
        self.supervisor = Supervisor(PLANT_CONSUMED)
        self.faults = FrameFaults(scenario.faults)
        self.stats = PlantStats()
        if rt is not None:
            self.stats.rt = rt
        db = load_database()
        self.injections = LiveInjections(self.sim, self.faults, db, scenario.seed)
        self._cmd_id = db.get_message_by_name("ECU_CMD").frame_id
        self._inject_id = db.get_message_by_name("HIL_INJECT").frame_id
        self._status_id = db.get_message_by_name("ECU_STATUS").frame_id
        self.guard = CommandGuard()
        self.device = DeviceMonitor()  # the ECU's cycle and E2E errors: judged for --ecu external
        self._answers = 0  # CRC-valid ECU_CMD frames answering the awaited step
        self._want = -1
        step = scenario.step_s
        self._every = {
            name: max(1, round((db.get_message_by_name(name).cycle_time or 50) / 1e3 / step))
            for name in (*_ROLE_MESSAGES.values(), "HOST_STATE", "LANE_CAMERA", "DRIVER_INPUTS")
        }
        self._last_cmd: EcuCommand | None = None
        self._trace = (TraceWriter(trace_path, background=clock == "realtime")
                       if trace_path is not None else None)

    # -- frames ---------------------------------------------------------------------------
    def sensor_frames(self, readings: SensorReadings, step: int) -> list[can.Message]:
        """The frames due at ``step``: radar at its cycle (a dropped report, None, is not sent),
        V2V whenever the channel relayed a message."""
        c, every = self.contract, self._every
        frames: list[can.Message] = []
        for role, name in _ROLE_MESSAGES.items():
            radar = readings.radar.get(role)
            if radar is not None and step % every[name] == 0:
                frames.append(c.encode_radar(role, radar))
        for role, message in readings.v2v.items():  # relayed when a message arrived
            if message is not None:
                frames.append(c.encode_v2v(role, message))
        if step % every["HOST_STATE"] == 0:
            frames.append(c.encode_host(readings.host))
        if step % every["LANE_CAMERA"] == 0:
            frames.append(c.encode_camera(readings.camera))
        if step % every["DRIVER_INPUTS"] == 0:
            frames.append(c.encode_driver(readings.driver))
        return frames

    def _receive(self, msg: can.Message, now_s: float) -> None:
        sup = self.supervisor
        if msg.arbitration_id in (self._cmd_id, self._status_id):
            name = "ECU_CMD" if msg.arbitration_id == self._cmd_id else "ECU_STATUS"
            before = sup.counters[name]
            accepted = sup.feed(msg, now_s)
            after = sup.counters[name]
            self.device.frame(name, before, after, now_s, msg.timestamp)
            crc_ok = after["crc"] == before["crc"] and after["dlc"] == before["dlc"]
            if name == "ECU_STATUS":
                self.guard.status_frame(crc_ok)
                return
            self.guard.command_frame(crc_ok, after["counter"] == before["counter"], now_s)
            echo = msg.data[6] | msg.data[7] << 8 if len(msg.data) == 8 else -1
            if crc_ok and self.clock == "lockstep" and echo == self._want:
                self._answers += 1  # a second answer to the same step: two senders
                if self._answers > 1:
                    self.guard.extra_answer(now_s)
            return
        accepted = sup.feed(msg, now_s)
        if accepted and msg.arbitration_id == self._inject_id:
            self.injections.apply(injection_from(self.supervisor.get("HIL_INJECT", now_s).values),
                                  now_s)

    # -- loops ----------------------------------------------------------------------------
    def run(self, stop: Stop) -> int:
        """Run to the end of the scenario (0), or until stopped (4). Held (``hold``), the
        scenario's end freezes its results and the world goes on until stopped (0)."""
        if self.clock == "lockstep":
            self._run_lockstep(stop)
        else:
            self._run_realtime(stop)
        if self.held_since is not None:
            return 0
        self._finish_scenario()
        return 0 if self.sim.done else 4

    def _finish_scenario(self) -> None:
        if self.stats.loop_started is not None:
            self.stats.loop_s = time.perf_counter() - self.stats.loop_started
        if self.sim.collision and self._last_cmd is not None:
            self._write_row(self._last_cmd)  # the impact ends the run: record its state too
        self.stats.completed = self.sim.done

    def _scenario_over(self) -> bool:
        """The loop ends: the scenario is done, and not held. A hold begins here: the trace
        and plant.json are closed as they stand at the scenario's end (what the run is judged
        on), the simulation goes on in real time with no more rows until stopped. A collision
        ends a held run too: there is nothing left to keep up."""
        if not self.sim.done or self.held_since is not None:
            return False
        if not self.hold or self.sim.collision:
            return True
        self._finish_scenario()
        if self._trace is not None:
            self._trace.close()
            self._trace = None
        if self.result_path is not None:
            self.write_result(self.result_path)
            self.result_path = None  # frozen: the hold does not rewrite the verdict's input
        self.sim.held = True
        self.held_since = time.monotonic()
        print(f"plant: scenario over at {self.sim.t_s:.2f} s; holding the rig up until stopped",
              file=sys.stderr, flush=True)
        return False

    def _step(self, step: int, cmd: EcuCommand, current: bool) -> None:
        """Apply ``cmd`` (``current``: the ECU's command is not older than the watchdog)."""
        t = self.sim.t_s
        current = current and not self.guard.latched  # a second sender: obey nobody, fade out
        throttle, brake = self.watchdog.update(current, cmd, t)
        self._write_row(cmd)
        self._last_cmd = cmd
        self.sim.advance(ActuatorCommand(
            throttle_deg=throttle,
            brake_pressure_pa=brake,
            warning=cmd.warning and current,
            mode=cmd.mode if current else 0,
            valid=current,
        ))
        self.stats.steps = step + 1
        if self.result_path is not None and time.monotonic() >= self._next_flush:
            self._next_flush = time.monotonic() + RESULT_FLUSH_S
            self.stats.loop_s = time.perf_counter() - (self.stats.loop_started or 0.0)
            self._writer.submit(self.result_path, self._result_doc())

    def _write_row(self, cmd: EcuCommand) -> None:
        """One trace row: the truth now and the ECU's command applied from now."""
        if self._trace is not None:
            diag = diagnostics_from(self.supervisor, self.sim.t_s)
            self._trace.write(self.sim.truth(), cmd, diag, self.watchdog.tripped,
                              self.guard.latched)

    def _send(self, frames: list[can.Message], step: int) -> None:
        frames = self.faults.apply(frames, step, self.sim.t_s)
        for frame in frames:
            self.bus.send(frame)
        self.stats.frames_sent += len(frames)

    def _wait_for_ecu(self, stop: Stop, frame_id: int, keep: bool = False,
                      timeout_s: float = ECU_START_TIMEOUT_S) -> None:
        """Start-up: wait until the ECU is on the bus (a frame ``frame_id`` appears); ``keep``:
        supervise what arrives meanwhile (the first step then has the ECU's command). Raises
        :class:`EcuMissing` after ``timeout_s``."""
        end = self._now() + timeout_s
        while not stop.is_set() and self._now() < end:
            msg = self.bus.recv(timeout=0.1)
            if msg is not None and keep:
                self._receive(msg, self.sim.t_s)
            if msg is not None and msg.arbitration_id == frame_id:
                return
        if not stop.is_set():
            name = "ECU_CMD" if frame_id == self._cmd_id else "ECU_STATUS"
            raise EcuMissing(f"no {name} frame of the ECU on the bus within {timeout_s:.0f} s: is "
                             "the ECU running on the same bus? (python-can's 'virtual' interface "
                             "does not span processes)")

    def _run_lockstep(self, stop: Stop) -> None:
        self._wait_for_ecu(stop, self._cmd_id)
        step = 0
        self.stats.loop_started = time.perf_counter()
        silent = 0
        ever_answered = False
        next_held = 0.0
        while not self._scenario_over() and not stop.is_set():
            if self.held_since is not None:  # held: the master keeps real time, not pace
                next_held = max(next_held, self.held_since) + self.scenario.step_s
                stop.wait(max(0.0, next_held - time.monotonic()))
            t = self.sim.t_s
            frames = self.sensor_frames(self.sim.readings(), step)
            frames.append(self.contract.encode_sync(step, t))
            self._answers, self._want = 0, step & 0xFFFF
            self._send(frames, step)
            started = time.perf_counter()
            answered = self._await_command(step, t, stop)
            if answered:
                silent = 0
                ever_answered = True
            elif not ever_answered and step + 1 >= UNANSWERED_START_STEPS:
                raise EcuMissing(f"the ECU answered none of the first {step + 1} HIL_SYNC steps "
                                 "(no ECU_CMD echoed the step counter in ECU_CMD_STEP): a "
                                 "device that does not run lock-step needs --clock realtime")
            else:
                self.stats.ecu_timeouts += 1
                silent += 1
                if silent * self.step_timeout_s >= ECU_LOST_AFTER_S:
                    raise EcuMissing(f"the ECU has not answered for {ECU_LOST_AFTER_S:.0f} s "
                                     f"(since step {step - silent + 1})")
            self.stats.wait_us.append((time.perf_counter() - started) * 1e6)
            self._step(step, command_from(self.supervisor, t), answered)
            step += 1

    def _await_command(self, step: int, t: float, stop: Stop) -> bool:
        """Receive until ECU_CMD echoes ``step``; False on timeout."""
        end = self._now() + self.step_timeout_s
        want = step & 0xFFFF
        while not stop.is_set():
            remaining = end - self._now()
            if remaining <= 0:
                # past the deadline, first take what has already arrived: a plant that was
                # itself paused (debugger, SIGSTOP) finds the ECU's answer waiting, and the
                # step goes on as if nothing happened
                remaining = 0.0
            msg = self.bus.recv(timeout=remaining)
            if msg is None and remaining == 0.0:
                return False
            if msg is None:
                continue
            self._receive(msg, t)
            if msg.arbitration_id == self._cmd_id:
                cmd = command_from(self.supervisor, t)
                if cmd.valid and cmd.step == want:
                    return True
        return False

    def _run_realtime(self, stop: Stop) -> None:
        self._wait_for_ecu(stop, self._cmd_id, keep=True)  # the start-up handshake
        clock = RealTimeClock(self.scenario.step_s, on_slack=self.stats.rt.gc.slack)
        step = 0
        stats = self.stats
        stats.loop_started = time.perf_counter()
        self._send([*self.sensor_frames(self.sim.readings(), step),
                    self.contract.encode_sync(step, self.sim.t_s)], step)
        for tick in clock.ticks(self.bus, stop):
            stats.lateness_us.append(tick.lateness_s * 1e6)
            stats.tick_times_s.append(time.monotonic())
            stats.deadline_misses += tick.skipped
            t = self.sim.t_s
            for msg, _rx in tick.frames:
                self._receive(msg, t)
            cmd = command_from(self.supervisor, t)
            self._step(step, cmd, cmd.age_s <= self.watchdog.timeout_s)
            step += 1
            if self._scenario_over():
                break
            self._send([*self.sensor_frames(self.sim.readings(), step),
                        self.contract.encode_sync(step, self.sim.t_s)], step)

    def close(self, result_path: Path | None) -> None:
        """Flush the trace and write the plant's statistics (held: written at the
        scenario's end already, and kept as they were then)."""
        if self._trace is not None:
            self._trace.close()
        if result_path is not None and self.held_since is None:
            self.write_result(result_path)

    def write_result(self, result_path: Path) -> None:
        """plant.json, atomically (the old file or the new one, never half of one); the
        periodic writes while running go through a writer thread (lcacc_ecu.node)."""
        self._writer.close()
        write_json_atomic(result_path, self._result_doc())

    def _result_doc(self) -> dict[str, object]:
        return {
            "steps": self.stats.steps,
            "completed": self.stats.completed,
            "loop_wall_s": round(self.stats.loop_s, 3),
            "ecu_timeouts": self.stats.ecu_timeouts,
            "frames_sent": self.stats.frames_sent,
            "injections": self.injections.log,
            "rejected_injections": self.injections.rejected,
            "watchdog": self.watchdog.report(),
            "command_guard": self.guard.report(),
            "device": self.device.report(),
            "secoc": self.secoc.report() if self.secoc is not None else None,
            "faults": self.faults.report(),
            "ecu_answer_us_median": percentiles(self.stats.wait_us, 1)["median"],
            "collision": bool(self.sim.collision),
            "rt": self.stats.rt.as_dict(),
            **(self.stats.timing() if self.clock == "realtime" else {}),
        }
