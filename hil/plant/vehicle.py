"""The plant's host vehicle, longitudinal: the "true" car the ECU's inverse model approximates.

Forces on the car (positive forward), at a fixed internal step (500 Hz by default):

    m_eff dv/dt = F_drive - F_brake - 0.5 rho CdA v^2 - m g cos(th) (f0 + f2 v^2) - m g sin(th)

F_drive comes from a 2-D engine map through a torque converter (open below a lock-up speed,
so the car can start from rest and creeps at idle) and a six-speed gearbox with a shift
schedule, shift torque reduction and driveline efficiency; F_brake from line pressure through a
dead time and a first-order lag. Tyre forces are capped at mu * normal load (driven axle for
traction, all wheels for braking). Rolling resistance and brakes are friction: they hold the car
at rest but never push it backwards, so v >= 0 always (the plant has no reverse; on an uphill a
stopped car is held, like hill-hold). No randomness anywhere. Details: docs/plant-vehicle.md.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

from hil.plant.brakes import BrakeActuator, FirstOrderLag
from hil.plant.powertrain import (
    DEFAULT_TORQUE_MAP,
    MAP_RPM,
    MAP_THROTTLE_DEG,
    RPM_PER_RAD_S,
    InputRpm,
    ShiftSchedule,
    TorqueConverter,
    TorqueMap,
    idle_governor_nm,
    rev_limit_factor,
)
from lcacc_ecu.core.params import _Section, p


@dataclass(frozen=True)
class PlantVehicleParams(_Section):
    """The nominal real car, declared like the ECU's parameters (``lcacc_ecu.core.params``):
    each value with its source, reason and rules; the ECU's calibration in brackets.
    docs/plant-vehicle.md's table is generated from it (tools/gen_param_table.py)."""

    _prefix = "plant"
    # Body and tyres
    mass_kg: float = p(1650.0, "chosen", "mid-size car, driver + 1 passenger + fuel",
                       gt=0.0)
    cd_a_m2: float = p(0.70, "chosen", "Cd 0.31 x 2.25 m^2 frontal area", ge=0.0)
    air_density: float = p(1.2, "chosen", "kg/m^3, sea level, 20 degC", gt=0.0)
    roll_f0: float = p(0.0105, "chosen", "tyre rolling resistance at low speed [f_roll 0.012, "
                       "constant]", ge=0.0)
    roll_f2_s2pm2: float = p(3.0e-6, "chosen", "speed-squared term: f = 0.0128 at 100 km/h",
                             ge=0.0)
    wheel_radius_m: float = p(0.312, "chosen", "205/55 R16 dynamic radius", gt=0.0)
    wheel_inertia_kgm2: float = p(4.0, "chosen", "four wheels with tyres and discs, 1.0 each "
                                  "[rot_inertia_factor 1.05]", ge=0.0)
    gravity_mps2: float = p(9.81, "chosen", "standard gravity", gt=0.0)
    tyre_mu: float = p(1.0, "chosen", "dry asphalt: braking capped near 1 g", gt=0.0)
    driven_axle_share: float = p(0.6, "chosen", "front-wheel drive, static front-axle load share",
                                 gt=0.0, le=1.0)
    cg_height_m: float = p(0.55, "chosen", "load transfer off the driven front axle when "
                           "accelerating", ge=0.0)
    wheelbase_m: float = p(2.70, "chosen", "mid-size car", gt=0.0)
    # Engine
    engine_inertia_kgm2: float = p(0.20, "chosen", "crank, flywheel, converter impeller", gt=0.0)
    torque_map_throttle_deg: tuple[float, ...] = p(MAP_THROTTLE_DEG, "chosen", "throttle axis "
                                                   "of the engine map", ge=0.0)
    torque_map_rpm: tuple[float, ...] = p(MAP_RPM, "chosen", "engine-speed axis of the engine "
                                          "map", gt=0.0)
    torque_map_nm: tuple[tuple[float, ...], ...] = p(
        DEFAULT_TORQUE_MAP, "chosen", "build_torque_map(): a physical part-load model sampled "
        "into a table, a little weaker than the ECU's engine_max_torque_nm curve")
    throttle_max_deg: float = p(90.0, "chosen", "plate fully open", gt=0.0)
    throttle_lag_s: float = p(0.05, "chosen", "electronic throttle body + intake manifold "
                              "filling", ge=0.0)
    idle_rpm: float = p(700.0, "chosen", "idle-air control target", gt=0.0)
    idle_gain_nm_per_rpm: float = p(0.5, "chosen", "idle-air control, proportional", ge=0.0)
    idle_max_torque_nm: float = p(60.0, "chosen", "idle-air control authority", ge=0.0)
    rev_limit_rpm: float = p(6500.0, "chosen", "fuel cut, faded in over the band below", gt=0.0)
    rev_limit_band_rpm: float = p(200.0, "chosen", "fade-in band of the fuel cut", gt=0.0)
    engine_min_rpm: float = p(300.0, "chosen", "floor of the engine speed state (no stall "
                              "model)", ge=0.0)
    # Torque converter with lock-up clutch
    tc_capacity_nms2: float = p(2.85e-3, "chosen", "N m/(rad/s)^2: absorbs ~245 N m at a "
                                "2800 rpm stall", gt=0.0)
    tc_stall_ratio: float = p(2.0, "chosen", "torque multiplication at stall", ge=1.0)
    tc_coupling_sr: float = p(0.85, "chosen", "speed ratio where multiplication ends",
                              gt=0.0, le=1.0)
    tc_knee_sr: float = p(0.8, "chosen", "speed ratio where capacity starts falling to 0 at "
                          "SR = 1", gt=0.0, lt=1.0)
    lockup_min_gear: int = p(2, "chosen", "lock-up clutch never closes in 1st", ge=1)
    lockup_on_rpm: float = p(1200.0, "chosen", "closes above this gearbox input speed", gt=0.0)
    lockup_off_rpm: float = p(1000.0, "chosen", "opens below this one (hysteresis)", gt=0.0)
    # Gearbox
    final_drive: float = p(3.94, "chosen", "front-drive final ratio", gt=0.0)
    gear_ratios: tuple[float, ...] = p((3.58, 2.09, 1.39, 1.03, 0.84, 0.69), "chosen",
                                       "six-speed automatic", gt=0.0)
    driveline_eff: float = p(0.91, "chosen", "drive: F = T i eta / r; overrun: "
                             "F = T i / (r eta)", gt=0.0, le=1.0)
    upshift_light_rpm: float = p(2000.0, "chosen", "shift map, throttle 0", gt=0.0)
    upshift_full_rpm: float = p(5800.0, "chosen", "shift map, full throttle", gt=0.0)
    downshift_light_rpm: float = p(1050.0, "chosen", "shift map, throttle 0", gt=0.0)
    downshift_full_rpm: float = p(2800.0, "chosen", "kick-down at full throttle", gt=0.0)
    shift_time_s: float = p(0.35, "chosen", "torque phase + inertia phase of a clutch-to-clutch "
                            "shift", ge=0.0)
    shift_torque_factor: float = p(0.3, "chosen", "engine torque kept during a shift (positive "
                                   "part)", ge=0.0, le=1.0)
    shift_dwell_s: float = p(1.0, "chosen", "minimum time in a gear before the next upshift",
                             ge=0.0)
    initial_gear_min_rpm: float = p(1500.0, "chosen", "gear=None: highest gear with at least "
                                    "this rpm [gear_est_min_rpm 1500]", gt=0.0)
    # Brakes
    brake_gain_n_per_pa: float = p(1.55e-3, "chosen", "100 bar -> 15.5 kN = 9.4 m/s^2", gt=0.0)
    brake_max_pa: float = p(1.5e7, "chosen", "150 bar line-pressure limit", gt=0.0)
    brake_lag_s: float = p(0.05, "chosen", "pressure build-up of the brake actuator (first "
                           "order)", ge=0.0)
    brake_dead_time_s: float = p(0.02, "chosen", "transport delay of the brake actuator", ge=0.0)
    # Integration
    internal_dt_s: float = p(0.002, "chosen", "500 Hz fixed step", gt=0.0)

    def __post_init__(self) -> None:
        super().__post_init__()  # the rules of every field, then _rules
        _ = self.torque_map  # a bad table fails here, not in the first step

    def _rules(self) -> Iterator[tuple[bool, str, str]]:
        ratios = self.gear_ratios
        yield bool(ratios), "gear_ratios", "must not be empty"
        yield (list(ratios) == sorted(ratios, reverse=True), "gear_ratios",
               "must be decreasing (1st gear first)")
        step = max((a / b for a, b in pairwise(ratios)), default=1.0)
        for load in ("light", "full"):
            up = getattr(self, f"upshift_{load}_rpm")
            down = getattr(self, f"downshift_{load}_rpm")
            yield (down * step < up, f"downshift_{load}_rpm",
                   f"times the largest ratio step {step:.3f} must stay below "
                   f"upshift_{load}_rpm, or the gearbox would hunt")
        yield (self.lockup_off_rpm <= self.lockup_on_rpm, "lockup_off_rpm",
               "must be <= lockup_on_rpm")

    @functools.cached_property
    def torque_map(self) -> TorqueMap:
        """The engine map as a look-up object (derived, not a field: ``==`` and ``replace``
        see the table values only)."""
        return TorqueMap(self.torque_map_throttle_deg, self.torque_map_rpm, self.torque_map_nm)

    def deviated(
        self,
        *,
        mass_factor: float = 1.0,
        drag_factor: float = 1.0,
        roll_factor: float = 1.0,
        torque_factor: float = 1.0,
        brake_factor: float = 1.0,
    ) -> PlantVehicleParams:
        """A plant that differs from this one: mass, CdA, both rolling-resistance terms, the
        positive engine-map entries (drag kept) and the brake gain, each times its factor."""
        for name, f in (("mass_factor", mass_factor), ("drag_factor", drag_factor),
                        ("roll_factor", roll_factor), ("torque_factor", torque_factor),
                        ("brake_factor", brake_factor)):
            if not (math.isfinite(f) and f > 0.0):
                raise ValueError(f"{name}: must be finite and > 0 (got {f!r})")
        return dataclasses.replace(
            self,
            mass_kg=self.mass_kg * mass_factor,
            cd_a_m2=self.cd_a_m2 * drag_factor,
            roll_f0=self.roll_f0 * roll_factor,
            roll_f2_s2pm2=self.roll_f2_s2pm2 * roll_factor,
            torque_map_nm=self.torque_map.scaled(torque_factor).table_nm,
            brake_gain_n_per_pa=self.brake_gain_n_per_pa * brake_factor,
        )


def _finite_or_zero(x: float) -> float:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return 0.0
    return x if math.isfinite(x) else 0.0


class LongitudinalVehicle:
    """The host car's longitudinal state, advanced at the fixed internal step.

    Inputs are clamped (throttle 0..throttle_max_deg, brake 0..brake_max_pa); a non-finite (or
    non-numeric) throttle, brake or grade counts as 0. Time advances in whole internal steps: a
    ``dt_s`` that is not a multiple of ``internal_dt_s`` leaves its remainder for the next call,
    so the simulated time never drifts from the sum of the requested ``dt_s`` by more than one
    internal step.
    """

    def __init__(
        self,
        params: PlantVehicleParams,
        speed_mps: float = 0.0,
        position_m: float = 0.0,
        gear: int | None = None,
    ) -> None:
        self.params = params
        p = params
        speed_mps = _finite_or_zero(speed_mps)
        if speed_mps < 0.0:
            raise ValueError("speed_mps must be >= 0 (the plant has no reverse)")
        n_gears = len(p.gear_ratios)
        if gear is not None and not 1 <= gear <= n_gears:
            raise ValueError(f"gear must be 1..{n_gears} or None")
        self._dt = p.internal_dt_s
        self._v = speed_mps
        self._x = float(position_m)
        self._a = 0.0
        self._steps = 0
        self._carry = 0.0
        self._gear = gear if gear is not None else self._initial_gear(speed_mps)
        self._since_shift = p.shift_dwell_s  # may upshift at once
        self._shift_left = 0.0
        self._shift_from_ratio = 0.0
        self._shifts = 0
        self._throttle = FirstOrderLag(p.throttle_lag_s, self._dt)
        self._brake = BrakeActuator(p.brake_dead_time_s, p.brake_lag_s, self._dt,
                                    p.brake_gain_n_per_pa)
        self._converter = TorqueConverter(p.tc_capacity_nms2, p.tc_stall_ratio, p.tc_coupling_sr,
                                          p.tc_knee_sr)
        self._input_rpm = InputRpm(p.gear_ratios, p.final_drive)
        self._schedule = ShiftSchedule(p.upshift_light_rpm, p.upshift_full_rpm,
                                       p.downshift_light_rpm, p.downshift_full_rpm)
        w_t = self._turbine_w()
        self._locked = (self._gear >= p.lockup_min_gear
                        and w_t * RPM_PER_RAD_S >= p.lockup_on_rpm)
        self._w_e = w_t if self._locked else max(w_t, p.idle_rpm / RPM_PER_RAD_S)
        self._t_engine = 0.0
        self._f_drive = 0.0
        self._f_brake = 0.0
        self._f_resist = 0.0
        # Constant subexpressions of _step, evaluated once with the very same operations (so
        # the 500 Hz loop gives bit-identical results); params are fixed from here on.
        self._r2 = p.wheel_radius_m ** 2
        self._m_eff0 = p.mass_kg + p.wheel_inertia_kgm2 / self._r2
        self._mg = p.mass_kg * p.gravity_mps2
        self._k_aero = 0.5 * p.air_density * p.cd_a_m2
        self._w_e_min = p.engine_min_rpm / RPM_PER_RAD_S
        self._eff_overrun = 1.0 / p.driveline_eff

    # ----------------------------------------------------------------- read-only state
    @property
    def position_m(self) -> float:
        return self._x

    @property
    def speed_mps(self) -> float:
        return self._v

    @property
    def accel_mps2(self) -> float:
        """dv/dt over the last internal step."""
        return self._a

    @property
    def engine_rpm(self) -> float:
        return self._w_e * RPM_PER_RAD_S

    @property
    def gear(self) -> int:
        return self._gear

    @property
    def time_s(self) -> float:
        """Simulated time since construction (whole internal steps)."""
        return self._steps * self._dt

    @property
    def shift_count(self) -> int:
        """Number of gear changes so far."""
        return self._shifts

    @property
    def lockup_closed(self) -> bool:
        return self._locked

    @property
    def throttle_deg(self) -> float:
        """Actual throttle plate angle (after its lag)."""
        return self._throttle.value

    @property
    def brake_pressure_pa(self) -> float:
        """Actual brake line pressure (after dead time and lag)."""
        return self._brake.pressure_pa

    def snapshot(self) -> dict[str, Any]:
        """Plain values for traces."""
        return {
            "time_s": self.time_s,
            "position_m": self._x,
            "speed_mps": self._v,
            "accel_mps2": self._a,
            "engine_rpm": self.engine_rpm,
            "engine_torque_nm": self._t_engine,
            "gear": self._gear,
            "shifting": self._shift_left > 0.0,
            "lockup_closed": self._locked,
            "throttle_deg": self._throttle.value,
            "brake_pressure_pa": self._brake.pressure_pa,
            "drive_force_n": self._f_drive,
            "brake_force_n": self._f_brake,
            "resistance_force_n": self._f_resist,
        }

    # ----------------------------------------------------------------- dynamics
    def advance(self, throttle_deg: float, brake_pressure_pa: float, dt_s: float,
                grade_rad: float = 0.0) -> None:
        """Hold the inputs for ``dt_s`` seconds and integrate in internal steps."""
        dt_s = _finite_or_zero(dt_s)
        if dt_s < 0.0:
            raise ValueError("dt_s must be >= 0")
        p = self.params
        thr = min(max(_finite_or_zero(throttle_deg), 0.0), p.throttle_max_deg)
        brk = min(max(_finite_or_zero(brake_pressure_pa), 0.0), p.brake_max_pa)
        grade = _finite_or_zero(grade_rad)
        total = self._carry + dt_s
        n = math.floor(total / self._dt + 1e-9)
        self._carry = max(total - n * self._dt, 0.0)
        if n <= 0:
            return
        # Everything below is constant while the inputs are held.
        normal = self._mg * math.cos(grade)
        f_grade = self._mg * math.sin(grade)
        up, down = self._schedule.thresholds(thr / p.throttle_max_deg)  # TCU reads the pedal
        for _ in range(n):
            self._step(thr, brk, normal, f_grade, up, down)

    def _turbine_w(self, gear: int | None = None) -> float:
        p = self.params
        g = self._gear if gear is None else gear
        return self._v / p.wheel_radius_m * p.gear_ratios[g - 1] * p.final_drive

    def _initial_gear(self, v: float) -> int:
        p = self.params
        for g in range(len(p.gear_ratios), 0, -1):
            w = v / p.wheel_radius_m * p.gear_ratios[g - 1] * p.final_drive
            if w * RPM_PER_RAD_S >= p.initial_gear_min_rpm:
                return g
        return 1

    def _update_gear(self, up_rpm: float, down_rpm: float) -> None:
        """Shift map at the thresholds of the held throttle (ShiftSchedule.next_gear_between);
        no new shift starts while one is under way."""
        if self._shift_left > 0.0:
            return
        p = self.params
        rpm = self._input_rpm
        rpm.wheel_rad_s = self._v / p.wheel_radius_m
        gear = self._gear
        may_up = self._since_shift >= p.shift_dwell_s
        new = self._schedule.next_gear_between(gear, rpm, up_rpm, down_rpm, may_up)
        if new != gear:
            self._shift_from_ratio = p.gear_ratios[gear - 1] * p.final_drive
            self._gear = new
            self._shifts += 1
            self._since_shift = 0.0
            self._shift_left = p.shift_time_s

    def _shift_blend(self, ratio: float) -> tuple[float, float]:
        """(effective overall ratio, combustion-torque factor) now; (ratio, 1) when not shifting.

        During a shift the ratio moves from the old to the new one along a half cosine (the
        inertia phase) while the combustion torque dips smoothly to ``shift_torque_factor`` at
        mid-shift and back, so wheel force and engine speed stay continuous.
        """
        p = self.params
        if self._shift_left <= 0.0 or p.shift_time_s <= 0.0:
            return ratio, 1.0
        s = 1.0 - self._shift_left / p.shift_time_s
        blend = 0.5 - 0.5 * math.cos(math.pi * s)
        dip = 1.0 - (1.0 - p.shift_torque_factor) * math.sin(math.pi * s) ** 2
        return self._shift_from_ratio + (ratio - self._shift_from_ratio) * blend, dip

    def _update_lockup(self, w_t: float) -> None:
        """Open below ``lockup_off_rpm`` or in 1st; close above ``lockup_on_rpm`` only outside
        a shift and once the converter no longer multiplies torque (small slip)."""
        p = self.params
        rpm_t = w_t * RPM_PER_RAD_S
        if self._gear < p.lockup_min_gear:
            locked = False
        elif self._locked:
            locked = rpm_t >= p.lockup_off_rpm
        else:
            locked = (rpm_t >= p.lockup_on_rpm and self._shift_left <= 0.0
                      and w_t >= p.tc_coupling_sr * self._w_e)
        self._locked = locked

    def _engine_torque(self, thr_deg: float, w_e: float, shift_factor: float) -> float:
        """Net crank torque incl. idle governor, rev limiter and shift torque reduction."""
        p = self.params
        rpm = w_e * RPM_PER_RAD_S
        # t_drag: closed-throttle drag (negative), the map at 0 deg
        t_map, t_drag = p.torque_map.torque_and_drag_nm(thr_deg, rpm)
        t_comb = (t_map - t_drag) * rev_limit_factor(rpm, p.rev_limit_rpm, p.rev_limit_band_rpm)
        t_comb *= shift_factor
        t_idle = idle_governor_nm(rpm, p.idle_rpm, p.idle_gain_nm_per_rpm, p.idle_max_torque_nm)
        return t_drag + t_comb + t_idle

    def _step(self, thr_cmd: float, brk_cmd: float, normal: float, f_grade: float,
              up_rpm: float, down_rpm: float) -> None:
        """One internal step; ``normal``, ``f_grade`` and the shift thresholds are the held
        inputs' constants from :meth:`advance`."""
        p = self.params
        dt = self._dt
        thr = self._throttle.step(thr_cmd)
        f_brake_raw = self._brake.step(brk_cmd)
        self._update_gear(up_rpm, down_rpm)
        ratio, shift_factor = self._shift_blend(p.gear_ratios[self._gear - 1] * p.final_drive)
        v = self._v
        w_t = v / p.wheel_radius_m * ratio
        was_locked = self._locked
        self._update_lockup(w_t)
        m_eff = self._m_eff0
        if self._locked:
            self._w_e = w_t  # rigid coupling (closing jump accepted, see docs)
            t_e = self._engine_torque(thr, w_t, shift_factor)
            t_gearbox = t_e
            m_eff += p.engine_inertia_kgm2 * ratio * ratio / self._r2
        else:
            w_e = w_t if was_locked else self._w_e
            w_min = self._w_e_min
            w_e = self._w_e = w_min if w_min > w_e else w_e  # max(): see below
            t_e = self._engine_torque(thr, w_e, shift_factor)
            t_imp, t_gearbox = self._converter.torques(w_e, w_t)
        eff = p.driveline_eff if t_gearbox >= 0.0 else self._eff_overrun
        f_drive = t_gearbox * ratio * eff / p.wheel_radius_m
        transfer = p.mass_kg * self._a * p.cg_height_m / p.wheelbase_m  # last step's accel
        # min() and max() written out, with their very results (max(a, b) is b only if b > a):
        # six calls a step at 500 Hz were a sixth of the step's time
        load = normal * p.driven_axle_share - transfer
        f_trac = p.tyre_mu * (0.0 if load < 0.0 else load)
        f_drive = -f_trac if -f_trac > f_drive else f_drive
        f_drive = f_trac if f_trac < f_drive else f_drive
        pushed = -f_drive
        spare = p.tyre_mu * normal - (0.0 if pushed < 0.0 else pushed)
        spare = 0.0 if spare < 0.0 else spare
        f_brake = spare if spare < f_brake_raw else f_brake_raw
        f_roll = normal * (p.roll_f0 + p.roll_f2_s2pm2 * v * v)
        f_aero = self._k_aero * v * v
        f_active = f_drive - f_aero - f_grade  # forces with a direction of their own
        f_friction = f_roll + f_brake  # oppose motion; static up to this value at rest
        moving = v > 0.0 or f_active > f_friction  # else held at rest by friction
        a = (f_active - f_friction) / m_eff if moving else 0.0
        v_new = v + a * dt
        v_new = 0.0 if v_new < 0.0 else v_new
        self._x += 0.5 * (v + v_new) * dt
        self._a = (v_new - v) / dt
        self._v = v_new
        if not self._locked:
            w_e = self._w_e + dt * (t_e - t_imp) / p.engine_inertia_kgm2
            w_min = self._w_e_min
            self._w_e = w_min if w_min > w_e else w_e
        self._t_engine = t_e
        self._f_drive = f_drive
        self._f_brake = f_brake
        self._f_resist = f_aero + f_roll + f_grade
        self._steps += 1
        self._since_shift += dt
        left = self._shift_left - dt
        self._shift_left = 0.0 if left < 0.0 else left
