"""Radar: which role vehicles the host's radars see, and what they report (OBJ_xx).

Three fields of view, as on a production car: a long-range front radar (narrow beam, far), its
mid-range beam (wide, near) and the rear corner radars (one wide zone looking back). A vehicle is
seen when its nearest point lies in a zone: bumper-to-bumper gap as the longitudinal distance,
the centre-to-centre lateral offset, the bearing measured from the zone's axis (forward for a
leader, backward for a rear vehicle). A vehicle beside the host (gap near 0 in the next lane) is
outside every zone: the radar blind spot V2V fills. Radar measures gap and relative speed (with
seeded Gaussian noise), not acceleration; a latency of whole steps is a delay line and seeded
frame dropouts leave a step's frame unsent.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from lcacc_ecu.core.types import ROLES, Lane, RadarObject, Role

REAR_ROLES = (Role.RO, Role.RD)


@dataclass(frozen=True)
class RadarSpec:
    """The radars of one scenario (defaults: a typical 77 GHz front radar and rear corners)."""

    front_range_m: float = 200.0  # long-range beam
    front_fov_deg: float = 18.0  # full opening angle (+-9 deg)
    near_range_m: float = 70.0  # mid-range beam of the front radar
    near_fov_deg: float = 90.0  # +-45 deg
    rear_range_m: float = 80.0  # rear corner radars
    rear_fov_deg: float = 150.0  # +-75 deg about the rearward axis
    gap_noise_m: float = 0.0  # standard deviations
    rel_speed_noise_mps: float = 0.0
    latency_s: float = 0.0  # rounded to whole steps
    dropout: float = 0.0  # probability that a frame is not sent in a step


@dataclass(frozen=True)
class RadarTruth:
    """True relation of one role vehicle to the host, as the radar geometry needs it."""

    gap_m: float  # bumper to bumper, >= 0
    lateral_m: float  # centre-to-centre lateral offset (any sign)
    rel_speed_mps: float  # v_object - v_host
    lane: Lane
    object_id: int


def _in_zone(gap_m: float, lateral_m: float, range_m: float, fov_deg: float) -> bool:
    distance = math.hypot(gap_m, lateral_m)
    bearing = math.degrees(math.atan2(abs(lateral_m), max(gap_m, 0.0)))
    return distance <= range_m and bearing <= fov_deg / 2.0


def visible(spec: RadarSpec, role: Role, gap_m: float, lateral_m: float) -> bool:
    """True when a role vehicle lies inside one of the radar zones that look its way."""
    if role in REAR_ROLES:
        return _in_zone(gap_m, lateral_m, spec.rear_range_m, spec.rear_fov_deg)
    return (_in_zone(gap_m, lateral_m, spec.front_range_m, spec.front_fov_deg)
            or _in_zone(gap_m, lateral_m, spec.near_range_m, spec.near_fov_deg))


class Radar:
    """Turns the roles' truth into radar reports, one call per simulation step.

    Draws a fixed number of samples every step (noise and dropout per role), so the noise
    depends only on the seed and the step count."""

    def __init__(self, spec: RadarSpec, step_s: float, seed: np.random.SeedSequence) -> None:
        self.spec = spec
        self.step_s = step_s
        self.latency_steps = round(spec.latency_s / step_s)
        noise_seq, drop_seq = seed.spawn(2)
        self._noise = np.random.default_rng(noise_seq)
        self._drop = np.random.default_rng(drop_seq)
        self._line: deque[dict[Role, RadarObject]] = deque(maxlen=self.latency_steps + 1)

    def _report(self, role: Role, truth: RadarTruth | None, n: list[float]) -> RadarObject:
        s = self.spec
        age = self.latency_steps * self.step_s  # data age when the frame leaves
        if truth is None or not visible(s, role, truth.gap_m, truth.lateral_m):
            return RadarObject(present=False, valid=True, age_s=age)
        return RadarObject(
            present=True, valid=True, age_s=age,
            gap_m=max(truth.gap_m + s.gap_noise_m * n[0], 0.0),
            rel_speed_mps=truth.rel_speed_mps + s.rel_speed_noise_mps * n[1],
            lane=truth.lane, object_id=truth.object_id,
        )

    def measure(self, truths: dict[Role, RadarTruth | None]) -> dict[Role, RadarObject | None]:
        """This step's reports (None: the frame is dropped); call exactly once per step."""
        n = self._noise.standard_normal((len(Role), 2)).tolist()
        drops = self._drop.random(len(Role)).tolist()
        self._line.append({r: self._report(r, truths.get(r), n[r]) for r in ROLES})
        delayed = self._line[0]  # oldest: latency_steps old once the line has filled
        return {r: (None if drops[r] < self.spec.dropout else delayed[r]) for r in ROLES}
