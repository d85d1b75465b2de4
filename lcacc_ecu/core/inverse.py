"""Inverse longitudinal model: desired acceleration -> throttle angle or brake pressure.

Calibration (``params.vehicle``), all forces at the wheels, flat road:

    m_eff * a = F_engine - F_brake - F_aero - F_roll
    F_engine  = T_e * i_gear * i_final * eta / r_wheel
    T_e       = f * T_max(rpm) - (1 - f) * T_drag,   f = (throttle / throttle_max) ** exponent
    F_brake   = brake_gain * P_brake
    F_aero    = 0.5 * rho * CdA * v^2,   F_roll = f_roll * m * g,   m_eff = m * rot_inertia_factor

So full throttle gives the full-load curve and a closed throttle gives the engine drag (the
coast line). :func:`forward_accel` is this model forward; :class:`InverseModel` inverts it.
Above the coast line the throttle is used, below it the brake, with a hysteresis band
(``switch_hysteresis_mps2``) around the coast line: inside the band the actuator chosen last
stays in charge (and simply coasts), so a_des hovering near the coast line does not chatter.

Gear 0 (neutral) or a gear outside the calibration is treated as unknown: the gear is then
estimated from the speed as the highest gear keeping the engine at or above
``gear_est_min_rpm`` (gear 1 if none does). A missing engine speed (<= 0 or not finite) is
computed from speed and gear.
"""

from __future__ import annotations

import bisect
import math

from lcacc_ecu.core.params import Vehicle

GRAVITY = 9.81
_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)


class _Calibration:
    """Derived constants and the forces shared by the forward and the inverse model."""

    def __init__(self, p: Vehicle) -> None:
        self.p = p
        self.m_eff = p.mass_kg * p.rot_inertia_factor
        self.f_roll = p.f_roll * p.mass_kg * GRAVITY
        self.k_aero = 0.5 * p.air_density * p.cd_a_m2
        self.rpm_axis = [float(x) for x in p.engine_rpm]
        self.tmax_axis = [float(x) for x in p.engine_max_torque_nm]
        self.creep_v = [float(x) for x in p.creep_speed_mps] if p.creep_line else []
        self.creep_a = [float(x) for x in p.creep_accel_mps2]

    def gear(self, speed_mps: float, gear: int) -> int:
        """The reported gear if calibrated, else the estimate from speed."""
        n = len(self.p.gear_ratios)
        if 1 <= gear <= n:
            return gear
        for g in range(n, 0, -1):
            if self.rpm_from_speed(speed_mps, g) >= self.p.gear_est_min_rpm:
                return g
        return 1

    def ratio(self, gear: int) -> float:
        """Overall ratio engine -> wheel, times the driveline efficiency, over the wheel radius."""
        p = self.p
        return p.gear_ratios[gear - 1] * p.final_drive * p.driveline_eff / p.wheel_radius_m

    def rpm_from_speed(self, speed_mps: float, gear: int) -> float:
        p = self.p
        return speed_mps / p.wheel_radius_m * p.gear_ratios[gear - 1] * p.final_drive \
            * _RAD_S_TO_RPM

    def torque_max(self, speed_mps: float, gear: int, engine_rpm: float) -> float:
        rpm = engine_rpm
        if not (math.isfinite(rpm) and rpm > 0.0):
            rpm = self.rpm_from_speed(speed_mps, gear)
        return _interp(rpm, self.rpm_axis, self.tmax_axis)

    def resistance(self, speed_mps: float) -> float:
        return self.k_aero * speed_mps * speed_mps + self.f_roll

    def coast_accel(self, speed_mps: float, gear: int) -> float:
        """Closed throttle, brakes off, flat road: first gear's creep line where calibrated,
        else the engine's drag through the gearbox."""
        if self.on_creep_line(gear):
            return _interp(speed_mps, self.creep_v, self.creep_a)
        return (-self.p.engine_drag_torque_nm * self.ratio(gear) - self.resistance(speed_mps)) \
            / self.m_eff

    def on_creep_line(self, gear: int) -> bool:
        """First gear with a calibrated creep line: the throttle acts between that line and
        full load (:meth:`creep_fraction`), not between the engine's drag and full load."""
        return gear == 1 and bool(self.creep_v)

    def full_accel(self, speed_mps: float, gear: int, engine_rpm: float) -> float:
        """Full throttle, brakes off, flat road."""
        return (self.torque_max(speed_mps, gear, engine_rpm) * self.ratio(gear)
                - self.resistance(speed_mps)) / self.m_eff

    def creep_fraction(self, a_des: float, a_creep: float, speed_mps: float, gear: int,
                       engine_rpm: float) -> float:
        """On the creep line (``a_creep``, :meth:`coast_accel`): the torque fraction f with
        a_des = a_creep + f (a_full - a_creep), clamped to 0..1."""
        span = self.full_accel(speed_mps, gear, engine_rpm) - a_creep
        return min(max((a_des - a_creep) / span, 0.0), 1.0) if span > 0.0 else 0.0


def _interp(x: float, xs: list[float], ys: list[float]) -> float:
    """Piecewise-linear interpolation, flat beyond the ends (numpy.interp without the call cost)."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect.bisect_right(xs, x)
    x0, x1 = xs[i - 1], xs[i]
    return ys[i - 1] + (ys[i] - ys[i - 1]) * (x - x0) / (x1 - x0)


def _clean_speed(speed_mps: float) -> float:
    return speed_mps if math.isfinite(speed_mps) and speed_mps > 0.0 else 0.0


def forward_accel(
    p: Vehicle, throttle_deg: float, brake_pa: float, speed_mps: float, gear: int,
    engine_rpm: float,
) -> float:
    """The calibration forward: acceleration produced by a throttle angle and brake pressure."""
    cal = _Calibration(p)
    v = _clean_speed(speed_mps)
    g = cal.gear(v, gear)
    frac = float((min(max(throttle_deg, 0.0), p.throttle_max_deg) / p.throttle_max_deg)
                 ** p.throttle_exponent)
    brake = p.brake_gain_n_per_pa * min(max(brake_pa, 0.0), p.brake_max_pa)
    if cal.on_creep_line(g):
        a0 = cal.coast_accel(v, g)
        return a0 + frac * (cal.full_accel(v, g, engine_rpm) - a0) - brake / cal.m_eff
    torque = frac * cal.torque_max(v, g, engine_rpm) - (1.0 - frac) * p.engine_drag_torque_nm
    return (torque * cal.ratio(g) - brake - cal.resistance(v)) / cal.m_eff


class InverseModel:
    """a_des -> (throttle_deg, brake_pressure_pa): :meth:`actuate` is pure (the last actuator
    passed in and out), :meth:`command` keeps the last actuator itself."""

    def __init__(self, p: Vehicle) -> None:
        self.p = p
        self._cal = _Calibration(p)
        self._last: str | None = None  # "throttle" or "brake" once a choice was made

    def reset(self) -> None:
        """Forget the last actuator choice (the next call decides on the coast line alone)."""
        self._last = None

    def coast_accel(self, speed_mps: float, gear: int) -> float:
        """Deceleration at closed throttle and released brake (engine drag + resistance)."""
        v = _clean_speed(speed_mps)
        return self._cal.coast_accel(v, self._cal.gear(v, gear))

    def brake_only(self, a_des: float, speed_mps: float, gear: int) -> float:
        """Brake pressure for a_des with the throttle closed (used by the FAULT ramp)."""
        v = _clean_speed(speed_mps)
        a_coast = self._cal.coast_accel(v, self._cal.gear(v, gear))
        pressure = self._cal.m_eff * (a_coast - a_des) / self.p.brake_gain_n_per_pa
        return min(max(pressure, 0.0), self.p.brake_max_pa)

    def command(
        self, a_des: float, speed_mps: float, gear: int, engine_rpm: float
    ) -> tuple[float, float]:
        """Throttle angle (deg) or brake pressure (Pa) realising ``a_des``; never both > 0.
        Remembers the actuator in charge (see :meth:`actuate` for the pure form)."""
        throttle, brake, self._last = self.actuate(a_des, speed_mps, gear, engine_rpm, self._last)
        return throttle, brake

    def saturated(self, throttle_deg: float, brake_pa: float, miss_mps2: float) -> bool:
        """The actuator is at its stop in the direction the car falls short (``miss_mps2`` > 0:
        accelerates less than wanted): integrating that miss would only wind up."""
        p = self.p
        return ((miss_mps2 > 0.0 and throttle_deg >= p.throttle_max_deg)
                or (miss_mps2 < 0.0 and brake_pa >= p.brake_max_pa))

    def actuate(
        self, a_des: float, speed_mps: float, gear: int, engine_rpm: float, last: str | None
    ) -> tuple[float, float, str | None]:
        """:meth:`command` without memory: the actuator in charge last cycle in (``None``:
        none yet), (throttle, brake, the actuator in charge now) out."""
        if not math.isfinite(a_des):
            return 0.0, 0.0, last
        cal, p = self._cal, self.p
        v = _clean_speed(speed_mps)
        g = cal.gear(v, gear)
        a_coast = cal.coast_accel(v, g)
        band = p.switch_hysteresis_mps2
        if last == "brake":
            use_throttle = a_des > a_coast + band
        elif last == "throttle":
            use_throttle = a_des >= a_coast - band
        else:
            use_throttle = a_des >= a_coast
        if not use_throttle:
            pressure = cal.m_eff * (a_coast - a_des) / p.brake_gain_n_per_pa
            return 0.0, min(max(pressure, 0.0), p.brake_max_pa), "brake"
        if cal.on_creep_line(g):
            frac = cal.creep_fraction(a_des, a_coast, v, g, engine_rpm)
        else:  # the drag model, as the paper's inverse model writes it
            torque = (cal.m_eff * a_des + cal.resistance(v)) / cal.ratio(g)
            drag = p.engine_drag_torque_nm
            frac = (torque + drag) / (cal.torque_max(v, g, engine_rpm) + drag)
            frac = min(max(frac, 0.0), 1.0)
        return p.throttle_max_deg * frac ** (1.0 / p.throttle_exponent), 0.0, "throttle"
