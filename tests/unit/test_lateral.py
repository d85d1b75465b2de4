"""Lane-change lateral profile: boundary values, continuity, crossing moment, camera."""

from __future__ import annotations

import math

import pytest

from hil.plant.lateral import LateralMotion, LateralState, QuinticProfile, camera, lane_of


def test_centre_to_centre_matches_minimum_jerk_formula() -> None:
    p = QuinticProfile(1.0, 5.0, LateralState(0.0), 3.5)
    # s = 0.2: 10 s^3 - 15 s^4 + 6 s^5 = 0.05792 -> 0.20272 m
    assert p.state(2.0).y_m == pytest.approx(0.20272, abs=1e-12)
    # mid-point: on the line, peak lateral speed 1.875 * 3.5 / 5 m/s, zero acceleration
    mid = p.state(3.5)
    assert mid.y_m == pytest.approx(1.75)
    assert mid.vy_mps == pytest.approx(1.875 * 3.5 / 5.0)
    assert mid.ay_mps2 == pytest.approx(0.0, abs=1e-12)
    assert p.state(0.0) == LateralState(0.0)
    assert p.state(10.0) == LateralState(3.5)


@pytest.mark.parametrize("start", [LateralState(0.0), LateralState(1.2, 0.9, -0.4)])
def test_profile_is_continuous_in_position_velocity_acceleration(start: LateralState) -> None:
    p = QuinticProfile(0.0, 3.0, start, 3.5)
    h = 1e-6
    for t in (0.0, 3.0):  # both ends: the one-sided limits agree with the boundary states
        before, after = p.state(t - h), p.state(t + h)
        assert after.y_m == pytest.approx(before.y_m, abs=1e-5)
        assert after.vy_mps == pytest.approx(before.vy_mps, abs=1e-4)
        assert after.ay_mps2 == pytest.approx(before.ay_mps2, abs=1e-3)
    # inside: velocity is the derivative of position, acceleration of velocity
    for t in (0.4, 1.5, 2.7):
        a, b = p.state(t - h), p.state(t + h)
        assert (b.y_m - a.y_m) / (2 * h) == pytest.approx(p.state(t).vy_mps, rel=1e-5, abs=1e-6)
        assert (b.vy_mps - a.vy_mps) / (2 * h) == pytest.approx(p.state(t).ay_mps2, rel=1e-4,
                                                                 abs=1e-5)


def test_steering_back_mid_manoeuvre_keeps_the_state_continuous() -> None:
    m = LateralMotion(0.0)
    m.steer_to(3.5, 0.0, 5.0)
    mid = m.state(1.5)
    m.steer_to(0.0, 1.5, 3.0)  # abort: back to the origin centre
    assert m.state(1.5) == mid
    assert m.state(1.5 + 1e-6).vy_mps == pytest.approx(mid.vy_mps, abs=1e-4)
    assert m.state(4.5) == LateralState(0.0)
    assert m.moving(4.0) and not m.moving(4.5)


def test_camera_reports_lane_and_offset_from_its_centre() -> None:
    assert camera(0.3, 3.5, 3) == (0, pytest.approx(0.3))
    idx, off = camera(2.0, 3.5, 3)  # past the first line: lane 1, 1.5 m right of its centre
    assert idx == 1 and off == pytest.approx(-1.5)
    assert lane_of(1.75, 3.5, 2) == 1  # on the line: the left lane
    assert lane_of(-3.0, 3.5, 2) == 0 and lane_of(20.0, 3.5, 2) == 1  # clamped to the road
    assert not math.isnan(camera(7.0, 3.5, 3)[1])
