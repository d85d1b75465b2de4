"""The plant's powertrain: engine torque map, idle governor, torque converter and shift schedule.

Pure functions and small immutable objects; the state (engine speed, gear, timers) lives in
:class:`hil.vehicle.LongitudinalVehicle`. Equations and parameter values: docs/plant-vehicle.md.
"""

from __future__ import annotations

import functools
import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)

#: Default map axes: finer at small throttle angles where part-load torque rises steeply.
MAP_RPM: tuple[float, ...] = (
    800.0, 1000.0, 1500.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0, 4500.0, 5000.0, 5500.0,
    6000.0, 6500.0,
)
MAP_THROTTLE_DEG: tuple[float, ...] = (
    0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0, 75.0, 90.0,
)
#: Net full-load (wide-open throttle) torque of the true engine, a 2.0 l petrol: slightly below
#: the ECU's calibration curve (140, 220, 250, 250, 240, 220, 190) on purpose.
FULL_LOAD_RPM: tuple[float, ...] = (800.0, 1500.0, 2500.0, 3500.0, 4500.0, 5500.0, 6500.0)
FULL_LOAD_NM: tuple[float, ...] = (130.0, 195.0, 230.0, 238.0, 230.0, 208.0, 175.0)
#: Friction + pumping torque at closed throttle, T_f(n) = c0 + c1 (n/1000) + c2 (n/1000)^2.
FRICTION_COEFFS_NM: tuple[float, float, float] = (9.0, 3.5, 0.55)
#: Throttle-flow saturation: the air charge saturates at a throttle area ~ k * rpm.
FLOW_SATURATION_PER_RPM: float = 1.21e-4


def friction_torque_nm(
    rpm: float, coeffs: tuple[float, float, float] = FRICTION_COEFFS_NM
) -> float:
    """Engine friction and pumping torque (positive number) at closed throttle."""
    k = rpm / 1000.0
    return coeffs[0] + coeffs[1] * k + coeffs[2] * k * k


def build_torque_map(
    rpm_axis: tuple[float, ...] = MAP_RPM,
    throttle_axis: tuple[float, ...] = MAP_THROTTLE_DEG,
    full_load_rpm: tuple[float, ...] = FULL_LOAD_RPM,
    full_load_nm: tuple[float, ...] = FULL_LOAD_NM,
    friction_coeffs: tuple[float, float, float] = FRICTION_COEFFS_NM,
    saturation_per_rpm: float = FLOW_SATURATION_PER_RPM,
) -> tuple[tuple[float, ...], ...]:
    """Sample the part-load engine model into a table ``[throttle][rpm]`` of net torque (N m).

    Throttle-plate flow area A(a) = 1 - cos(a); the air charge, hence the gross (indicated)
    torque, saturates as g = A / sqrt(A^2 + (k n)^2), normalised by its value at 90 deg, so at
    low rpm a small opening already gives most of the torque. Net torque =
    g_norm * (T_full(n) + T_f(n)) - T_f(n): full load at 90 deg, engine drag -T_f at 0 deg.
    """
    t_full = np.interp(rpm_axis, full_load_rpm, full_load_nm)
    rows = []
    for alpha in throttle_axis:
        area = 1.0 - math.cos(math.radians(alpha))
        row = []
        for n, tf_full in zip(rpm_axis, t_full, strict=True):
            c = saturation_per_rpm * n
            frac = area / math.sqrt(area * area + c * c) * math.sqrt(1.0 + c * c)
            t_f = friction_torque_nm(n, friction_coeffs)
            row.append(round(frac * (float(tf_full) + t_f) - t_f, 2))
        rows.append(tuple(row))
    return tuple(rows)


DEFAULT_TORQUE_MAP: tuple[tuple[float, ...], ...] = build_torque_map()


@dataclass(frozen=True)
class TorqueMap:
    """Bilinear look-up of net engine torque over (throttle deg, rpm); clamped at the edges.

    Hand-written on purpose: the plant calls it at 500 Hz with scalars, where scipy's
    RegularGridInterpolator costs tens of microseconds per call for the same arithmetic.
    """

    throttle_deg: tuple[float, ...]
    rpm: tuple[float, ...]
    table_nm: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        if len(self.table_nm) != len(self.throttle_deg) or any(
            len(row) != len(self.rpm) for row in self.table_nm
        ):
            raise ValueError("torque map: table must be len(throttle_deg) rows of len(rpm)")
        for name, axis in (("throttle_deg", self.throttle_deg), ("rpm", self.rpm)):
            if len(axis) < 2 or any(b <= a for a, b in pairwise(axis)):
                raise ValueError(f"torque map: {name} axis must be strictly increasing, >= 2")

    @staticmethod
    def _locate(axis: tuple[float, ...], x: float) -> tuple[int, float]:
        if x <= axis[0]:
            return 0, 0.0
        if x >= axis[-1]:
            return len(axis) - 2, 1.0
        i = bisect_right(axis, x) - 1
        return i, (x - axis[i]) / (axis[i + 1] - axis[i])

    @functools.cached_property
    def _closed(self) -> tuple[int, float]:
        """Where the closed throttle (0 deg) lies on the throttle axis."""
        return self._locate(self.throttle_deg, 0.0)

    def torque_nm(self, throttle_deg: float, rpm: float) -> float:
        """Net torque at the crank (negative = engine drag)."""
        i, u = self._locate(self.throttle_deg, throttle_deg)
        j, w = self._locate(self.rpm, rpm)
        r0, r1 = self.table_nm[i], self.table_nm[i + 1]
        lo = r0[j] + w * (r0[j + 1] - r0[j])
        hi = r1[j] + w * (r1[j + 1] - r1[j])
        return lo + u * (hi - lo)

    def torque_and_drag_nm(self, throttle_deg: float, rpm: float) -> tuple[float, float]:
        """(``torque_nm(throttle_deg, rpm)``, ``torque_nm(0.0, rpm)``) with one rpm look-up:
        the plant needs both at 500 Hz (the drag is the closed-throttle torque)."""
        j, w = self._locate(self.rpm, rpm)
        table = self.table_nm
        i, u = self._locate(self.throttle_deg, throttle_deg)
        r0, r1 = table[i], table[i + 1]
        lo = r0[j] + w * (r0[j + 1] - r0[j])
        hi = r1[j] + w * (r1[j + 1] - r1[j])
        i0, u0 = self._closed
        d0, d1 = table[i0], table[i0 + 1]
        lo0 = d0[j] + w * (d0[j + 1] - d0[j])
        hi0 = d1[j] + w * (d1[j + 1] - d1[j])
        return lo + u * (hi - lo), lo0 + u0 * (hi0 - lo0)

    def scaled(self, factor: float) -> TorqueMap:
        """Same map with the positive (combustion-dominated) entries scaled; drag unchanged."""
        table = tuple(
            tuple(t * factor if t > 0.0 else t for t in row) for row in self.table_nm
        )
        return TorqueMap(self.throttle_deg, self.rpm, table)


def idle_governor_nm(rpm: float, idle_rpm: float, gain_nm_per_rpm: float, max_nm: float) -> float:
    """Extra torque the idle-air control adds below the idle speed (proportional, clamped)."""
    return min(max(gain_nm_per_rpm * (idle_rpm - rpm), 0.0), max_nm)


def rev_limit_factor(rpm: float, limit_rpm: float, band_rpm: float) -> float:
    """Fraction of combustion torque kept near the rev limiter: 1 below, 0 at the limit."""
    if rpm <= limit_rpm - band_rpm:
        return 1.0
    if rpm >= limit_rpm:
        return 0.0
    return (limit_rpm - rpm) / band_rpm


@dataclass(frozen=True)
class TorqueConverter:
    """Open torque converter (Kotwicki-style capacity form), speed ratio SR = w_turbine/w_engine.

    Drive (SR <= 1): impeller torque C(SR) w_e^2 with C = C0 up to ``knee_sr`` and falling
    linearly to 0 at SR = 1; turbine torque = TR(SR) * impeller, TR falling linearly from
    ``stall_ratio`` at SR 0 to 1 at ``coupling_sr``. Overrun (SR > 1, wheels drive the engine):
    impeller torque -C0 (w_t^2 - w_e^2), TR = 1. Continuous at SR = 1 (both zero).
    """

    capacity: float  # C0, N m / (rad/s)^2
    stall_ratio: float
    coupling_sr: float
    knee_sr: float

    def torques(self, w_engine: float, w_turbine: float) -> tuple[float, float]:
        """(impeller torque load on the engine, turbine torque into the gearbox), N m."""
        we = max(w_engine, 1e-6)
        if w_turbine <= we:
            sr = max(w_turbine, 0.0) / we
            c = self.capacity
            if sr > self.knee_sr:
                c *= (1.0 - sr) / (1.0 - self.knee_sr)
            t_imp = c * we * we
            if sr < self.coupling_sr:
                tr = self.stall_ratio - (self.stall_ratio - 1.0) * sr / self.coupling_sr
            else:
                tr = 1.0
            return t_imp, tr * t_imp
        t_imp = -self.capacity * (w_turbine * w_turbine - we * we)
        return t_imp, t_imp


class InputRpm(Sequence[float]):
    """Each gear's gearbox input rpm at one wheel speed, computed when read: the shift map
    (:meth:`ShiftSchedule.next_gear_between`) reads one or two of the six at 500 Hz."""

    __slots__ = ("_fd", "_ratios", "wheel_rad_s")

    def __init__(self, ratios: tuple[float, ...], final_drive: float) -> None:
        self._ratios, self._fd = ratios, final_drive
        self.wheel_rad_s = 0.0  # set before each read

    def __len__(self) -> int:
        return len(self._ratios)

    def __getitem__(self, i: int) -> float:  # type: ignore[override]  # no slices needed
        return self.wheel_rad_s * self._ratios[i] * self._fd * RPM_PER_RAD_S


@dataclass(frozen=True)
class ShiftSchedule:
    """Rpm-based shift map with hysteresis: thresholds blend light -> full load with throttle^2.

    Upshift (one gear at a time) when the gearbox input speed exceeds ``up(f)`` and the gear
    has been held for the dwell time; downshift (skipping gears if needed) to the highest gear
    whose input speed is at least ``down(f)``. The construction rule
    ``down * largest ratio step < up`` (checked by the params) rules out hunting.
    """

    up_light_rpm: float
    up_full_rpm: float
    down_light_rpm: float
    down_full_rpm: float

    def thresholds(self, throttle_frac: float) -> tuple[float, float]:
        """(upshift rpm, downshift rpm) at the throttle fraction 0..1."""
        f2 = min(max(throttle_frac, 0.0), 1.0) ** 2
        up = self.up_light_rpm + (self.up_full_rpm - self.up_light_rpm) * f2
        down = self.down_light_rpm + (self.down_full_rpm - self.down_light_rpm) * f2
        return up, down

    def next_gear(
        self, gear: int, rpm_per_gear: list[float], throttle_frac: float, may_upshift: bool
    ) -> int:
        """Gear (1-based) to select, from the gearbox input rpm each gear would have now."""
        up, down = self.thresholds(throttle_frac)
        return self.next_gear_between(gear, rpm_per_gear, up, down, may_upshift)

    @staticmethod
    def next_gear_between(
        gear: int, rpm_per_gear: Sequence[float], up: float, down: float, may_upshift: bool
    ) -> int:
        """:meth:`next_gear` with the :meth:`thresholds` already computed (``up``, ``down``):
        the plant holds the throttle over many internal steps and computes them once. Reads
        ``rpm_per_gear`` only where it compares (:class:`InputRpm` computes on demand)."""
        if gear > 1 and rpm_per_gear[gear - 1] < down:
            for g in range(gear - 1, 0, -1):
                if rpm_per_gear[g - 1] >= down:
                    return g
            return 1
        if may_upshift and gear < len(rpm_per_gear) and rpm_per_gear[gear - 1] > up:
            return gear + 1
        return gear
