"""Plant fast paths: the shortcuts the 500 Hz loop takes equal the general functions exactly."""

from __future__ import annotations

import pytest

from hil.plant.lateral import LateralState, QuinticProfile, lane_of
from hil.plant.powertrain import (
    DEFAULT_TORQUE_MAP,
    MAP_RPM,
    MAP_THROTTLE_DEG,
    RPM_PER_RAD_S,
    InputRpm,
    ShiftSchedule,
    TorqueMap,
)
from hil.plant.traffic import lane_span

MAP = TorqueMap(MAP_THROTTLE_DEG, MAP_RPM, DEFAULT_TORQUE_MAP)


@pytest.mark.parametrize("thr", [-1.0, 0.0, 1.3, 2.0, 14.9, 37.0, 90.0, 95.0])
@pytest.mark.parametrize("rpm", [100.0, 800.0, 1234.5, 3000.0, 6499.0, 7000.0])
def test_torque_and_drag_is_two_lookups_bit_for_bit(thr: float, rpm: float) -> None:
    assert MAP.torque_and_drag_nm(thr, rpm) == (MAP.torque_nm(thr, rpm), MAP.torque_nm(0.0, rpm))


def test_torque_and_drag_by_hand_between_grid_points() -> None:
    m = TorqueMap((0.0, 10.0), (1000.0, 2000.0), ((-10.0, -20.0), (100.0, 200.0)))
    # rpm 1500: drag row -15; full row 150; throttle 2.5 = a quarter of the way: -15 + 41.25
    assert m.torque_and_drag_nm(2.5, 1500.0) == (26.25, -15.0)


@pytest.mark.parametrize("frac", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("gear", [1, 2, 3, 6])
@pytest.mark.parametrize("may_up", [True, False])
def test_next_gear_between_equals_next_gear(frac: float, gear: int, may_up: bool) -> None:
    sched = ShiftSchedule(2000.0, 5800.0, 1050.0, 2800.0)
    up, down = sched.thresholds(frac)
    for rpm in ([900.0, 1000.0, 1500.0, 2100.0, 3000.0, 6000.0],
                [7000.0, 6000.0, 4000.0, 3000.0, 2500.0, 2000.0],
                [500.0] * 6):
        got = ShiftSchedule.next_gear_between(gear, rpm, up, down, may_up)
        assert got == sched.next_gear(gear, rpm, frac, may_up)
    # by hand: light throttle, 2nd gear at 900 rpm is below 1050 -> down to 1st
    assert ShiftSchedule.next_gear_between(2, [1500.0, 900.0], 2000.0, 1050.0, True) == 1


@pytest.mark.parametrize("y", [-4.0, -1.75, 0.0, 1.0, 1.75, 3.4, 5.25, 7.0, 12.0])
@pytest.mark.parametrize("width", [0.5, 1.8, 4.0])
def test_lane_span_is_the_range_of_lanes_occupied(y: float, width: float) -> None:
    lo, hi = lane_span(y, width, 3.5, 3)
    # the lanes of points sampled across the body's width, both edges included
    left = y - width / 2
    occupied = {lane_of(left + width * k / 200, 3.5, 3) for k in range(201)}
    assert set(range(lo, hi + 1)) == occupied


def test_lane_of_clamps_to_the_road() -> None:
    assert [lane_of(y, 3.5, 3) for y in (-9.0, -1.75, 1.74, 1.75, 5.25, 99.0)] == [0, 0, 0, 1, 2, 2]


def test_quintic_state_equals_the_numpy_evaluation_bit_for_bit() -> None:
    prof = QuinticProfile(2.0, 5.0, LateralState(0.3, 0.2, -0.1), 3.5)
    c = prof._coeffs  # numpy float64 coefficients, evaluated as before the fast path
    for k in range(1, 100):
        t = 2.0 + k * 0.05
        tau = t - 2.0
        y = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        vy = c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))
        ay = 2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))
        assert prof.state(t) == LateralState(float(y), float(vy), float(ay))
    assert prof.state(7.0) == prof.state(9.0) == LateralState(3.5)
    assert prof.state(1.0) is prof.start


def test_input_rpm_reads_as_the_list_of_every_gear() -> None:
    """The plant's shift map reads each gear's input rpm on demand (InputRpm): the very values
    of the list it used to build, so the same gear every step."""
    ratios, fd = (3.58, 2.09, 1.39, 1.03, 0.84, 0.69), 3.94
    rpm = InputRpm(ratios, fd)
    for v in (0.0, 3.3, 17.25, 41.0):
        rpm.wheel_rad_s = v / 0.312
        listed = [v / 0.312 * r * fd * RPM_PER_RAD_S for r in ratios]
        assert len(rpm) == len(listed) and [rpm[i] for i in range(len(rpm))] == listed
        for gear in range(1, 7):
            assert ShiftSchedule.next_gear_between(gear, rpm, 2000.0, 1050.0, True) == \
                ShiftSchedule.next_gear_between(gear, listed, 2000.0, 1050.0, True)
