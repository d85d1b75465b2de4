"""The plant simulation: host dynamics, traffic, driver and sensors composed into one step.

One ``advance(cmd)`` is one ECU period (``scenario.step_s``): traffic (IDM, on the host too)
and the host's longitudinal dynamics advance together in ``SUBSTEP_S`` sub-steps under the
command (the host integrates at its own 500 Hz inside); then the driver looks at the new state
and the ECU's warning and decides (turn signal, steering, pedals); then the sensors read. Pure
Python, no clock, no randomness beyond the scenario's seed: the same scenario and the same
commands give identical truth rows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

from hil.plant.driver import Driver, DriverSpec
from hil.plant.lateral import LateralMotion, camera, lane_centre
from hil.plant.sensors import HostTruth, SensorReadings, Sensors, SensorSpec, TrackTruth
from hil.plant.traffic import (
    Body,
    Traffic,
    TrafficVehicle,
    VehicleSpec,
    assign_roles,
    overlaps,
    role_gap,
)
from hil.plant.vehicle import LongitudinalVehicle, PlantVehicleParams
from hil.trace import TRUTH_COLUMNS
from lcacc_ecu.can.contract import InjectCommand
from lcacc_ecu.core import lane
from lcacc_ecu.core.types import Lane, LaneCamera, Role

__all__ = ["TRUTH_COLUMNS", "ActuatorCommand", "SensorReadings", "Simulation"]


SUBSTEP_S = 0.01  # traffic/host coupling step (100 Hz); the host integrates at 500 Hz inside
PEDAL_FULL_BRAKE_PA = 1.0e7  # driver's brake pedal fully pressed: 100 bar (~9 m/s^2)
_ROLE_KEYS = {Role.LO: "lo", Role.LD: "ld", Role.RO: "ro", Role.RD: "rd"}


@dataclass(frozen=True)
class ActuatorCommand:
    """What the ECU commanded (decoded by the plant node)."""

    throttle_deg: float = 0.0
    brake_pressure_pa: float = 0.0
    warning: bool = False  # ECU lane-change warning (the driver model reacts to it)
    mode: int = 0  # core.types.Mode value
    valid: bool = False  # False: no command received -> throttle 0, brake 0 (watchdog)


class World(Protocol):
    """What the plant needs of a scenario (``hil.scenario.schema.Scenario`` is one): the plant
    does not depend on the scenario files, the scenario files depend on the plant's specs."""

    @property
    def duration_s(self) -> float: ...
    @property
    def step_s(self) -> float: ...
    @property
    def seed(self) -> int: ...
    @property
    def lanes(self) -> int: ...
    @property
    def lane_width_m(self) -> float: ...
    @property
    def grade_pct(self) -> float: ...
    @property
    def host_lane(self) -> int: ...
    @property
    def host_speed_mps(self) -> float: ...
    @property
    def host_length_m(self) -> float: ...
    @property
    def host_width_m(self) -> float: ...
    @property
    def driver(self) -> DriverSpec: ...
    @property
    def vehicles(self) -> tuple[VehicleSpec, ...]: ...
    @property
    def sensors(self) -> SensorSpec: ...
    @property
    def plant(self) -> Mapping[str, float]: ...


class Simulation:
    """The whole plant for one scenario, advanced one ECU period at a time."""

    def __init__(self, scenario: World, lane_done_offset_m: float) -> None:
        """``lane_done_offset_m``: the driver completes a lane change this close to the new
        lane's centre (the ECU's ``modes.lane_done_offset_m``: the one value of the ECU's
        calibration the world needs, so the world does not depend on the ECU's Params)."""
        sc = self.scenario = scenario
        self.step_s = sc.step_s
        self.t_s = 0.0
        self.done = False
        self.held = False  # lcacc run --hold: the world goes on past the scenario's end
        self.collision = False
        self._steps = 0
        self._n_sub = max(1, round(sc.step_s / SUBSTEP_S))
        self._grade_rad = math.atan(sc.grade_pct / 100.0)
        self.host = LongitudinalVehicle(PlantVehicleParams().deviated(**sc.plant),
                                        speed_mps=sc.host_speed_mps, position_m=0.0)
        self.traffic = Traffic(sc.vehicles, sc.lane_width_m, sc.lanes)
        self.driver = Driver(sc.driver, LateralMotion(lane_centre(sc.host_lane, sc.lane_width_m)),
                             sc.lane_width_m, sc.lanes, lane_done_offset_m)
        self.sensors = Sensors(sc.sensors, sc.step_s, sc.seed)
        self._applied = (0.0, 0.0)
        self._ids = {v.name: i + 1 for i, v in enumerate(self.traffic.vehicles)}
        self._roles_cache: tuple[tuple[int, int, int | None], dict[Role, TrafficVehicle | None]] \
            | None = None
        self._drive(warning=False)
        self._readings = self._measure()

    # ---- geometry -----------------------------------------------------------------------
    def _host_body(self, t_s: float) -> Body:
        sc = self.scenario
        return Body(self.host.position_m, self.host.speed_mps, sc.host_length_m,
                    self.driver.lateral.state(t_s).y_m, sc.host_width_m)

    def _lanes(self) -> tuple[int, int | None]:
        """(origin, destination) lanes the roles refer to right now."""
        m = self.driver.maneuver
        if m is not None:
            return m.origin, m.destination
        own, _ = self.driver.camera(self.t_s)
        side = 1 if self.scenario.sensors.default_side == "left" else -1
        for cand in (own + side, own - side):
            if 0 <= cand < self.scenario.lanes:
                return own, cand
        return own, None

    def _roles(self) -> dict[Role, TrafficVehicle | None]:
        """Role vehicles now (read-only). Cached per step and (origin, destination): traffic
        and the host's position change only in :meth:`advance`, the lanes with the driver's
        decisions and injections, so driver, sensors and truth share one assignment."""
        origin, dest = self._lanes()
        key = (self._steps, origin, dest)
        if self._roles_cache is None or self._roles_cache[0] != key:
            roles = assign_roles(self.traffic, self.t_s, self._host_body(self.t_s), origin, dest)
            self._roles_cache = (key, roles)
        return self._roles_cache[1]

    def _watched_accel(self, roles: dict[Role, TrafficVehicle | None]) -> float | None:
        watch = self.driver.plan.watch
        vehicle = self.traffic.by_name(watch) if watch else roles[Role.LO]
        return None if vehicle is None else vehicle.a_mps2

    # ---- stepping -----------------------------------------------------------------------
    def _actuators(self, cmd: ActuatorCommand) -> tuple[float, float]:
        """ECU command with the driver's pedal override (brake pedal beats everything)."""
        throttle, brake = (cmd.throttle_deg, cmd.brake_pressure_pa) if cmd.valid else (0.0, 0.0)
        d = self.driver
        if d.gas_pedal > 0.0:
            throttle = max(throttle, d.gas_pedal * self.host.params.throttle_max_deg)
            brake = 0.0
        if d.brake_pedal > 0.0:
            throttle = 0.0
            brake = max(brake, d.brake_pedal * PEDAL_FULL_BRAKE_PA)
        return throttle, brake

    def advance(self, cmd: ActuatorCommand) -> None:
        """One ECU period under ``cmd``: driver, traffic + host dynamics, lateral, sensors."""
        if self.done and not self.held:
            return
        t0 = self.t_s
        throttle, brake = self._applied = self._actuators(cmd)
        dt = self.step_s / self._n_sub
        for k in range(self._n_sub):
            ts = t0 + k * dt
            self.traffic.advance(ts, dt, self._host_body(ts))
            self.host.advance(throttle, brake, dt, self._grade_rad)
            host = self._host_body(ts + dt)
            # overlaps() of the bodies only where the lengths already overlap (the same test)
            if any(abs(host.x_m - v.x_m) < (host.length_m + v.spec.length_m) / 2.0
                   and overlaps(host, v.body(ts + dt)) for v in self.traffic.vehicles):
                self.collision = True
        self._steps += 1
        self.t_s = self._steps * self.step_s
        self._drive(cmd.warning)
        self.done = self.done or self.collision or self.t_s >= self.scenario.duration_s - 1e-9
        self._readings = self._measure()

    def _drive(self, warning: bool) -> None:
        """The driver looks at the new state (and the ECU's last warning) and decides, so the
        state at ``t_s`` already holds his decision at ``t_s``."""
        self.driver.observe(self.t_s)
        self.driver.decide(self.t_s, warning, self._watched_accel(self._roles()))

    def inject(self, command: InjectCommand, value: float) -> None:
        """Live driver input from ``lcacc inject`` (SI units); a value or command the driver
        cannot take raises ValueError and changes nothing."""
        self.driver.inject(command, value, self.t_s)

    # ---- outputs ------------------------------------------------------------------------
    def _camera(self) -> tuple[int, float]:
        return camera(self.driver.lateral.state(self.t_s).y_m, self.scenario.lane_width_m,
                      self.scenario.lanes)

    def _measure(self) -> SensorReadings:
        sc, host = self.scenario, self._host_body(self.t_s)
        index, offset = self._camera()
        tracks: dict[Role, TrackTruth | None] = {}
        for role, v in self._roles().items():
            if v is None:
                tracks[role] = None
                continue
            rel = self.traffic.lane(v, self.t_s) - index
            tracks[role] = TrackTruth(
                gap_m=role_gap(v, self.t_s, host), speed_mps=v.v_mps, accel_mps2=v.a_mps2,
                lane=Lane.OWN if rel == 0 else (Lane.LEFT if rel > 0 else Lane.RIGHT),
                object_id=self._ids[v.name], lateral_m=v.y_m(self.t_s) - host.y_m,
                v2v=v.spec.v2v,
            )
        cam = LaneCamera(valid=True, age_s=0.0, lat_offset_m=offset,
                         lane_width_m=sc.lane_width_m, lane_index=index)
        truth = HostTruth(self.host.speed_mps, self.host.accel_mps2, self.host.engine_rpm,
                          self.host.gear)
        return self.sensors.measure(truth, tracks, cam, self.driver.inputs(), self.t_s)

    def readings(self) -> SensorReadings:
        """What the sensors emit at ``t_s`` (computed once per step, so calls are free)."""
        return self._readings

    def truth(self) -> dict[str, float | str]:
        """The true state at ``t_s``, keyed by ``TRUTH_COLUMNS`` (NaN where a role is absent)."""
        host = self._host_body(self.t_s)
        lat = self.driver.lateral.state(self.t_s)
        index, offset = self._camera()
        m = self.driver.maneuver
        progress = (lane.progress(offset, self.scenario.lane_width_m, index, m.origin,
                                  m.direction) if m is not None else 0.0)
        origin, dest = self._lanes()
        row: dict[str, float | str] = {
            "t_s": self.t_s, "v_host_mps": self.host.speed_mps,
            "a_host_mps2": self.host.accel_mps2, "lat_pos_m": lat.y_m,
            "lane_index": float(index), "lane_progress": progress,
            "turn_signal": float(int(self.driver.turn_signal)),
        }
        roles = self._roles()
        for role, key in _ROLE_KEYS.items():
            v = roles[role]
            row[f"gap_{key}_m"] = role_gap(v, self.t_s, host) if v is not None else math.nan
            row[f"v_{key}_mps"] = v.v_mps if v is not None else math.nan
        lo = roles[Role.LO]
        d = self.driver
        row.update({
            "throttle_applied_deg": self._applied[0], "brake_applied_pa": self._applied[1],
            "engine_rpm": self.host.engine_rpm, "gear": float(self.host.gear),
            "collision": float(self.collision), "lc_phase": str(d.phase),
            "x_host_m": host.x_m, "lat_vel_mps": lat.vy_mps, "origin_lane": float(origin),
            "dest_lane": math.nan if dest is None else float(dest),
            "a_lo_mps2": lo.a_mps2 if lo is not None else math.nan,
            "throttle_actual_deg": self.host.throttle_deg,
            "brake_actual_pa": self.host.brake_pressure_pa,
            "set_speed_mps": d.set_speed_mps, "acc_main": float(d.acc_main),
            "pedal_brake": d.brake_pedal, "pedal_gas": d.gas_pedal, "time_gap_set_s": d.time_gap_s,
        })
        return row
