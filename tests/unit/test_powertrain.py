"""Engine map, converter, shift schedule and actuators of the plant, against hand values."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.plant.brakes import BrakeActuator, DeadTime, FirstOrderLag
from hil.plant.powertrain import (
    DEFAULT_TORQUE_MAP,
    FULL_LOAD_NM,
    FULL_LOAD_RPM,
    MAP_RPM,
    MAP_THROTTLE_DEG,
    ShiftSchedule,
    TorqueConverter,
    TorqueMap,
    friction_torque_nm,
    idle_governor_nm,
    rev_limit_factor,
)

MAP = TorqueMap(MAP_THROTTLE_DEG, MAP_RPM, DEFAULT_TORQUE_MAP)


def test_closed_throttle_is_engine_drag() -> None:
    # T_f(2000) = 9 + 3.5*2 + 0.55*4 = 18.2 N m, felt as -18.2 at 0 deg
    assert friction_torque_nm(2000.0) == pytest.approx(18.2)
    assert MAP.torque_nm(0.0, 2000.0) == pytest.approx(-18.2, abs=0.01)


def test_full_throttle_row_is_the_full_load_curve() -> None:
    for n, t in zip(FULL_LOAD_RPM, FULL_LOAD_NM, strict=True):
        assert MAP.torque_nm(90.0, n) == pytest.approx(t, abs=0.01)
    # between breakpoints: 3000 rpm is halfway 2500 (230) .. 3500 (238)
    assert MAP.torque_nm(90.0, 3000.0) == pytest.approx(234.0, abs=0.01)


def test_part_load_point_by_hand() -> None:
    # 20 deg, 2000 rpm: A = 1 - cos 20deg = 0.060307, c = 1.21e-4 * 2000 = 0.242
    # frac = A / sqrt(A^2 + c^2) * sqrt(1 + c^2) = 0.24879; gross = 212.5 (interp) + 18.2
    a = 0.0603074
    c = 0.242
    frac = a / math.sqrt(a * a + c * c) * math.sqrt(1 + c * c)
    assert frac == pytest.approx(0.24879, abs=1e-5)
    full_2000 = 195.0 + (230.0 - 195.0) * 0.5
    expected = frac * (full_2000 + 18.2) - 18.2  # 39.2 N m
    assert MAP.torque_nm(20.0, 2000.0) == pytest.approx(expected, abs=0.02)
    # not the ECU's power law 250 (20/90)^1.5 = 26.2 N m: the plant really differs
    assert expected == pytest.approx(39.2, abs=0.05)


def test_map_rises_with_throttle_at_every_speed() -> None:
    for row_lo, row_hi in itertools.pairwise(DEFAULT_TORQUE_MAP):
        assert all(h > lo for lo, h in zip(row_lo, row_hi, strict=True))


def test_bilinear_and_clamped() -> None:
    tm = TorqueMap((0.0, 10.0), (1000.0, 2000.0), ((0.0, 10.0), (20.0, 50.0)))
    assert tm.torque_nm(5.0, 1500.0) == pytest.approx((0 + 10 + 20 + 50) / 4)
    assert tm.torque_nm(-3.0, 500.0) == 0.0
    assert tm.torque_nm(99.0, 9000.0) == 50.0
    assert tm.torque_nm(10.0, 1250.0) == pytest.approx(27.5)


def test_map_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match="rows"):
        TorqueMap((0.0, 10.0), (1000.0, 2000.0), ((0.0, 1.0),))
    with pytest.raises(ValueError, match="increasing"):
        TorqueMap((0.0, 0.0), (1000.0, 2000.0), ((0.0, 1.0), (0.0, 1.0)))


def test_scaled_map_keeps_drag() -> None:
    tm = TorqueMap((0.0, 10.0), (1000.0, 2000.0), ((-10.0, -20.0), (100.0, 50.0)))
    s = tm.scaled(0.9)
    assert s.table_nm == ((-10.0, -20.0), (90.0, 45.0))


def test_idle_governor_and_rev_limiter() -> None:
    assert idle_governor_nm(600.0, 700.0, 0.5, 60.0) == pytest.approx(50.0)
    assert idle_governor_nm(400.0, 700.0, 0.5, 60.0) == 60.0
    assert idle_governor_nm(900.0, 700.0, 0.5, 60.0) == 0.0
    assert rev_limit_factor(6000.0, 6500.0, 200.0) == 1.0
    assert rev_limit_factor(6400.0, 6500.0, 200.0) == pytest.approx(0.5)
    assert rev_limit_factor(6600.0, 6500.0, 200.0) == 0.0


TC = TorqueConverter(capacity=3e-3, stall_ratio=2.0, coupling_sr=0.85, knee_sr=0.8)


def test_converter_at_stall_multiplies_torque() -> None:
    imp, tur = TC.torques(200.0, 0.0)
    assert imp == pytest.approx(3e-3 * 200.0**2)  # 120 N m
    assert tur == pytest.approx(2.0 * imp)


def test_converter_mid_slip_and_coupling() -> None:
    # SR = 0.425: C = C0, TR = 2 - 1 * 0.425/0.85 = 1.5
    imp, tur = TC.torques(200.0, 85.0)
    assert imp == pytest.approx(120.0)
    assert tur == pytest.approx(180.0)
    # SR = 0.9: C = C0 * 0.1/0.2, TR = 1
    imp, tur = TC.torques(200.0, 180.0)
    assert imp == pytest.approx(60.0)
    assert tur == pytest.approx(60.0)


def test_converter_is_continuous_through_sr_one_and_brakes_in_overrun() -> None:
    assert TC.torques(200.0, 200.0) == (pytest.approx(0.0), pytest.approx(0.0))
    below = TC.torques(200.0, 199.999)[1]
    above = TC.torques(200.0, 200.001)[1]
    assert abs(below) < 0.01 and abs(above) < 0.01
    imp, tur = TC.torques(100.0, 150.0)
    assert imp == pytest.approx(-3e-3 * (150.0**2 - 100.0**2))
    assert tur == imp


SCHED = ShiftSchedule(2000.0, 5800.0, 1050.0, 2800.0)


def test_shift_thresholds_blend_with_throttle_squared() -> None:
    assert SCHED.thresholds(0.0) == (2000.0, 1050.0)
    assert SCHED.thresholds(1.0) == (5800.0, 2800.0)
    assert SCHED.thresholds(0.5) == (pytest.approx(2950.0), pytest.approx(1487.5))


def test_upshift_one_gear_only_when_allowed() -> None:
    rpm = [6000.0, 3500.0, 2300.0, 1700.0, 1400.0, 1150.0]
    assert SCHED.next_gear(1, rpm, 1.0, may_upshift=True) == 2
    assert SCHED.next_gear(1, rpm, 1.0, may_upshift=False) == 1


def test_downshift_skips_to_highest_gear_above_threshold() -> None:
    rpm = [3000.0, 1750.0, 1160.0, 860.0, 700.0, 575.0]
    # throttle 0: down = 1050, highest gear with >= 1050 rpm is 3rd
    assert SCHED.next_gear(6, rpm, 0.0, may_upshift=True) == 3
    assert SCHED.next_gear(2, [0.0] * 6, 0.0, may_upshift=True) == 1


@given(
    speed=st.floats(0.0, 60.0),
    frac=st.floats(0.0, 1.0),
    gear=st.integers(1, 6),
)
def test_no_hunting_at_a_fixed_state(speed: float, frac: float, gear: int) -> None:
    ratios = (3.58, 2.09, 1.39, 1.03, 0.84, 0.69)
    rpm = [speed / 0.312 * r * 3.94 * 60 / (2 * math.pi) for r in ratios]
    seen = [gear]
    for _ in range(8):
        seen.append(SCHED.next_gear(seen[-1], rpm, frac, may_upshift=True))
    steps = [b - a for a, b in itertools.pairwise(seen)]
    # once it moved one way it never moves back at the same speed and throttle
    assert not (any(s > 0 for s in steps) and any(s < 0 for s in steps))
    assert seen[-1] == seen[-2]


def test_dead_time_delays_by_whole_steps() -> None:
    d = DeadTime(3)
    out = [d.step(u) for u in (1.0, 2.0, 3.0, 4.0, 5.0)]
    assert out == [0.0, 0.0, 0.0, 1.0, 2.0]
    assert DeadTime(0).step(7.0) == 7.0


def test_first_order_lag_step_response_is_exact() -> None:
    lag = FirstOrderLag(0.05, 0.002)
    for _ in range(25):  # t = 0.05 s = tau
        lag.step(10.0)
    assert lag.value == pytest.approx(10.0 * (1 - math.exp(-1.0)), rel=1e-12)


def test_brake_actuator_dead_time_then_lag() -> None:
    act = BrakeActuator(dead_time_s=0.02, lag_s=0.05, dt_s=0.002, gain_n_per_pa=1.5e-3)
    forces = [act.step(1e7) for _ in range(35)]  # 10 dead steps + 25 lag steps
    assert forces[9] == 0.0 and forces[10] > 0.0
    assert act.pressure_pa == pytest.approx(1e7 * (1 - math.exp(-1.0)), rel=1e-12)
    assert forces[-1] == pytest.approx(1.5e-3 * act.pressure_pa)
