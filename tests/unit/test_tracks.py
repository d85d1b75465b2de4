"""Track smoothing (tracks.py): hand-computed alpha-beta steps."""

from __future__ import annotations

import pytest

from lcacc_ecu.core.params import Params
from lcacc_ecu.core.tracks import TrackEstimate, smooth_speed, smooth_track, unseen
from lcacc_ecu.core.types import ObjectTrack

P = Params().tracks
T = 0.05


def track(gap: float, speed: float, accel: float = 0.0, oid: int = 7) -> ObjectTrack:
    return ObjectTrack(present=True, valid=True, age_s=0.0, gap_m=gap, speed_mps=speed,
                       accel_mps2=accel, object_id=oid)


def test_first_measurement_starts_the_estimate_unchanged() -> None:
    meas = track(30.0, 20.0, 0.5)
    out, est = smooth_track(None, meas, 22.0, T, P)
    assert out == meas and est == TrackEstimate(7, 30.0, 20.0, 0.5)


def test_one_step_predicts_then_corrects_with_the_gains() -> None:
    prev = TrackEstimate(7, 30.0, 20.0, 0.4)
    out, est = smooth_track(prev, track(29.0, 21.0, 0.6), 22.0, T, P)
    gap_p = 30.0 + T * (20.0 - 22.0)  # 29.9
    speed_p = 20.0 + T * 0.4  # 20.02
    assert est.gap_m == pytest.approx(gap_p + P.gap_gain * (29.0 - gap_p))
    assert est.speed_mps == pytest.approx(speed_p + P.speed_gain * (21.0 - speed_p))
    assert est.accel_mps2 == pytest.approx(0.4 + P.accel_gain * 0.2)  # below the jump: smoothed
    assert out.rel_speed_mps == pytest.approx(est.speed_mps - 22.0)


def test_an_acceleration_jump_is_followed_at_once() -> None:
    prev = TrackEstimate(7, 30.0, 20.0, 0.0)
    _, est = smooth_track(prev, track(29.9, 20.0, -1.5), 20.0, T, P)
    assert est.accel_mps2 == pytest.approx(P.accel_jump_gain * -1.5)


def test_a_new_object_or_a_lost_track_restarts_the_estimate() -> None:
    prev = TrackEstimate(7, 30.0, 20.0, 0.0)
    out, est = smooth_track(prev, track(12.0, 18.0, 0.0, oid=9), 20.0, T, P)
    assert out.gap_m == 12.0 and est == TrackEstimate(9, 12.0, 18.0, 0.0)  # a cut-in: no lag
    lost = ObjectTrack(present=True, valid=False)
    out, est = smooth_track(prev, lost, 20.0, T, P)
    assert out is lost and est is None


def test_host_speed_is_predicted_with_its_acceleration() -> None:
    assert smooth_speed(None, 25.0, 1.0, T, 0.1) == 25.0
    pred = 25.0 + T * 1.0
    assert smooth_speed(25.0, 25.2, 1.0, T, 0.1) == pytest.approx(pred + 0.1 * (25.2 - pred))


def test_a_measurement_outside_the_gates_is_another_object() -> None:
    prev = TrackEstimate(7, 60.0, 25.0, 0.0)
    out, est = smooth_track(prev, track(40.0, 25.0), 25.0, T, P)  # 20 m jump, same ID
    assert out.gap_m == 40.0 and est == TrackEstimate(7, 40.0, 25.0, 0.0)
    out, est = smooth_track(prev, track(60.0, 0.0), 25.0, T, P)  # the speed jumps 25 m/s
    assert out.speed_mps == 0.0 and est.speed_mps == 0.0


def test_the_smoothed_track_keeps_every_other_field() -> None:
    import dataclasses

    from lcacc_ecu.core.types import Lane

    meas = dataclasses.replace(track(29.0, 21.0, 0.6), age_s=0.04, lane=Lane.LEFT)
    out, est = smooth_track(TrackEstimate(7, 30.0, 20.0, 0.4), meas, 22.0, T, P)
    assert out == dataclasses.replace(meas, gap_m=est.gap_m, speed_mps=est.speed_mps,
                                      accel_mps2=est.accel_mps2,
                                      rel_speed_mps=est.speed_mps - 22.0)


def test_a_lost_lo_is_coasted_braking_as_it_was() -> None:
    """Rule 5: the last estimate predicted on, its deceleration kept; coasted, not valid."""
    prev = TrackEstimate(7, 20.0, 20.0, -4.0)
    lost = ObjectTrack(present=False, valid=False, age_s=0.3)
    out, est = smooth_track(prev, lost, 24.0, T, P, coast=True)
    assert est == TrackEstimate(7, pytest.approx(20.0 + T * (20.0 - 24.0)),  # 19.8 m
                                pytest.approx(20.0 - T * 4.0), -4.0, pytest.approx(T))
    assert out.coasted and not out.valid and out.usable and out.object_id == 7
    assert out.speed_mps == pytest.approx(19.8) and out.accel_mps2 == -4.0
    assert out.rel_speed_mps == pytest.approx(19.8 - 24.0)
    assert out.age_s == pytest.approx(T)  # how long it has been predicted, not the frame's age


def test_a_coasted_track_never_accelerates_and_stops_at_zero() -> None:
    out, est = smooth_track(TrackEstimate(7, 30.0, 20.0, 1.5), ObjectTrack(), 20.0, T, P,
                            coast=True)
    assert out.coasted and est.accel_mps2 == 0.0 and est.speed_mps == 20.0  # no acceleration
    out, est = smooth_track(TrackEstimate(7, 5.0, 0.1, -4.0), ObjectTrack(), 0.0, T, P,
                            coast=True)
    assert est.speed_mps == 0.0 and est.accel_mps2 == 0.0  # stopped, not reversing


def test_an_unseen_lo_is_predicted_stopping_until_it_is_seen_again() -> None:
    """Issue 30: for coast_s (2.0 s, 40 cycles) the leader keeps its -1.0 m/s^2 (20 -> 18 m/s);
    from cycle 41 it brakes at unseen_decel_mps2 (3.5): 18 - 0.05 x 3.5 = 17.825 m/s, and on
    to a stop 17.825 / 0.175 = 101.9 cycles later, where it stands, predicted and usable, until
    a valid measurement (here: no vehicle) ends the prediction."""
    est = TrackEstimate(7, 30.0, 20.0, -1.0)
    speeds = []
    for _ in range(200):
        out, est = smooth_track(est, ObjectTrack(), 20.0, T, P, coast=True)
        speeds.append(est.speed_mps)
    assert speeds[39] == pytest.approx(18.0) and not unseen(out_at(40), P)
    assert speeds[40] == pytest.approx(17.825)
    assert speeds[142] == 0.0 and speeds[141] > 0.0  # 40 + 102 cycles
    assert out.usable and out.coasted and unseen(out, P) and out.age_s == pytest.approx(10.0)
    free = ObjectTrack(present=False, valid=True, age_s=0.0)
    assert smooth_track(est, free, 20.0, T, P, coast=True) == (free, None)


def out_at(cycles: int) -> ObjectTrack:
    """The coasted track after ``cycles`` predictions of a fresh estimate."""
    est: TrackEstimate | None = TrackEstimate(7, 30.0, 20.0, -1.0)
    for _ in range(cycles):
        out, est = smooth_track(est, ObjectTrack(), 20.0, T, P, coast=True)
    return out


def test_only_a_lost_track_is_coasted_not_an_absent_one_or_another_role() -> None:
    prev = TrackEstimate(7, 30.0, 20.0, -1.0)
    absent = ObjectTrack(present=False, valid=True)  # the radar sees nobody: a cut-out
    assert smooth_track(prev, absent, 20.0, T, P, coast=True) == (absent, None)
    lost = ObjectTrack(present=True, valid=False)
    assert smooth_track(prev, lost, 20.0, T, P) == (lost, None)  # coast=False (Ld, Ro, Rd)
