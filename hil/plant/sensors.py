"""Sensors: radar and V2V per role (two real sources), host state, lane camera, driver inputs.

The radar (hil/plant/radar.py: fields of view, gap/relative-speed noise, latency, dropouts) and
the V2V channel (hil/plant/v2v.py: message rate, latency, Gilbert-Elliott loss, GNSS error)
report each role vehicle independently; host state gets seeded noise; camera and driver inputs
are exact. The random streams come from ``numpy.random.SeedSequence(seed)``: the radar and the
host draw a fixed number of samples every step, the V2V channel per sender, so a run depends
only on the seed and the traffic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hil.plant.radar import Radar, RadarSpec, RadarTruth
from hil.plant.v2v import V2VChannel, V2VSpec, V2VTruth
from lcacc_ecu.core.types import (
    DriverInputs,
    HostState,
    Lane,
    LaneCamera,
    RadarObject,
    Role,
    V2VObject,
)


@dataclass(frozen=True)
class SensorSpec:
    """Sensor imperfections of one scenario (``[sensors]``, ``[sensors.radar]``,
    ``[sensors.v2v]``)."""

    host_speed_noise_mps: float = 0.0  # standard deviations
    host_accel_noise_mps2: float = 0.0
    default_side: str = "left"  # destination lane outside a manoeuvre
    radar: RadarSpec = field(default_factory=RadarSpec)
    v2v: V2VSpec = field(default_factory=V2VSpec)


@dataclass(frozen=True)
class TrackTruth:
    """True relation of one role vehicle to the host."""

    gap_m: float
    speed_mps: float
    accel_mps2: float
    lane: Lane
    object_id: int
    lateral_m: float = 0.0  # centre-to-centre lateral offset (radar field of view)
    v2v: bool = True  # the vehicle sends V2V messages


@dataclass(frozen=True)
class HostTruth:
    speed_mps: float
    accel_mps2: float
    engine_rpm: float
    gear: int


@dataclass(frozen=True)
class SensorReadings:
    """What the sensors emit this step (None: no frame this step)."""

    host: HostState
    camera: LaneCamera
    driver: DriverInputs
    radar: dict[Role, RadarObject | None]  # None = frame dropped this step (not sent)
    v2v: dict[Role, V2VObject | None]  # None = no message relayed this step


class Sensors:
    """Turns the true state into sensor readings, one call per simulation step."""

    def __init__(self, spec: SensorSpec, step_s: float, seed: int) -> None:
        self.spec = spec
        self.step_s = step_s
        radar_seq, host_seq = np.random.SeedSequence(seed).spawn(2)
        self.radar = Radar(spec.radar, step_s, radar_seq)
        self.v2v = V2VChannel(spec.v2v, step_s, seed)
        self._noise = np.random.default_rng(host_seq)

    def measure(
        self,
        host: HostTruth,
        tracks: dict[Role, TrackTruth | None],
        camera: LaneCamera,
        driver: DriverInputs,
        t_s: float = 0.0,
    ) -> SensorReadings:
        """Readings for this step at time ``t_s``; call exactly once per step."""
        s = self.spec
        v_h = host.speed_mps
        radar_truth = {r: None if t is None else RadarTruth(t.gap_m, t.lateral_m,
                                                             t.speed_mps - v_h, t.lane,
                                                             t.object_id)
                       for r, t in tracks.items()}
        v2v_truth = {r: None if t is None else V2VTruth(t.object_id, t.gap_m, t.speed_mps,
                                                         t.accel_mps2, t.v2v)
                     for r, t in tracks.items()}
        h = self._noise.standard_normal(2).tolist()
        host_state = HostState(
            valid=True,
            age_s=0.0,
            speed_mps=max(host.speed_mps + s.host_speed_noise_mps * h[0], 0.0),
            accel_mps2=host.accel_mps2 + s.host_accel_noise_mps2 * h[1],
            engine_speed_rpm=host.engine_rpm,
            gear=host.gear,
        )
        return SensorReadings(host=host_state, camera=camera, driver=driver,
                              radar=self.radar.measure(radar_truth),
                              v2v=self.v2v.measure(t_s, v2v_truth))
