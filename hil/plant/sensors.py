"""Sensors: radar + V2V object tracks per role, host state, lane camera and driver inputs.

Object tracks get a range limit, seeded Gaussian noise, a latency of whole steps (a delay line)
and seeded frame dropouts; host state gets seeded noise; camera and driver inputs are exact.
The random streams come from ``numpy.random.SeedSequence(seed)`` and draw a fixed number of
samples every step, so a run's noise depends only on the seed and the step count.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from lcacc_ecu.core.types import DriverInputs, HostState, Lane, LaneCamera, ObjectTrack, Role


@dataclass(frozen=True)
class SensorSpec:
    """Sensor imperfections of one scenario (all off by default, range 150 m)."""

    range_m: float = 150.0  # radar/V2V range: objects farther away are reported absent
    gap_noise_m: float = 0.0  # standard deviations
    speed_noise_mps: float = 0.0
    accel_noise_mps2: float = 0.0
    host_speed_noise_mps: float = 0.0
    host_accel_noise_mps2: float = 0.0
    latency_s: float = 0.0  # rounded to whole steps
    dropout: float = 0.0  # probability that a track frame is not sent in a step
    default_side: str = "left"  # destination lane outside a manoeuvre


@dataclass(frozen=True)
class TrackTruth:
    """True relation of one role vehicle to the host."""

    gap_m: float
    speed_mps: float
    accel_mps2: float
    lane: Lane
    object_id: int


@dataclass(frozen=True)
class HostTruth:
    speed_mps: float
    accel_mps2: float
    engine_rpm: float
    gear: int


@dataclass(frozen=True)
class SensorReadings:
    """What the sensors emit this step (after latency/noise/dropout)."""

    host: HostState
    camera: LaneCamera
    driver: DriverInputs
    tracks: dict[Role, ObjectTrack | None]  # None = frame dropped this step (not sent)


class Sensors:
    """Turns the true state into sensor readings, one call per simulation step."""

    def __init__(self, spec: SensorSpec, step_s: float, seed: int) -> None:
        self.spec = spec
        self.step_s = step_s
        self.latency_steps = round(spec.latency_s / step_s)
        noise_seq, drop_seq = np.random.SeedSequence(seed).spawn(2)
        self._noise = np.random.default_rng(noise_seq)
        self._drop = np.random.default_rng(drop_seq)
        self._line: deque[dict[Role, ObjectTrack]] = deque(maxlen=self.latency_steps + 1)

    def _track(self, truth: TrackTruth | None, v_host: float, n: list[float]) -> ObjectTrack:
        s = self.spec
        age = self.latency_steps * self.step_s  # data age when the frame leaves
        if truth is None or truth.gap_m > s.range_m:
            return ObjectTrack(present=False, valid=True, age_s=age)
        speed = max(truth.speed_mps + s.speed_noise_mps * n[1], 0.0)
        return ObjectTrack(
            present=True,
            valid=True,
            age_s=age,
            gap_m=max(truth.gap_m + s.gap_noise_m * n[0], 0.0),
            rel_speed_mps=truth.speed_mps - v_host + s.speed_noise_mps * n[2],
            speed_mps=speed,
            accel_mps2=truth.accel_mps2 + s.accel_noise_mps2 * n[3],
            lane=truth.lane,
            object_id=truth.object_id,
        )

    def measure(
        self,
        host: HostTruth,
        tracks: dict[Role, TrackTruth | None],
        camera: LaneCamera,
        driver: DriverInputs,
    ) -> SensorReadings:
        """Readings for this step; call exactly once per step."""
        s = self.spec
        # Plain floats (tolist): the same values and IEEE arithmetic as numpy scalars, cheaper.
        n = self._noise.standard_normal((len(Role) + 1, 4)).tolist()
        drops = self._drop.random(len(Role)).tolist()
        self._line.append({r: self._track(tracks.get(r), host.speed_mps, n[r]) for r in Role})
        delayed = self._line[0]  # oldest: latency_steps old once the line has filled
        out: dict[Role, ObjectTrack | None] = {
            r: (None if drops[r] < s.dropout else delayed[r]) for r in Role
        }
        h = n[len(Role)]
        host_state = HostState(
            valid=True,
            age_s=0.0,
            speed_mps=max(host.speed_mps + s.host_speed_noise_mps * h[0], 0.0),
            accel_mps2=host.accel_mps2 + s.host_accel_noise_mps2 * h[1],
            engine_speed_rpm=host.engine_rpm,
            gear=host.gear,
        )
        return SensorReadings(host=host_state, camera=camera, driver=driver, tracks=out)
