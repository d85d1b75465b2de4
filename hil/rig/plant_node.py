"""The plant process: simulation <-> CAN frames; time master in lock-step.

Every step: the sensors' readings go out as frames (at their DBC cycle times), then a HIL
sync frame with the step counter and simulated time; the scenario's and live-injected frame
faults (``hil.rig.frame_faults``) disturb them on the way out. In lock-step the plant then
waits up to the watchdog time (at least ``LOCKSTEP_MIN_WAIT_S``) for the ECU's command frame
echoing that counter; in real time it paces itself on absolute deadlines and applies the latest
good command.

**Watchdog** (:class:`Watchdog`, docs/faults.md): no ECU command for ``watchdog_s`` (lock-step:
the step's answer did not come within the step's wait; real time: the last good
ECU_CMD is older than that) -> the throttle is released at once and the ECU's last brake
request is ramped out linearly over ``WATCHDOG_BRAKE_RELEASE_S`` (an ESC fading out an external
deceleration request: neither a sudden release behind a braking leader nor a dead ECU's brake
held forever). Trips, the first trip's time and the steps without command go to plant.json;
the ECU coming back is picked up on its next command. Each step appends one row (truth + the
ECU's decoded outputs and diagnostics) to the trace.
"""

from __future__ import annotations

import csv
import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import can

from hil.plant.simulation import ActuatorCommand, SensorReadings, Simulation
from hil.rig.frame_faults import FrameFaults
from hil.scenario.faults import FaultError, FaultSpec
from hil.scenario.schema import Scenario
from hil.trace import TRACE_COLUMNS
from lcacc_ecu.can.contract import (
    PLANT_CONSUMED,
    Contract,
    EcuCommand,
    FaultKind,
    InjectCommand,
    command_from,
    diagnostics_from,
    injection_from,
)
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.clock import RealTimeClock
from lcacc_ecu.core.types import Mode, Role

ECU_START_TIMEOUT_S = 20.0  # lock-step: an ECU process needs ~2 s to import and join
ECU_LOST_AFTER_S = 30.0  # lock-step: give up on an ECU silent this long (a restart takes ~3 s)
DEFAULT_WATCHDOG_S = 0.3  # six ECU periods: beyond the ~130 ms bus stalls seen in real time
LOCKSTEP_MIN_WAIT_S = 1.0  # lock-step answers take ~1 ms; 1 s is only ever a dead or stuck ECU
WATCHDOG_BRAKE_RELEASE_S = 1.0  # a tripped watchdog fades the last ECU brake out over this


class EcuMissing(RuntimeError):
    """Lock-step cannot go on: no ECU answers on the bus."""


_ROLE_MESSAGES = {Role.LO: "OBJ_LO", Role.LD: "OBJ_LD", Role.RO: "OBJ_RO", Role.RD: "OBJ_RD"}


@dataclass
class PlantStats:
    steps: int = 0
    ecu_timeouts: int = 0
    frames_sent: int = 0
    injections: list[list[Any]] = field(default_factory=list)
    rejected_injections: int = 0
    completed: bool = False
    wait_us: list[float] = field(default_factory=list)
    loop_started: float | None = None  # perf_counter at the first step (after start-up)
    loop_s: float = 0.0  # wall time of the stepping loop alone


@dataclass
class Watchdog:
    """No ECU command for ``timeout_s`` -> throttle 0, the last brake request ramped out.

    Pure: ``update`` gets whether a command is current and the simulated time as values.
    """

    timeout_s: float = DEFAULT_WATCHDOG_S
    release_s: float = WATCHDOG_BRAKE_RELEASE_S
    trips: int = 0
    first_trip_s: float | None = None
    steps_tripped: int = 0
    recoveries: int = 0
    tripped_at_s: float | None = None
    _brake_pa: float = 0.0  # last brake request of a current command

    @property
    def tripped(self) -> bool:
        return self.tripped_at_s is not None

    def update(self, current: bool, cmd: EcuCommand, t_s: float) -> tuple[float, float]:
        """(throttle, brake) to apply at ``t_s``; ``current``: the ECU's command is current."""
        if current:
            if self.tripped:
                self.recoveries += 1
            self.tripped_at_s = None
            self._brake_pa = cmd.brake_pressure_pa
            return cmd.throttle_deg, cmd.brake_pressure_pa
        if not self.tripped:
            self.trips += 1
            self.tripped_at_s = t_s
            if self.first_trip_s is None:
                self.first_trip_s = t_s
        self.steps_tripped += 1
        fade = 1.0 - (t_s - self.tripped_at_s) / self.release_s  # type: ignore[operator]
        return 0.0, self._brake_pa * min(1.0, max(0.0, fade))

    def report(self) -> dict[str, Any]:
        return {"timeout_s": self.timeout_s, "trips": self.trips,
                "first_trip_s": None if self.first_trip_s is None else round(self.first_trip_s, 3),
                "steps_without_command": self.steps_tripped, "recoveries": self.recoveries}


def ecu_columns(cmd: EcuCommand) -> dict[str, Any]:
    """The ECU's outputs as trace columns (as decoded from the bus; diagnostics and the
    watchdog are added by the node)."""
    return {
        "mode": Mode(cmd.mode).name if cmd.valid else "NONE",
        "a_des_mps2": cmd.a_des_mps2,
        "throttle_deg": cmd.throttle_deg,
        "brake_pa": cmd.brake_pressure_pa,
        "lambda_lo": cmd.lambda_lo,
        "lambda_ld": cmd.lambda_ld,
        "warning": int(cmd.warning),
        "warning_mask": cmd.warning_mask,
        "ecu_valid": int(cmd.valid),
        "ecu_inputs_valid": int(cmd.inputs_valid and cmd.valid),
        "degraded": cmd.degraded if cmd.valid else 0,
        "takeover": int(cmd.takeover and cmd.valid),
        "time_gap_eff_s": cmd.time_gap_s if cmd.valid else math.nan,
    }


class PlantNode:
    """Runs a scenario's simulation against an ECU on ``bus``."""

    def __init__(
        self,
        bus: can.BusABC,
        scenario: Scenario,
        clock: str = "lockstep",
        watchdog_s: float | None = None,
        trace_path: Path | None = None,
    ) -> None:
        self.bus = bus
        self.scenario = scenario
        self.clock = clock
        timeout = watchdog_s if watchdog_s is not None else scenario.watchdog_s
        self.watchdog = Watchdog(timeout)
        # lock-step: a step waits for its answer at least LOCKSTEP_MIN_WAIT_S of wall time, so a
        # busy machine does not turn a deterministic run into one with a missed command
        self.step_timeout_s = max(timeout, LOCKSTEP_MIN_WAIT_S)
        self.sim = Simulation(scenario)
        self.contract = Contract()
        self.supervisor = Supervisor(PLANT_CONSUMED)
        self.faults = FrameFaults(scenario.faults)
        self.stats = PlantStats()
        db = load_database()
        self._db = db
        self._cmd_id = db.get_message_by_name("ECU_CMD").frame_id
        self._inject_id = db.get_message_by_name("HIL_INJECT").frame_id
        step = scenario.step_s
        self._every = {
            name: max(1, round((db.get_message_by_name(name).cycle_time or 50) / 1e3 / step))
            for name in (*_ROLE_MESSAGES.values(), "HOST_STATE", "LANE_CAMERA", "DRIVER_INPUTS")
        }
        self._last_cmd: EcuCommand | None = None
        self._trace_file: IO[str] | None = None
        self._trace: csv.DictWriter | None = None
        if trace_path is not None:
            self._trace_file = trace_path.open("w", newline="")
            self._trace = csv.DictWriter(self._trace_file, fieldnames=TRACE_COLUMNS,
                                         extrasaction="ignore")
            self._trace.writeheader()

    # -- frames ---------------------------------------------------------------------------
    def sensor_frames(self, readings: SensorReadings, step: int) -> list[can.Message]:
        """The frames due at ``step``; a dropped track (None) is not sent."""
        c, every = self.contract, self._every
        frames: list[can.Message] = []
        for role, name in _ROLE_MESSAGES.items():
            track = readings.tracks.get(role)
            if track is not None and step % every[name] == 0:
                frames += c.encode_track(role, track)
        if step % every["HOST_STATE"] == 0:
            frames.append(c.encode_host(readings.host))
        if step % every["LANE_CAMERA"] == 0:
            frames.append(c.encode_camera(readings.camera))
        if step % every["DRIVER_INPUTS"] == 0:
            frames.append(c.encode_driver(readings.driver))
        return frames

    def _receive(self, msg: can.Message, now_s: float) -> None:
        accepted = self.supervisor.feed(msg, now_s)
        if accepted and msg.arbitration_id == self._inject_id:
            inj = injection_from(self.supervisor.get("HIL_INJECT", now_s).values)
            if inj.command is InjectCommand.FAULT:
                self._inject_fault(inj.fault_kind, inj.target_id, inj.duration_s, inj.value,
                                   now_s)
            else:
                command = inj.command.name.lower()
                self.sim.inject(command, inj.value)
                self.stats.injections.append([round(now_s, 3), command, inj.value])

    def _inject_fault(self, kind: FaultKind, target_id: int, duration_s: float, value: float,
                      now_s: float) -> None:
        """A live ``lcacc inject fault``: from now for ``duration_s`` (0: until released by
        kind none on the same message). A fault that cannot apply is counted, not fatal."""
        entry: list[Any] = [round(now_s, 3), "fault", kind.name.lower(), target_id, duration_s]
        try:
            name = self._db.get_message_by_frame_id(target_id).name
            entry[3] = name
            if kind is FaultKind.NONE:
                self.faults.release(name, now_s)
            else:
                seed = self.scenario.seed * 1000 + len(self.stats.injections)
                self.faults.add(FaultSpec(name, kind, now_s, duration_s, value, seed))
        except (KeyError, FaultError) as exc:
            self.stats.rejected_injections += 1
            entry.append(f"rejected: {exc}")
        self.stats.injections.append(entry)

    # -- loops ----------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> int:
        """Run to the end of the scenario (0), or until stopped (4)."""
        if self.clock == "lockstep":
            self._run_lockstep(stop)
        else:
            self._run_realtime(stop)
        if self.stats.loop_started is not None:
            self.stats.loop_s = time.perf_counter() - self.stats.loop_started
        if self.sim.collision and self._last_cmd is not None:
            self._write_row(self._last_cmd)  # the impact ends the run: record its state too
        self.stats.completed = self.sim.done
        return 0 if self.sim.done else 4

    def _step(self, step: int, cmd: EcuCommand, current: bool) -> None:
        """Apply ``cmd`` (``current``: the ECU's command is not older than the watchdog)."""
        t = self.sim.t_s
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

    def _write_row(self, cmd: EcuCommand) -> None:
        """One trace row: the truth now and the ECU's command applied from now."""
        if self._trace is None:
            return
        diag = diagnostics_from(self.supervisor, self.sim.t_s)
        self._trace.writerow({
            **self.sim.truth(), **ecu_columns(cmd),
            "ecu_rejects": sum(v for k, v in diag.rejected.items() if k != "unknown"),
            "ecu_input_valid": diag.input_valid_mask, "ecu_spoofed": diag.spoofed,
            "watchdog": int(self.watchdog.tripped)})

    def _send(self, frames: list[can.Message], step: int) -> None:
        frames = self.faults.apply(frames, step, self.sim.t_s)
        for frame in frames:
            self.bus.send(frame)
        self.stats.frames_sent += len(frames)

    def _wait_for_ecu(self, stop: threading.Event, timeout_s: float = ECU_START_TIMEOUT_S) -> bool:
        """Lock-step start: wait until the ECU is on the bus (its command frames appear)."""
        end = time.monotonic() + timeout_s
        while not stop.is_set() and time.monotonic() < end:
            msg = self.bus.recv(timeout=0.1)
            if msg is not None and msg.arbitration_id == self._cmd_id:
                return True
        return False

    def _run_lockstep(self, stop: threading.Event) -> None:
        if not self._wait_for_ecu(stop):
            raise EcuMissing(f"no ECU frame on the bus within {ECU_START_TIMEOUT_S:.0f} s: is the "
                             "ECU on the same bus? (python-can's 'virtual' interface does not "
                             "span processes)")
        step = 0
        self.stats.loop_started = time.perf_counter()
        silent = 0
        while not self.sim.done and not stop.is_set():
            t = self.sim.t_s
            frames = self.sensor_frames(self.sim.readings(), step)
            frames.append(self.contract.encode_sync(step, t))
            self._send(frames, step)
            started = time.perf_counter()
            answered = self._await_command(step, t, stop)
            if answered:
                silent = 0
            else:
                self.stats.ecu_timeouts += 1
                silent += 1
                if silent * self.step_timeout_s >= ECU_LOST_AFTER_S:
                    raise EcuMissing(f"the ECU has not answered for {ECU_LOST_AFTER_S:.0f} s "
                                     f"(since step {step - silent + 1})")
            self.stats.wait_us.append((time.perf_counter() - started) * 1e6)
            self._step(step, command_from(self.supervisor, t), answered)
            step += 1

    def _await_command(self, step: int, t: float, stop: threading.Event) -> bool:
        """Receive until ECU_CMD echoes ``step``; False on timeout."""
        end = time.monotonic() + self.step_timeout_s
        want = step & 0xFFFF
        while not stop.is_set():
            remaining = end - time.monotonic()
            if remaining <= 0:
                return False
            msg = self.bus.recv(timeout=remaining)
            if msg is None:
                continue
            self._receive(msg, t)
            if msg.arbitration_id == self._cmd_id:
                cmd = command_from(self.supervisor, t)
                if cmd.valid and cmd.step == want:
                    return True
        return False

    def _run_realtime(self, stop: threading.Event) -> None:
        clock = RealTimeClock(self.scenario.step_s)
        step = 0
        self.stats.loop_started = time.perf_counter()
        self._send([*self.sensor_frames(self.sim.readings(), step),
                    self.contract.encode_sync(step, self.sim.t_s)], step)
        for tick in clock.ticks(self.bus, stop):
            t = self.sim.t_s
            for msg, _rx in tick.frames:
                self._receive(msg, t)
            cmd = command_from(self.supervisor, t)
            self._step(step, cmd, cmd.age_s <= self.watchdog.timeout_s)
            step += 1
            if self.sim.done:
                break
            self._send([*self.sensor_frames(self.sim.readings(), step),
                        self.contract.encode_sync(step, self.sim.t_s)], step)

    def close(self, result_path: Path | None) -> None:
        """Flush the trace and write the plant's statistics."""
        if self._trace_file is not None:
            self._trace_file.close()
        if result_path is not None:
            wait = sorted(self.stats.wait_us)
            result = {
                "steps": self.stats.steps,
                "completed": self.stats.completed,
                "loop_wall_s": round(self.stats.loop_s, 3),
                "ecu_timeouts": self.stats.ecu_timeouts,
                "frames_sent": self.stats.frames_sent,
                "injections": self.stats.injections,
                "rejected_injections": self.stats.rejected_injections,
                "watchdog": self.watchdog.report(),
                "faults": self.faults.report(),
                "ecu_answer_us_median": wait[len(wait) // 2] if wait else None,
                "collision": bool(self.sim.collision),
            }
            result_path.write_text(json.dumps(result, indent=1))
