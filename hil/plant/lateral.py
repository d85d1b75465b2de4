"""Lateral motion of a vehicle during a lane change, and the lane camera it implies.

A manoeuvre is a quintic (minimum-jerk) path in the lateral position y between two boundary
states (y, dy/dt, d2y/dt2): from the current state to rest at a lane centre. Starting from rest
at a lane centre it is the classic 10s^3 - 15s^4 + 6s^5 profile; starting from a moving state
(a driver steering back mid-manoeuvre) position, velocity and acceleration stay continuous.

Conventions (shared with the ECU): lanes are numbered from the right-most (0) leftwards, y is
positive to the left and 0 is the centre of lane 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


def lane_centre(lane: int, lane_width_m: float) -> float:
    """Lateral position of the centre of ``lane``."""
    return lane * lane_width_m


def lane_of(y_m: float, lane_width_m: float, n_lanes: int) -> int:
    """Lane the point ``y_m`` is in (a point exactly on a line belongs to the left lane)."""
    lane = math.floor(y_m / lane_width_m + 0.5)  # an int: same as min(max(lane, 0), n - 1)
    return 0 if lane < 0 else (n_lanes - 1 if lane > n_lanes - 1 else lane)


def camera(y_m: float, lane_width_m: float, n_lanes: int) -> tuple[int, float]:
    """Camera signals for a vehicle centre at ``y_m``: (lane_index, lat_offset_m, + left)."""
    index = lane_of(y_m, lane_width_m, n_lanes)
    return index, y_m - lane_centre(index, lane_width_m)


@dataclass(frozen=True)
class LateralState:
    """Lateral position, velocity and acceleration at one instant."""

    y_m: float
    vy_mps: float = 0.0
    ay_mps2: float = 0.0


@dataclass(frozen=True)
class QuinticProfile:
    """Quintic path from ``start`` at ``t0_s`` to rest at ``y_end_m`` after ``duration_s``.

    Before ``t0_s`` the start state is held; after the end, rest at ``y_end_m``.
    """

    t0_s: float
    duration_s: float
    start: LateralState
    y_end_m: float

    def __post_init__(self) -> None:
        if not self.duration_s > 0.0:
            raise ValueError(f"duration_s must be > 0 (got {self.duration_s!r})")

    @cached_property
    def _coeffs(self) -> np.ndarray:
        """Polynomial coefficients c0..c5 in tau = t - t0 meeting both boundary states."""
        d, s = self.duration_s, self.start
        c0, c1, c2 = s.y_m, s.vy_mps, s.ay_mps2 / 2.0
        # Remaining three from y(D) = y_end, y'(D) = 0, y''(D) = 0.
        m = np.array([
            [d**3, d**4, d**5],
            [3 * d**2, 4 * d**3, 5 * d**4],
            [6 * d, 12 * d**2, 20 * d**3],
        ])
        rhs = np.array([
            self.y_end_m - (c0 + c1 * d + c2 * d**2),
            -(c1 + 2 * c2 * d),
            -(2 * c2),
        ])
        c3, c4, c5 = np.linalg.solve(m, rhs)
        return np.array([c0, c1, c2, c3, c4, c5])

    @cached_property
    def _coeff_floats(self) -> tuple[float, ...]:
        """:attr:`_coeffs` as plain floats: the same IEEE products and sums in :meth:`state`
        as with numpy scalars, without numpy's per-operation overhead."""
        return tuple(float(c) for c in self._coeffs)

    @cached_property
    def _end_state(self) -> LateralState:
        return LateralState(self.y_end_m)

    @property
    def end_s(self) -> float:
        return self.t0_s + self.duration_s

    def state(self, t_s: float) -> LateralState:
        """Lateral state at time ``t_s``."""
        if t_s <= self.t0_s:
            return self.start
        if t_s >= self.end_s:
            return self._end_state
        c0, c1, c2, c3, c4, c5 = self._coeff_floats
        tau = t_s - self.t0_s
        y = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
        vy = c1 + tau * (2 * c2 + tau * (3 * c3 + tau * (4 * c4 + tau * 5 * c5)))
        ay = 2 * c2 + tau * (6 * c3 + tau * (12 * c4 + tau * 20 * c5))
        return LateralState(y, vy, ay)


class LateralMotion:
    """Lateral state of one vehicle: at rest in a lane or following a quintic manoeuvre."""

    def __init__(self, y_m: float) -> None:
        self._rest = LateralState(y_m)
        self._profile: QuinticProfile | None = None

    def state(self, t_s: float) -> LateralState:
        return self._rest if self._profile is None else self._profile.state(t_s)

    def steer_to(self, y_end_m: float, t_s: float, duration_s: float) -> QuinticProfile:
        """Start a new manoeuvre now from the current state (continuous in y, y', y'')."""
        self._profile = QuinticProfile(t_s, duration_s, self.state(t_s), y_end_m)
        return self._profile

    def moving(self, t_s: float) -> bool:
        """True while a manoeuvre is in progress at ``t_s``."""
        return self._profile is not None and t_s < self._profile.end_s
