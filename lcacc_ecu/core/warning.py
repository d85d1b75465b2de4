"""Lane-change warning: minimum safety spacing (MSS) of the paper's eq. 1 and 2.

Each surrounding vehicle gets a required gap (its MSS scaled by the driver's style c_style), the
actual gap and the margin between them. A lane change is safe when no margin is negative. A
vehicle that is absent (or not usable) imposes nothing: required 0, actual +inf, never at fault.
Eq. 1 takes the vehicles' speeds; for a track whose acceleration is only estimated (radar alone,
no fresh V2V: core.fusion) it takes the speed that acceleration, made ``est_accel_margin_mps2``
worse, reaches after the reaction time ``tau_re`` when that is the more demanding (a leader
slower, a rear vehicle faster): the warning stays on the safe side of the estimate's error.

Lo is the vehicle a lane change leaves. When H is too close to Lo but not closing on it fast,
the change is the way out of that gap (an *escape*), and refusing it keeps H where it is least
safe: Lo then asks only that H stays clear of it until H is out of its lane
(:func:`lo_escape_m`), never eq. 1's full headway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lcacc_ecu.core.params import Mss
from lcacc_ecu.core.types import ObjectTrack, Role, Source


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


def lo_escape_m(v_h: float, lo: ObjectTrack, p: Mss) -> float:
    """The gap an escape needs now: H at its speed, Lo braking on as it brakes, still
    ``escape_gap_m`` apart after ``escape_clear_s`` (when H is out of Lo's lane)."""
    t = p.escape_clear_s
    closing = max(v_h - lo.speed_mps, 0.0)
    braking = max(-lo.accel_mps2, 0.0)
    return p.escape_gap_m + closing * t + 0.5 * braking * t * t


def mss_speed(track: ObjectTrack, rear: bool, p: Mss) -> float:
    """The speed eq. 1 uses for ``track`` (module docstring)."""
    if track.source & Source.V2V:
        return track.speed_mps
    if rear:
        a = track.accel_mps2 + p.est_accel_margin_mps2
        return track.speed_mps + max(a, 0.0) * p.tau_re
    a = track.accel_mps2 - p.est_accel_margin_mps2
    return max(track.speed_mps + min(a, 0.0) * p.tau_re, 0.0)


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

    While H closes on Lo no faster than ``p.hold_gap_closing_mps``, the Lo term never asks for
    more than ``p.hold_gap_fraction`` x ``hold_gap_m``, the gap the ECU itself holds behind Lo
    (following at its own distance must not refuse a change), and a Lo closer than that asks
    only for the escape's gap (module docstring). Closing fast, H is not at a gap it holds and
    the gap shrinks through the manoeuvre: eq. 1's Lo term counts whole."""
    c = clip_style(style, p)
    lo_required = c * mss_lo(v_h, p)
    if v_h - lo.speed_mps <= p.hold_gap_closing_mps:
        lo_required = min(lo_required, p.hold_gap_fraction * hold_gap_m)
        if lo.usable and lo.gap_m < lo_required:  # too close to stay: leaving is the way out
            lo_required = lo_escape_m(v_h, lo, p)
    spacing = (
        _spacing(lo, lo_required, 1.0),
        _spacing(ld, mss_ld(v_h, mss_speed(ld, False, p), p), c),
        _spacing(ro, mss_ro(mss_speed(ro, True, p), p), c),
        _spacing(rd, mss_rd(v_h, mss_speed(rd, True, p), p), c),
    )
    mask = 0
    for bit, sp in zip(_BITS, spacing, strict=True):
        if sp.margin_m < 0.0:
            mask |= bit
    return LaneChangeAssessment(safe=mask == 0, mask=mask, spacing=spacing)
