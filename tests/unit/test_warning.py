"""MSS (eq. 1, 2) against hand-computed numbers with the default Mss parameters.

Defaults: tau_re 0.8 s, all tau_xx 1.0 s, a_rd -3 m/s^2, a_max -6 m/s^2, 5 km/h rule.
"""

import math

import pytest

from lcacc_ecu.core.params import Mss
from lcacc_ecu.core.types import ObjectTrack, Role
from lcacc_ecu.core.warning import (
    assess_lane_change,
    clip_style,
    mss_ld,
    mss_lo,
    mss_rd,
    mss_ro,
)

P = Mss()


def track(gap: float, speed: float, *, valid: bool = True) -> ObjectTrack:
    return ObjectTrack(present=True, valid=valid, age_s=0.0, gap_m=gap, speed_mps=speed)


ABSENT = ObjectTrack()


def test_mss_rd_faster_rear_uses_closing_term() -> None:
    # dv = 5: 0.8*5 + 25/6 + 25 = 33.1667 > floor 30
    assert mss_rd(25.0, 30.0, P) == pytest.approx(4.0 + 25.0 / 6.0 + 25.0)


def test_mss_rd_slightly_slower_stays_on_formula_branch() -> None:
    # dv = -1 >= -5/3.6: -0.8 + 1/6 + 25 = 24.3667 > floor 24
    assert mss_rd(25.0, 24.0, P) == pytest.approx(-0.8 + 1.0 / 6.0 + 25.0)


def test_mss_rd_obviously_slower_uses_headway_only() -> None:
    # dv = -2 < -5/3.6: tau_rd*v_rd = 23 (the formula would have given 24.0667)
    assert mss_rd(25.0, 23.0, P) == pytest.approx(23.0)


def test_mss_rd_threshold_belongs_to_formula_branch() -> None:
    # a threshold of exactly 2 m/s keeps the arithmetic exact: dv = -2 is not "< -2"
    p = Mss(slower_threshold_mps=2.0)
    assert mss_rd(25.0, 23.0, p) == pytest.approx(-1.6 + 4.0 / 6.0 + 25.0)
    assert mss_rd(25.0, 22.9, p) == pytest.approx(22.9)


def test_mss_ld_slower_leader_adds_stopping_difference() -> None:
    # 1.0*25 + (25^2 - 20^2)/(2*6) = 25 + 18.75
    assert mss_ld(25.0, 20.0, P) == pytest.approx(43.75)


def test_mss_ld_faster_leader_floors_at_headway() -> None:
    assert mss_ld(25.0, 30.0, P) == pytest.approx(25.0)


def test_mss_ro_and_lo_are_headways() -> None:
    assert mss_ro(20.0, P) == pytest.approx(20.0)
    assert mss_lo(25.0, P) == pytest.approx(25.0)
    other = Mss(tau_lo=1.5, tau_ro=2.0)
    assert mss_lo(20.0, other) == pytest.approx(30.0)
    assert mss_ro(20.0, other) == pytest.approx(40.0)


@pytest.mark.parametrize(
    ("style", "expected"), [(1.0, 1.0), (1.5, 1.5), (3.0, 2.0), (0.1, 0.5), (math.nan, 1.0)]
)
def test_style_clipped(style: float, expected: float) -> None:
    assert clip_style(style, P) == expected


def test_assessment_flags_only_the_vehicle_inside_its_spacing() -> None:
    a = assess_lane_change(
        25.0, track(30.0, 25.0), track(40.0, 20.0), ABSENT, track(40.0, 30.0), 1.0, P
    )
    assert not a.safe
    assert a.mask == 1 << Role.LD
    assert a.spacing[Role.LO].required_m == pytest.approx(25.0)
    assert a.spacing[Role.LO].margin_m == pytest.approx(5.0)
    assert a.spacing[Role.LD].margin_m == pytest.approx(40.0 - 43.75)
    assert a.spacing[Role.RD].margin_m == pytest.approx(40.0 - (4.0 + 25.0 / 6.0 + 25.0))
    ro = a.spacing[Role.RO]
    assert (ro.required_m, ro.actual_m, ro.margin_m) == (0.0, math.inf, math.inf)


def test_style_scales_every_required_gap() -> None:
    # aggressive driver: Ld needs 0.8*43.75 = 35 m < 40 m -> safe
    a = assess_lane_change(
        25.0, track(30.0, 25.0), track(40.0, 20.0), ABSENT, track(40.0, 30.0), 0.8, P
    )
    assert a.safe and a.mask == 0
    assert a.spacing[Role.LD].required_m == pytest.approx(35.0)
    # conservative driver: Lo (closing at 2 m/s) needs 1.5*25 = 37.5 m > 30 m, Rd 1.5*33.17 =
    # 49.75 > 40
    b = assess_lane_change(
        25.0, track(30.0, 23.0), track(80.0, 20.0), ABSENT, track(40.0, 30.0), 1.5, P
    )
    assert b.mask == (1 << Role.LO) | (1 << Role.RD)
    assert b.spacing[Role.LO].required_m == pytest.approx(37.5)


def test_absent_and_invalid_vehicles_never_at_fault() -> None:
    a = assess_lane_change(25.0, ABSENT, track(0.0, 0.0, valid=False), ABSENT, ABSENT, 1.0, P)
    assert a.safe and a.mask == 0
    assert all(s.margin_m == math.inf for s in a.spacing)


def test_zero_gap_present_vehicle_is_at_fault() -> None:
    a = assess_lane_change(25.0, ABSENT, ABSENT, track(0.0, 25.0), ABSENT, 1.0, P)
    assert a.mask == 1 << Role.RO


def test_the_hold_gap_cap_of_the_lo_term_only_while_not_closing() -> None:
    """Issue 30: following at the 1.0 s setting, eq. 1's Lo term (tau_lo 1.0 s x 25 m/s = 25 m)
    is capped at 0.9 x the ECU's own gap (0.9 x 25 = 22.5 m), so its own distance never
    refuses a change. Closing at 8 m/s 23.75 m behind (0.95 s) is no gap the ECU holds: the
    cap no longer applies and the change is refused for Lo."""
    hold = 1.0 * 25.0
    steady = assess_lane_change(25.0, track(23.75, 24.5), ABSENT, ABSENT, ABSENT, 1.0, P, hold)
    assert steady.safe and steady.spacing[Role.LO].required_m == pytest.approx(22.5)
    closing = assess_lane_change(25.0, track(23.75, 17.0), ABSENT, ABSENT, ABSENT, 1.0, P, hold)
    assert not closing.safe and closing.mask == 1 << Role.LO
    assert closing.spacing[Role.LO].required_m == pytest.approx(25.0)
    # the threshold (1.0 m/s of closing) belongs to the capped side
    edge = assess_lane_change(25.0, track(23.75, 24.0), ABSENT, ABSENT, ABSENT, 1.0, P, hold)
    assert edge.safe


def test_an_escape_from_a_too_close_lo_asks_only_to_stay_clear_of_it() -> None:
    """Issue 30: Lo 10 m ahead of H at 25 m/s (0.4 s; eq. 1 wants 25 m). Not closing fast, the
    change is the way out: Lo asks only escape_gap_m (2) + closing x escape_clear_s (4.5) +
    Lo's braking x 4.5^2 / 2. Closing at 0.5 m/s, Lo at -0.4 m/s^2: 2 + 2.25 + 4.05 = 8.3 m <
    10 m, safe. Lo braking at -1.0: 2 + 2.25 + 10.125 = 14.375 m > 10 m, refused for Lo. Closing
    at 2 m/s (beyond hold_gap_closing_mps): eq. 1's 25 m, refused."""
    def lo(speed: float, accel: float) -> ObjectTrack:
        return ObjectTrack(present=True, valid=True, age_s=0.0, gap_m=10.0, speed_mps=speed,
                           accel_mps2=accel)

    hold = 1.5 * 25.0
    out = assess_lane_change(25.0, lo(24.5, -0.4), ABSENT, ABSENT, ABSENT, 1.0, P, hold)
    assert out.safe and out.spacing[Role.LO].required_m == pytest.approx(8.3)
    assert out.spacing[Role.LO].margin_m == pytest.approx(1.7)
    braking = assess_lane_change(25.0, lo(24.5, -1.0), ABSENT, ABSENT, ABSENT, 1.0, P, hold)
    assert braking.mask == 1 << Role.LO
    assert braking.spacing[Role.LO].required_m == pytest.approx(14.375)
    closing = assess_lane_change(25.0, lo(23.0, 0.0), ABSENT, ABSENT, ABSENT, 1.0, P, hold)
    assert closing.mask == 1 << Role.LO and closing.spacing[Role.LO].required_m == 25.0
    # at or beyond the capped requirement nothing changes: the escape is only the way out
    held = assess_lane_change(25.0, ObjectTrack(present=True, valid=True, gap_m=34.0,
                                                speed_mps=25.0), ABSENT, ABSENT, ABSENT, 1.0,
                              P, hold)
    assert held.safe and held.spacing[Role.LO].required_m == pytest.approx(25.0)
