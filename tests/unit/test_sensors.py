"""Sensors: radar fields of view, noise, latency, dropouts; the V2V channel's rate, latency,
Gilbert-Elliott loss, GNSS error and unequipped vehicles; host/camera/driver."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from hil.plant.radar import RadarSpec, visible
from hil.plant.sensors import HostTruth, Sensors, SensorSpec, TrackTruth
from hil.plant.v2v import V2VChannel, V2VSpec, V2VTruth
from lcacc_ecu.core.types import DriverInputs, Lane, LaneCamera, Role

HOST = HostTruth(speed_mps=20.0, accel_mps2=0.5, engine_rpm=2000.0, gear=5)
CAM = LaneCamera(valid=True, age_s=0.0, lat_offset_m=0.1, lane_width_m=3.5, lane_index=0)
DRV = DriverInputs(valid=True, age_s=0.0)
EXACT_V2V = V2VSpec(latency_s=0.0, latency_jitter_s=0.0, gnss_error_m=0.0)


def truth(gap: float, lateral: float = 0.0, v2v: bool = True) -> dict[Role, TrackTruth | None]:
    return {Role.LO: TrackTruth(gap, 18.0, -1.0, Lane.OWN, 3, lateral, v2v), Role.LD: None,
            Role.RO: None, Role.RD: TrackTruth(30.0, 25.0, 0.0, Lane.LEFT, 4, 3.5)}


def sensors(radar: RadarSpec | None = None, v2v: V2VSpec = EXACT_V2V, seed: int = 1,
            **kw: float) -> Sensors:
    spec = SensorSpec(radar=radar or RadarSpec(), v2v=v2v, **kw)  # type: ignore[arg-type]
    return Sensors(spec, 0.05, seed)


def test_exact_sensors_report_the_truth() -> None:
    s = sensors()
    r = s.measure(HOST, truth(40.0), CAM, DRV, 0.0)
    lo = r.radar[Role.LO]
    assert lo is not None and lo.present and lo.valid
    assert (lo.gap_m, lo.rel_speed_mps, lo.lane, lo.object_id) == (40.0, -2.0, Lane.OWN, 3)
    r2 = s.measure(HOST, truth(40.0), CAM, DRV, 0.05)
    w = r.v2v[Role.LO] or r2.v2v[Role.LO]  # the sender's first slot: within 0.1 s
    assert w is not None
    assert (w.speed_mps, w.accel_mps2, w.gap_m, w.age_s) == (18.0, -1.0, 40.0, 0.0)
    ld = r.radar[Role.LD]
    assert ld is not None and not ld.present and ld.valid  # frame sent: "no object"
    assert r.v2v[Role.LD] is None  # nobody there to send V2V
    assert r.radar[Role.RD].lane is Lane.LEFT
    assert r.host.speed_mps == 20.0 and r.host.gear == 5 and r.host.engine_speed_rpm == 2000.0
    assert r.camera == CAM and r.driver == DRV


@pytest.mark.parametrize(("role", "gap", "lateral", "seen"), [
    (Role.LO, 199.0, 0.0, True),  # long-range beam: 200 m
    (Role.LO, 201.0, 0.0, False),
    (Role.LD, 100.0, 3.5, True),  # atan(3.5/100) = 2.0 deg < 9
    (Role.LD, 30.0, 3.5, True),  # 6.7 deg, also in the near beam
    (Role.LD, 3.0, 3.5, False),  # atan(3.5/3) = 49.4 deg > 45: outside both front beams
    (Role.LD, 0.5, 3.5, False),  # beside the host: 81.9 deg, the blind spot
    (Role.LD, 75.0, 15.0, False),  # 11.3 deg: outside the long beam, 76.5 m: beyond near 70 m
    (Role.RD, 79.0, 3.5, True),  # rear corners: 80 m
    (Role.RD, 0.3, 3.5, False),  # 85 deg > 75: beside, unseen
])
def test_fields_of_view_by_hand(role: Role, gap: float, lateral: float, seen: bool) -> None:
    assert visible(RadarSpec(), role, gap, lateral) is seen


def test_a_vehicle_outside_the_radars_view_is_reported_absent_by_radar_but_sends_v2v() -> None:
    s = sensors()
    r = [s.measure(HOST, truth(1.0, lateral=3.5), CAM, DRV, k * 0.05) for k in range(2)]
    assert not r[0].radar[Role.LO].present and not r[1].radar[Role.LO].present
    w = r[0].v2v[Role.LO] or r[1].v2v[Role.LO]
    assert w is not None and w.gap_m == 1.0


def test_radar_latency_is_a_delay_line_of_whole_steps() -> None:
    s = sensors(RadarSpec(latency_s=0.1))  # 2 steps
    gaps = [s.measure(HOST, truth(g), CAM, DRV).radar[Role.LO].gap_m for g in (10, 11, 12, 13)]
    assert gaps == [10.0, 10.0, 10.0, 11.0]  # oldest sample until the line has filled
    assert s.measure(HOST, truth(14.0), CAM, DRV).radar[Role.LO].age_s == pytest.approx(0.1)


def test_radar_noise_is_seeded_and_has_the_configured_spread() -> None:
    spec = RadarSpec(gap_noise_m=0.5, rel_speed_noise_mps=0.2)

    def gaps(seed: int) -> np.ndarray:
        s = sensors(spec, seed=seed)
        return np.array([s.measure(HOST, truth(40.0), CAM, DRV).radar[Role.LO].gap_m
                         for _ in range(2000)])

    a, b, c = gaps(7), gaps(7), gaps(8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.mean() == pytest.approx(40.0, abs=0.05)
    assert a.std() == pytest.approx(0.5, rel=0.08)


def test_radar_dropouts_follow_the_probability_and_the_seed() -> None:
    s = sensors(RadarSpec(dropout=0.2), seed=3)
    dropped = [s.measure(HOST, truth(40.0), CAM, DRV).radar[Role.LO] is None
               for _ in range(4000)]
    assert sum(dropped) / len(dropped) == pytest.approx(0.2, abs=0.02)
    s2 = sensors(RadarSpec(dropout=0.2), seed=3)
    assert dropped[:200] == [s2.measure(HOST, truth(40.0), CAM, DRV).radar[Role.LO] is None
                             for _ in range(200)]


def test_noisy_gap_and_speed_never_go_negative() -> None:
    s = sensors(RadarSpec(gap_noise_m=5.0), host_speed_noise_mps=5.0, seed=2)
    slow = HostTruth(0.1, 0.0, 800.0, 1)
    for _ in range(300):
        r = s.measure(slow, truth(0.2), CAM, DRV)
        assert r.radar[Role.LO].gap_m >= 0.0 and r.host.speed_mps >= 0.0


def run_channel(spec: V2VSpec, steps: int, gap: float = 40.0, seed: int = 5,
                equipped: bool = True) -> tuple[V2VChannel, list]:
    ch = V2VChannel(spec, 0.05, seed)
    got = []
    for k in range(steps):
        t = V2VTruth(object_id=3, gap_m=gap, speed_mps=20.0 + 0.01 * k, accel_mps2=0.2,
                     equipped=equipped)
        got.append(ch.measure(k * 0.05, {Role.LO: t})[Role.LO])
    return ch, got


def test_v2v_rate_10_hz_on_20_hz_steps_is_every_other_step() -> None:
    _, got = run_channel(EXACT_V2V, 200)
    steps = [k for k, m in enumerate(got) if m is not None]
    assert steps[0] <= 2 and len(steps) >= 99  # the first slot falls on the seeded phase
    assert all(b - a == 2 for a, b in itertools.pairwise(steps))


def test_v2v_latency_delays_and_ages_the_messages() -> None:
    spec = V2VSpec(latency_s=0.12, latency_jitter_s=0.0, gnss_error_m=0.0)
    _, got = run_channel(spec, 40)
    msgs = [(k, m) for k, m in enumerate(got) if m is not None]
    # 0.12 s after a step is relayed on the third step after it: 0.15 s old
    assert all(m.age_s == pytest.approx(0.15) for _, m in msgs)
    k, m = msgs[0]
    assert m.speed_mps == pytest.approx(20.0 + 0.01 * (k - 3))  # the content 3 steps back


def test_unequipped_vehicles_send_nothing() -> None:
    _, got = run_channel(EXACT_V2V, 40, equipped=False)
    assert got == [None] * 40


@pytest.mark.parametrize(("loss", "burst"), [(0.1, 1.0), (0.3, 3.0), (0.6, 5.0)])
def test_gilbert_elliott_loss_fraction_and_burst_length(loss: float, burst: float) -> None:
    ch, got = run_channel(V2VSpec(loss=loss, burst_length=burst, latency_s=0.0,
                                  latency_jitter_s=0.0), 20_000)
    assert ch.loss_fraction() == pytest.approx(loss, abs=0.03)
    # bursts: runs of missing messages (every other step is a slot)
    slots = got[next(k for k, m in enumerate(got) if m is not None) % 2::2]
    runs, n = [], 0
    for m in slots:
        if m is None:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    assert np.mean(runs) == pytest.approx(burst, rel=0.12)


def test_loss_grows_with_distance_and_nothing_arrives_beyond_range() -> None:
    spec = V2VSpec(distance_loss=0.8, range_m=300.0, latency_s=0.0, latency_jitter_s=0.0)
    near, _ = run_channel(spec, 8000, gap=30.0)
    far, _ = run_channel(spec, 8000, gap=250.0)
    assert near.loss_fraction() == pytest.approx(0.8 * 0.1**2, abs=0.01)  # 0.008
    assert far.loss_fraction() == pytest.approx(0.8 * (250 / 300) ** 2, abs=0.03)  # 0.556
    gone, got = run_channel(spec, 100, gap=301.0)
    assert gone.loss_fraction() == 1.0 and got == [None] * 100


def test_gnss_error_is_correlated_with_the_configured_spread() -> None:
    spec = V2VSpec(gnss_error_m=1.5, gnss_tau_s=2.0, latency_s=0.0, latency_jitter_s=0.0)
    errors = []
    for seed in range(40):
        _, got = run_channel(spec, 400, seed=seed)
        errors.append([m.gap_m - 40.0 for m in got if m is not None][:190])
    e = np.array(errors)
    assert e.std() == pytest.approx(1.5, rel=0.15)
    lag1 = np.corrcoef(e[:, :-1].ravel(), e[:, 1:].ravel())[0, 1]
    assert lag1 == pytest.approx(math.exp(-0.1 / 2.0), abs=0.03)  # 10 Hz, tau 2 s: 0.951


def test_the_channel_is_deterministic_per_seed() -> None:
    spec = V2VSpec(loss=0.3, burst_length=2.0, gnss_error_m=1.0)
    a = run_channel(spec, 500, seed=9)[1]
    b = run_channel(spec, 500, seed=9)[1]
    c = run_channel(spec, 500, seed=10)[1]
    assert a == b and a != c


def test_a_role_whose_sender_leaves_is_cleared_with_object_id_0() -> None:
    ch = V2VChannel(EXACT_V2V, 0.05, 1)
    lo = V2VTruth(object_id=3, gap_m=30.0, speed_mps=20.0, accel_mps2=0.0)
    got = [ch.measure(k * 0.05, {Role.LO: lo})[Role.LO] for k in range(4)]
    assert any(m is not None and m.object_id == 3 for m in got)
    cleared = ch.measure(0.2, {Role.LO: None})[Role.LO]  # Lo cut out: nobody there
    assert cleared is not None and cleared.object_id == 0 and cleared.valid
    assert ch.measure(0.25, {Role.LO: None})[Role.LO] is None  # once, then silence
    unequipped = V2VTruth(object_id=4, gap_m=30.0, speed_mps=20.0, accel_mps2=0.0,
                          equipped=False)
    assert ch.measure(0.3, {Role.LO: unequipped})[Role.LO] is None  # already cleared
