"""Inverse longitudinal model: round trip, hysteresis, exclusivity, clamps, gear estimate."""

import dataclasses
import math

import numpy as np
import pytest

from lcacc_ecu.core.inverse import InverseModel, forward_accel
from lcacc_ecu.core.params import Vehicle

P = Vehicle()


def test_coast_accel_hand_computed() -> None:
    # v = 20 m/s, 6th gear: aero 0.5*1.2*0.68*400 = 163.2 N, roll 0.012*1600*9.81 = 188.352 N,
    # engine drag 25*0.7*3.9*0.9/0.31 = 198.145 N; m_eff = 1600*1.05 = 1680 kg
    expected = -(163.2 + 188.352 + 25 * 0.7 * 3.9 * 0.9 / 0.31) / 1680
    assert InverseModel(P).coast_accel(20.0, 6) == pytest.approx(expected)
    assert forward_accel(P, 0.0, 0.0, 20.0, 6, 2000.0) == pytest.approx(expected)


def test_brake_pressure_hand_computed() -> None:
    inv = InverseModel(P)
    a_coast = inv.coast_accel(20.0, 6)
    throttle, brake = inv.command(-2.0, 20.0, 6, 2000.0)
    assert throttle == 0.0
    assert brake == pytest.approx(1680 * (a_coast + 2.0) / 1.6e-3)


def test_full_throttle_torque_hand_computed() -> None:
    # 3rd gear, 2500 rpm -> 250 Nm full load: a = (250*1.4*3.9*0.9/0.31 - resistance)/1680
    v = 10.0
    expected = (250 * 1.4 * 3.9 * 0.9 / 0.31 - (0.5 * 1.2 * 0.68 * v * v + 188.352)) / 1680
    assert forward_accel(P, 90.0, 0.0, v, 3, 2500.0) == pytest.approx(expected)


def test_round_trip_against_forward_model() -> None:
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(400):
        v = rng.uniform(0.0, 45.0)
        gear = int(rng.integers(1, 7))
        rpm = rng.uniform(900.0, 6000.0)
        a = rng.uniform(-6.0, 3.0)
        inv = InverseModel(P)
        throttle, brake = inv.command(a, v, gear, rpm)
        if throttle == P.throttle_max_deg or brake == P.brake_max_pa:
            continue  # saturated actuator: no exact round trip
        assert forward_accel(P, throttle, brake, v, gear, rpm) == pytest.approx(a, abs=1e-9)
        checked += 1
    assert checked > 300


def test_no_chatter_around_the_coast_line() -> None:
    inv = InverseModel(P)
    a_coast = inv.coast_accel(25.0, 6)
    inv.command(a_coast + 0.5, 25.0, 6, 2100.0)  # throttle in charge
    for k in range(200):
        a = a_coast + 0.12 * math.sin(0.3 * k)  # wanders inside the 0.15 band
        _, brake = inv.command(a, 25.0, 6, 2100.0)
        assert brake == 0.0
    inv.command(a_coast - 1.0, 25.0, 6, 2100.0)  # brake in charge
    for k in range(200):
        a = a_coast + 0.12 * math.sin(0.3 * k)
        throttle, _ = inv.command(a, 25.0, 6, 2100.0)
        assert throttle == 0.0
    throttle, brake = inv.command(a_coast + 0.2, 25.0, 6, 2100.0)  # leaves the band: switches
    assert throttle > 0.0 and brake == 0.0


def test_never_both_and_within_limits() -> None:
    rng = np.random.default_rng(5)
    inv = InverseModel(P)
    for _ in range(2000):
        a = rng.uniform(-15.0, 8.0)
        throttle, brake = inv.command(a, rng.uniform(0, 60), int(rng.integers(0, 9)),
                                      rng.uniform(-100, 7000))
        assert not (throttle > 0.0 and brake > 0.0)
        assert 0.0 <= throttle <= P.throttle_max_deg
        assert 0.0 <= brake <= P.brake_max_pa


def test_clamps() -> None:
    inv = InverseModel(P)
    assert inv.command(8.0, 30.0, 6, 2500.0) == (P.throttle_max_deg, 0.0)
    inv.reset()
    assert inv.command(-20.0, 30.0, 6, 2500.0) == (0.0, P.brake_max_pa)
    assert inv.command(math.nan, 30.0, 6, 2500.0) == (0.0, 0.0)


@pytest.mark.parametrize(("speed", "expected"), [(25.0, 6), (10.0, 3), (0.0, 1), (math.nan, 1)])
def test_gear_estimated_when_unknown(speed: float, expected: int) -> None:
    # rpm in gear g at v: v/0.31*3.9*60/(2 pi)*ratio_g; 10 m/s: 3rd 1682 rpm, 4th 1261 rpm
    inv = InverseModel(P)
    ref = InverseModel(P)
    v = speed if math.isfinite(speed) else 0.0
    assert inv.coast_accel(speed, 0) == pytest.approx(ref.coast_accel(v, expected))
    assert inv.coast_accel(speed, 9) == pytest.approx(ref.coast_accel(v, expected))


def test_brake_only_ignores_the_throttle_side() -> None:
    inv = InverseModel(P)
    assert inv.brake_only(0.5, 20.0, 6) == 0.0
    a_coast = inv.coast_accel(20.0, 6)
    assert inv.brake_only(-3.0, 20.0, 6) == pytest.approx(1680 * (a_coast + 3.0) / 1.6e-3)


def test_actuate_is_command_without_memory() -> None:
    inv, pure = InverseModel(P), InverseModel(P)
    last = None
    for a in (0.5, -0.6, -0.75, -0.9, 0.1, -0.7, math.nan, -3.0):  # across the band and back
        throttle, brake, now = pure.actuate(a, 25.0, 6, 2100.0, last)
        assert inv.command(a, 25.0, 6, 2100.0) == (throttle, brake)
        assert now == last if math.isnan(a) else now in ("throttle", "brake")
        last = now
    # what actuate was called with before does not matter: only the ``last`` passed in
    for prev in (None, "throttle", "brake"):
        assert pure.actuate(-0.7, 25.0, 6, 2100.0, prev) == \
            InverseModel(P).actuate(-0.7, 25.0, 6, 2100.0, prev)


def test_first_gear_uses_the_creep_line_and_the_paper_profile_the_drag_model() -> None:
    """Issue 26's stop that crawled: in 1st the torque converter is open and the car creeps
    (tools/coastdown.py), so the closed-throttle line is the calibrated creep line, not the
    engine's drag (-0.72 m/s^2 at any speed). At 2.0 m/s it is half-way between -0.15 (1.75)
    and -0.36 (2.25): -0.255 m/s^2, so a_des = -0.3 needs 1680 * 0.045 / 1.6e-3 = 47,250 Pa of
    brake, where the drag model coasted (and the car crept on at ~0 m/s^2)."""
    inv = InverseModel(P)
    assert inv.coast_accel(2.0, 1) == pytest.approx(-0.255)
    assert inv.coast_accel(0.0, 1) == pytest.approx(0.42)  # flat below the axis: creeps
    throttle, brake = inv.command(-0.3, 2.0, 1, 800.0)
    assert throttle == 0.0 and brake == pytest.approx(1680 * 0.045 / 1.6e-3)
    # the throttle acts between the creep line and full load: half the torque fraction at
    # 1.0 m/s (creep 0.18 m/s^2) lands half-way to full throttle's acceleration
    full = forward_accel(P, 90.0, 0.0, 1.0, 1, 900.0)
    assert forward_accel(P, 90.0 * 0.5 ** (1 / 1.5), 0.0, 1.0, 1, 900.0) == pytest.approx(
        0.18 + 0.5 * (full - 0.18))
    drag = InverseModel(dataclasses.replace(P, creep_line=False))
    # 2nd gear and above keep the drag model; so does the paper's calibration in 1st
    assert inv.coast_accel(5.0, 2) == drag.coast_accel(5.0, 2)
    assert drag.coast_accel(2.0, 1) == pytest.approx(
        -(25 * 3.6 * 3.9 * 0.9 / 0.31 + 0.5 * 1.2 * 0.68 * 4.0 + 188.352) / 1680)
    from lcacc_ecu.config import load_profile
    assert not load_profile("paper").vehicle.creep_line
    assert load_profile("product").vehicle.creep_line
