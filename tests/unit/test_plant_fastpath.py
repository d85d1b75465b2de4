"""Plant fast paths: the shortcuts the 500 Hz loop takes equal the general functions exactly."""

from __future__ import annotations

import pytest

from hil.powertrain import DEFAULT_TORQUE_MAP, MAP_RPM, MAP_THROTTLE_DEG, ShiftSchedule, TorqueMap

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
