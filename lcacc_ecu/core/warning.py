"""Lane-change warning: minimum safety spacing (MSS) of the paper's eq. 1 and 2.

Each surrounding vehicle gets a required gap (its MSS scaled by the driver's style c_style), the
actual gap and the margin between them. A lane change is safe when no margin is negative. A
vehicle that is absent (or not usable) imposes nothing: required 0, actual +inf, never at fault.

The MSS (eq. 1-2, tau = ``mss.tau_*``) is a safety spacing; the MPC's safety index (eq. 11,
Table II means) asks for more. :func:`eq11_unreachable` makes the two consistent: the
destination lane's Ld and Rd must be at their eq. 11 distance now or reach it within one lane
change at constant speeds (``mss.eq11_reach_s``), else the change is unsafe too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lcacc_ecu.core.params import Mss, Safety
from lcacc_ecu.core.types import ObjectTrack, Role


@dataclass(frozen=True)
class Spacing:
    """Required vs actual gap to one vehicle; ``margin_m = actual_m - required_m``."""

    required_m: float
    actual_m: float
    margin_m: float


_BITS = tuple(1 << int(role) for role in Role)
ABSENT = Spacing(required_m=0.0, actual_m=math.inf, margin_m=math.inf)


@dataclass(frozen=True)
class LaneChangeAssessment:
    """Result of eq. 1-2 for the four vehicles; bit ``Role.X`` of ``mask`` set = X at fault."""

    safe: bool
    mask: int
    spacing: tuple[Spacing, Spacing, Spacing, Spacing]  # indexed by Role


def mss_rd(v_h: float, v_rd: float, p: Mss) -> float:
    """Eq. 1, Rd-H: Rd reacts after tau_re, brakes at a_rd and must end tau_rd*v_h behind H.

    When Rd is "obviously slower" (dv < -5 km/h) only the time-headway term tau_rd*v_rd counts.
    """
    dv = v_rd - v_h
    floor = p.tau_rd * v_rd
    if dv < -p.slower_threshold_mps:
        return floor
    closing = p.tau_re * dv - dv * dv / (2.0 * p.a_rd) + p.tau_rd * v_h
    return max(closing, floor)


def mss_ld(v_h: float, v_ld: float, p: Mss) -> float:
    """Eq. 1, H-Ld: Ld brakes at a_max, H follows after tau_ld at the same rate; both stop apart."""
    a = p.a_max_brake
    stopping = p.tau_ld * v_h - v_h * v_h / (2.0 * a) + v_ld * v_ld / (2.0 * a)
    return max(stopping, p.tau_ld * v_h)


def mss_ro(v_ro: float, p: Mss) -> float:
    """Eq. 1, Ro-H: Ro's safe time headway at its own speed."""
    return p.tau_ro * v_ro


def mss_lo(v_h: float, p: Mss) -> float:
    """Eq. 1, H-Lo: H's safe time headway to Lo."""
    return p.tau_lo * v_h


def clip_style(style: float, p: Mss) -> float:
    """c_style of eq. 2 limited to [style_min, style_max]; a non-finite value means nominal 1."""
    if not math.isfinite(style):
        return 1.0
    return min(max(style, p.style_min), p.style_max)


def _spacing(track: ObjectTrack, mss_m: float, c_style: float) -> Spacing:
    if not track.usable:
        return ABSENT
    required = c_style * mss_m
    return Spacing(required_m=required, actual_m=track.gap_m, margin_m=track.gap_m - required)


def assess_lane_change(
    v_h: float,
    lo: ObjectTrack,
    ld: ObjectTrack,
    ro: ObjectTrack,
    rd: ObjectTrack,
    style: float,
    p: Mss,
    hold_gap_m: float = math.inf,
) -> LaneChangeAssessment:
    """Eq. 2: d_c = c_style * d_m per vehicle; safe when no usable vehicle is inside its d_c.

    The Lo term never asks for more than ``p.hold_gap_fraction`` x ``hold_gap_m``, the gap the
    ECU itself holds behind Lo: following at its own distance must not refuse a change."""
    c = clip_style(style, p)
    lo_required = min(c * mss_lo(v_h, p), p.hold_gap_fraction * hold_gap_m)
    spacing = (
        _spacing(lo, lo_required, 1.0),
        _spacing(ld, mss_ld(v_h, ld.speed_mps, p), c),
        _spacing(ro, mss_ro(ro.speed_mps, p), c),
        _spacing(rd, mss_rd(v_h, rd.speed_mps, p), c),
    )
    mask = 0
    for bit, sp in zip(_BITS, spacing, strict=True):
        if sp.margin_m < 0.0:
            mask |= bit
    return LaneChangeAssessment(safe=mask == 0, mask=mask, spacing=spacing)


def eq11_unreachable(v_h: float, ld: ObjectTrack, rd: ObjectTrack, sf: Safety, thw_ld_s: float,
                     horizon_s: float) -> int:
    """Mask (bits ``Role.LD``, ``Role.RD``) of the destination-lane vehicles whose eq. 11 margin
    is negative now and stays so for ``horizon_s`` at constant speeds.

    At constant speeds eq. 11's safe distance is constant and the gap changes at the opening
    speed, so the best margin within the horizon is ``gap - safe + max(0, opening) * horizon``.
    ``thw_ld_s``: the THW the MPC uses for Ld (Table II floored below the tracking target).
    """
    mask = 0
    if ld.usable:
        safe = max(thw_ld_s * v_h, sf.ttc_ld * (v_h - ld.speed_mps))
        if ld.gap_m - safe + max(0.0, ld.speed_mps - v_h) * horizon_s < 0.0:
            mask |= 1 << int(Role.LD)
    if rd.usable:
        safe = max(sf.thw_rd * rd.speed_mps, sf.ttc_rd * (rd.speed_mps - v_h))
        if rd.gap_m - safe + max(0.0, v_h - rd.speed_mps) * horizon_s < 0.0:
            mask |= 1 << int(Role.RD)
    return mask
