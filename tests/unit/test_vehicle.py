"""The plant's host longitudinal dynamics against hand physics (SI units throughout)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from hil.plant.powertrain import FULL_LOAD_NM, FULL_LOAD_RPM, RPM_PER_RAD_S, friction_torque_nm
from hil.plant.vehicle import LongitudinalVehicle, PlantVehicleParams

P = PlantVehicleParams()
V100 = 100.0 / 3.6


def ratio(g: int, p: PlantVehicleParams = P) -> float:
    return p.gear_ratios[g - 1] * p.final_drive


def m_eff_locked(g: int, p: PlantVehicleParams = P) -> float:
    """Mass plus wheel and (locked converter) engine inertia seen at the wheel."""
    return p.mass_kg + (p.wheel_inertia_kgm2 + p.engine_inertia_kgm2 * ratio(g, p) ** 2) / (
        p.wheel_radius_m**2
    )


def resistances(v: float, p: PlantVehicleParams = P) -> float:
    """Aerodynamic drag + rolling resistance on the flat, N."""
    return 0.5 * p.air_density * p.cd_a_m2 * v * v + p.mass_kg * p.gravity_mps2 * (
        p.roll_f0 + p.roll_f2_s2pm2 * v * v
    )


def coast_decel(v: float, g: int = 6) -> float:
    """Hand coast-down deceleration in gear g, throttle closed, converter locked."""
    rpm = v / P.wheel_radius_m * ratio(g) * RPM_PER_RAD_S
    f_engine = friction_torque_nm(rpm) * ratio(g) / (P.wheel_radius_m * P.driveline_eff)
    return (resistances(v) + f_engine) / m_eff_locked(g)


# ------------------------------------------------------------------ coast-down
def test_coast_down_initial_deceleration_by_hand() -> None:
    car = LongitudinalVehicle(P, V100, gear=6)
    car.advance(0.0, 0.0, P.internal_dt_s)
    # hand: aero 324.1 N + roll 207.2 N + engine drag 20.0 N m * 2.719 / (0.312 * 0.91) = 191.5 N
    # over m_eff = 1650 + (4.0 + 0.2 * 2.719^2) / 0.312^2 = 1706.3 kg -> 0.424 m/s^2
    assert coast_decel(V100) == pytest.approx(0.424, abs=0.002)
    assert -car.accel_mps2 == pytest.approx(coast_decel(V100), rel=0.01)
    assert 0.4 <= -car.accel_mps2 <= 0.6


def test_coast_down_speed_after_10_s_matches_ode() -> None:
    car = LongitudinalVehicle(P, V100, gear=6)
    gears = set()
    for _ in range(200):
        car.advance(0.0, 0.0, 0.05)
        gears.add(car.gear)
        assert car.lockup_closed
    assert gears == {6}  # stays in top gear: the hand ODE below is valid
    sol = solve_ivp(lambda t, y: [-coast_decel(y[0])], (0.0, 10.0), [V100], rtol=1e-9, atol=1e-9)
    v_hand = sol.y[0, -1]
    assert car.speed_mps == pytest.approx(v_hand, rel=0.003)
    assert car.time_s == pytest.approx(10.0)


# ------------------------------------------------------------------ full throttle
def test_full_throttle_acceleration_in_third_by_hand() -> None:
    v0 = 80.0 / 3.6
    car = LongitudinalVehicle(P, v0, gear=3)
    car.advance(90.0, 0.0, 0.6)  # throttle lag settled (12 time constants), no shift
    assert car.gear == 3 and car.shift_count == 0 and car.lockup_closed
    v = car.speed_mps
    rpm = car.engine_rpm
    assert rpm == pytest.approx(v / P.wheel_radius_m * ratio(3) * RPM_PER_RAD_S, rel=1e-3)
    torque = float(np.interp(rpm, FULL_LOAD_RPM, FULL_LOAD_NM))  # about 233 N m at 3760 rpm
    a_hand = (torque * ratio(3) * P.driveline_eff / P.wheel_radius_m - resistances(v)) / (
        m_eff_locked(3)
    )
    assert car.accel_mps2 == pytest.approx(a_hand, rel=0.01)


def test_zero_to_100_time_and_no_hunting() -> None:
    car = LongitudinalVehicle(P)
    gears = [car.gear]
    while car.speed_mps < V100 and car.time_s < 20.0:
        car.advance(90.0, 0.0, 0.05)
        gears.append(car.gear)
    assert 9.0 <= car.time_s <= 11.0  # measured 9.15 s
    assert gears == sorted(gears)  # only upshifts during a full-throttle run
    assert car.shift_count == len(set(gears)) - 1  # every shift a new gear: no hunting
    assert car.shift_count >= 2


def test_all_upshifts_happen_at_full_throttle_to_top_speed() -> None:
    car = LongitudinalVehicle(P, 110.0 / 3.6, gear=4)
    gears = []
    for _ in range(400):
        car.advance(90.0, 0.0, 0.05)
        gears.append(car.gear)
    assert gears == sorted(gears)
    assert gears[-1] >= 5


def test_starts_from_rest_and_creeps_at_idle() -> None:
    car = LongitudinalVehicle(P)
    assert car.gear == 1 and not car.lockup_closed
    assert car.engine_rpm == pytest.approx(P.idle_rpm)
    car.advance(0.0, 0.0, 10.0)
    assert 0.5 < car.speed_mps < 3.0  # automatic-gearbox creep, a few km/h
    car.advance(0.0, 3e6, 5.0)  # 30 bar holds it
    assert car.speed_mps == 0.0
    assert car.accel_mps2 == 0.0


# ------------------------------------------------------------------ braking
def _stop_distance(p: PlantVehicleParams, pressure: float) -> float:
    car = LongitudinalVehicle(p, V100, gear=6)
    while car.speed_mps > 0.0:
        car.advance(0.0, pressure, 0.05)
        assert car.time_s < 30.0
    return car.position_m


def test_braking_distance_from_100_by_hand() -> None:
    pressure = 6e6  # 60 bar: 9.3 kN, below the tyre limit
    p = P
    r = p.wheel_radius_m
    fb = p.brake_gain_n_per_pa * pressure
    m_w = p.mass_kg + p.wheel_inertia_kgm2 / r**2
    delay = p.brake_dead_time_s + p.brake_lag_s

    def distance(extra_force: float, extra_mass: float) -> float:
        # constant force F0 plus quadratic drag c v^2 (aero + speed term of rolling):
        # s = ln(1 + c v0^2 / a0) / (2 c), after the equivalent delay dead time + lag
        m = m_w + extra_mass
        a0 = (fb + p.mass_kg * p.gravity_mps2 * p.roll_f0 + extra_force) / m
        c = (0.5 * p.air_density * p.cd_a_m2 + p.mass_kg * p.gravity_mps2 * p.roll_f2_s2pm2) / m
        return V100 * delay - 0.5 * a0 * p.brake_lag_s**2 + math.log(1 + c * V100**2 / a0) / (2 * c)

    # neglected by the hand formula, bounded from the parameters:
    # engine drag while locked: rpm <= max(rpm at 100 km/h in 6th, upshift_light) and ratio <= 2nd
    rpm_max = max(V100 / r * ratio(6) * RPM_PER_RAD_S, p.upshift_light_rpm)
    f_drag_max = friction_torque_nm(rpm_max) * ratio(2) / (r * p.driveline_eff)
    # engine inertia when locked: at most the one reflected through 2nd gear
    j_max = p.engine_inertia_kgm2 * ratio(2) ** 2 / r**2
    # idle creep below the speed at which 2nd opens its lock-up / shifts to 1st
    v_open = max(p.lockup_off_rpm, p.downshift_light_rpm) / RPM_PER_RAD_S / ratio(2) * r
    f_creep = (p.tc_capacity_nms2 * (p.idle_rpm / RPM_PER_RAD_S) ** 2 * p.tc_stall_ratio
               * ratio(1) * p.driveline_eff / r)
    a_min = (fb - f_creep) / (m_w + j_max)
    creep_extra = v_open**2 / (2 * a_min) - v_open**2 / (2 * fb / (m_w + j_max))
    d_lo = distance(f_drag_max, 0.0)
    d_hi = distance(0.0, j_max) + creep_extra
    d = _stop_distance(p, pressure)
    assert d_lo <= d <= d_hi
    assert d == pytest.approx(distance(0.0, 0.0), rel=0.02)  # measured -0.8 %
    # the simple v^2/(2a) + v (dead time + lag) is in the same place
    simple = V100**2 / (2 * fb / p.mass_kg) + V100 * delay
    assert d == pytest.approx(simple, rel=0.03)


def test_brake_dead_time_and_lag_add_their_distance() -> None:
    pressure = 6e6
    instant = dataclasses.replace(P, brake_dead_time_s=0.0, brake_lag_s=0.0)
    extra = _stop_distance(P, pressure) - _stop_distance(instant, pressure)
    a = P.brake_gain_n_per_pa * pressure / P.mass_kg
    delay = P.brake_dead_time_s + P.brake_lag_s
    hand = V100 * delay - 0.5 * a * P.brake_lag_s**2  # 1.937 m
    # during the delay the car only coasts: it starts braking slower by a_coast * delay
    tol = V100 * coast_decel(V100) * delay / a + 0.02
    assert extra == pytest.approx(hand, abs=tol)


def test_100_bar_decelerates_about_9_to_10() -> None:
    car = LongitudinalVehicle(P, V100, gear=6)
    car.advance(0.0, 1e7, 0.5)
    assert 9.0 <= -car.accel_mps2 <= 10.0
    assert car.brake_pressure_pa == pytest.approx(1e7, rel=1e-4)  # 9.6 time constants


def test_braking_capped_by_tyre_friction() -> None:
    strong = P.deviated(brake_factor=2.0)  # 150 bar would ask for 46 kN
    car = LongitudinalVehicle(strong, 50.0 / 3.6, gear=4)
    car.advance(0.0, 2e8, 0.5)  # also clamped to brake_max_pa
    assert car.brake_pressure_pa == pytest.approx(P.brake_max_pa, rel=1e-4)
    s = car.snapshot()
    assert s["brake_force_n"] <= P.tyre_mu * P.mass_kg * P.gravity_mps2 + 1e-6
    assert -car.accel_mps2 <= P.tyre_mu * P.gravity_mps2 + 0.5


# ------------------------------------------------------------------ grade
def test_grade_needs_m_g_sin_more_force() -> None:
    theta = math.atan(0.05)
    v0 = 80.0 / 3.6
    flat = LongitudinalVehicle(P, v0, gear=6)
    hill = LongitudinalVehicle(P, v0, gear=6)
    flat.advance(30.0, 0.0, 0.002)
    hill.advance(30.0, 0.0, 0.002, grade_rad=theta)
    m_e = m_eff_locked(6)
    # rolling resistance shrinks with cos(theta); everything else is the same
    roll = P.mass_kg * P.gravity_mps2 * (P.roll_f0 + P.roll_f2_s2pm2 * v0 * v0)
    extra_force = P.mass_kg * P.gravity_mps2 * math.sin(theta) - roll * (1 - math.cos(theta))
    assert extra_force == pytest.approx(808.1, abs=0.1)
    assert (flat.accel_mps2 - hill.accel_mps2) * m_e == pytest.approx(extra_force, rel=1e-3)


def test_stopped_car_is_held_on_an_uphill_and_rolls_downhill() -> None:
    up = LongitudinalVehicle(P)
    up.advance(0.0, 0.0, 5.0, grade_rad=math.atan(0.15))
    assert up.speed_mps == 0.0 and up.position_m == 0.0
    down = LongitudinalVehicle(P)
    down.advance(0.0, 0.0, 5.0, grade_rad=-math.atan(0.10))
    assert down.speed_mps > 2.0


# ------------------------------------------------------------------ deviations, determinism
def test_deviated_changes_what_it_says() -> None:
    d = P.deviated(mass_factor=1.1, drag_factor=0.9, roll_factor=1.2, torque_factor=0.8,
                   brake_factor=0.95)
    assert d.mass_kg == pytest.approx(1815.0)
    assert d.cd_a_m2 == pytest.approx(0.63)
    assert d.roll_f0 == pytest.approx(0.0126)
    assert d.roll_f2_s2pm2 == pytest.approx(3.6e-6)
    assert d.brake_gain_n_per_pa == pytest.approx(1.4725e-3)
    assert d.torque_map.torque_nm(90.0, 3500.0) == pytest.approx(0.8 * 238.0, abs=0.01)
    assert d.torque_map.torque_nm(0.0, 3500.0) == P.torque_map.torque_nm(0.0, 3500.0)
    same = [f.name for f in dataclasses.fields(P) if f.name not in {
        "mass_kg", "cd_a_m2", "roll_f0", "roll_f2_s2pm2", "brake_gain_n_per_pa", "torque_map_nm",
        "_map"}]
    assert all(getattr(d, n) == getattr(P, n) for n in same)
    assert P.mass_kg == 1650.0  # the original is untouched
    assert P.deviated() == P
    with pytest.raises(ValueError, match="mass_factor"):
        P.deviated(mass_factor=0.0)


def test_heavier_plant_accelerates_less_by_the_mass_ratio() -> None:
    heavy = P.deviated(mass_factor=1.1)
    a = LongitudinalVehicle(P, 22.0, gear=3)
    b = LongitudinalVehicle(heavy, 22.0, gear=3)
    # a = (F - R(m)) / m_eff(m): by hand from the last step's drive force and start speed
    for car, p in ((a, P), (b, heavy)):
        car.advance(90.0, 0.0, 0.5)
        v = car.speed_mps
        car.advance(90.0, 0.0, p.internal_dt_s)
        expected = (car.snapshot()["drive_force_n"] - resistances(v, p)) / m_eff_locked(3, p)
        assert car.accel_mps2 == pytest.approx(expected, rel=1e-9)
    assert b.accel_mps2 < a.accel_mps2


def _profile_run(p: PlantVehicleParams) -> list[dict]:
    car = LongitudinalVehicle(p, 15.0)
    out = []
    for k in range(400):
        thr = 40.0 if k % 80 < 50 else 0.0
        brk = 2e6 if 60 <= k % 80 < 75 else 0.0
        car.advance(thr, brk, 0.05, grade_rad=0.02 * math.sin(k / 30))
        out.append(car.snapshot())
    return out


def test_two_runs_are_identical() -> None:
    assert _profile_run(P) == _profile_run(PlantVehicleParams())


def test_non_finite_inputs_count_as_zero() -> None:
    a = LongitudinalVehicle(P, 20.0)
    b = LongitudinalVehicle(P, 20.0)
    a.advance(float("nan"), float("inf"), 1.0, grade_rad=float("nan"))
    b.advance(0.0, 0.0, 1.0)
    assert a.snapshot() == b.snapshot()


def test_inputs_are_clamped() -> None:
    a = LongitudinalVehicle(P, 20.0)
    b = LongitudinalVehicle(P, 20.0)
    a.advance(500.0, -5.0, 1.0)
    b.advance(90.0, 0.0, 1.0)
    assert a.snapshot() == b.snapshot()


def test_odd_dt_carries_the_remainder() -> None:
    a = LongitudinalVehicle(P, 20.0)
    b = LongitudinalVehicle(P, 20.0)
    a.advance(20.0, 0.0, 0.003)  # one step, 1 ms carried
    a.advance(20.0, 0.0, 0.003)  # two steps
    b.advance(20.0, 0.0, 0.006)
    assert a.snapshot() == b.snapshot()
    assert a.time_s == pytest.approx(0.006)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(0.0, 90.0), st.floats(0.0, 1.5e7), st.floats(-0.1, 0.1)),
        min_size=1, max_size=30,
    ),
    st.floats(0.0, 40.0),
)
def test_speed_never_negative(inputs: list[tuple[float, float, float]], v0: float) -> None:
    car = LongitudinalVehicle(P, v0)
    for thr, brk, grade in inputs:
        car.advance(thr, brk, 0.1, grade_rad=grade)
        assert car.speed_mps >= 0.0
        assert math.isfinite(car.position_m) and math.isfinite(car.engine_rpm)
        assert 1 <= car.gear <= len(P.gear_ratios)


def test_initial_gear_from_speed() -> None:
    assert LongitudinalVehicle(P, 0.0).gear == 1
    assert LongitudinalVehicle(P, V100).gear == 6
    # 40 km/h: 4th gives 40/3.6/0.312*4.058*9.549 = 1380 rpm < 1500, 3rd gives 1862 rpm
    assert LongitudinalVehicle(P, 40.0 / 3.6).gear == 3
    assert LongitudinalVehicle(P, 40.0 / 3.6, gear=5).gear == 5


def test_params_reject_a_hunting_shift_map() -> None:
    with pytest.raises(ValueError, match="hunt"):
        dataclasses.replace(P, downshift_light_rpm=1500.0)
    with pytest.raises(ValueError, match="mass_kg"):
        dataclasses.replace(P, mass_kg=-1.0)
    with pytest.raises(ValueError, match="gear"):
        LongitudinalVehicle(P, 10.0, gear=7)
