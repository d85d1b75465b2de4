"""Sensors: range, seeded noise, whole-step latency, seeded dropouts, host/camera/driver."""

from __future__ import annotations

import numpy as np
import pytest

from hil.plant.sensors import HostTruth, Sensors, SensorSpec, TrackTruth
from lcacc_ecu.core.types import DriverInputs, Lane, LaneCamera, Role

HOST = HostTruth(speed_mps=20.0, accel_mps2=0.5, engine_rpm=2000.0, gear=5)
CAM = LaneCamera(valid=True, age_s=0.0, lat_offset_m=0.1, lane_width_m=3.5, lane_index=0)
DRV = DriverInputs(valid=True, age_s=0.0)


def truth(gap: float) -> dict[Role, TrackTruth | None]:
    return {Role.LO: TrackTruth(gap, 18.0, -1.0, Lane.OWN, 3), Role.LD: None,
            Role.RO: None, Role.RD: TrackTruth(30.0, 25.0, 0.0, Lane.LEFT, 4)}


def test_exact_sensors_report_the_truth() -> None:
    r = Sensors(SensorSpec(), 0.05, 1).measure(HOST, truth(40.0), CAM, DRV)
    lo = r.tracks[Role.LO]
    assert lo is not None and lo.present and lo.usable
    assert (lo.gap_m, lo.speed_mps, lo.rel_speed_mps, lo.accel_mps2) == (40.0, 18.0, -2.0, -1.0)
    assert lo.lane is Lane.OWN and lo.object_id == 3
    ld = r.tracks[Role.LD]
    assert ld is not None and not ld.present and ld.valid  # frame sent: "no object"
    assert r.tracks[Role.RD].lane is Lane.LEFT
    assert r.host.speed_mps == 20.0 and r.host.gear == 5 and r.host.engine_speed_rpm == 2000.0
    assert r.camera == CAM and r.driver == DRV


def test_objects_beyond_range_are_absent() -> None:
    r = Sensors(SensorSpec(range_m=100.0), 0.05, 1).measure(HOST, truth(100.5), CAM, DRV)
    assert not r.tracks[Role.LO].present


def test_latency_is_a_delay_line_of_whole_steps() -> None:
    s = Sensors(SensorSpec(latency_s=0.1), 0.05, 1)  # 2 steps
    gaps = [s.measure(HOST, truth(g), CAM, DRV).tracks[Role.LO].gap_m for g in (10, 11, 12, 13)]
    assert gaps == [10.0, 10.0, 10.0, 11.0]  # oldest sample until the line has filled
    assert s.measure(HOST, truth(14.0), CAM, DRV).tracks[Role.LO].age_s == pytest.approx(0.1)


def test_noise_is_seeded_and_has_the_configured_spread() -> None:
    spec = SensorSpec(gap_noise_m=0.5, speed_noise_mps=0.2, host_speed_noise_mps=0.1)

    def gaps(seed: int) -> np.ndarray:
        s = Sensors(spec, 0.05, seed)
        return np.array([s.measure(HOST, truth(40.0), CAM, DRV).tracks[Role.LO].gap_m
                         for _ in range(2000)])

    a, b, c = gaps(7), gaps(7), gaps(8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.mean() == pytest.approx(40.0, abs=0.05)
    assert a.std() == pytest.approx(0.5, rel=0.08)


def test_dropouts_follow_the_probability_and_the_seed() -> None:
    s = Sensors(SensorSpec(dropout=0.2), 0.05, 3)
    dropped = [s.measure(HOST, truth(40.0), CAM, DRV).tracks[Role.LO] is None
               for _ in range(4000)]
    assert sum(dropped) / len(dropped) == pytest.approx(0.2, abs=0.02)
    s2 = Sensors(SensorSpec(dropout=0.2), 0.05, 3)
    assert dropped[:200] == [s2.measure(HOST, truth(40.0), CAM, DRV).tracks[Role.LO] is None
                             for _ in range(200)]


def test_noisy_gap_and_speed_never_go_negative() -> None:
    s = Sensors(SensorSpec(gap_noise_m=5.0, host_speed_noise_mps=5.0), 0.05, 2)
    slow = HostTruth(0.1, 0.0, 800.0, 1)
    for _ in range(300):
        r = s.measure(slow, truth(0.2), CAM, DRV)
        assert r.tracks[Role.LO].gap_m >= 0.0 and r.host.speed_mps >= 0.0
