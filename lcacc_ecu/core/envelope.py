"""The authority of the ACC: ISO 15622 limits by speed, and the takeover request beyond them.

ISO 15622:2018 bounds what an ACC may command on its own: deceleration (5 m/s^2 below 5 m/s,
3.5 m/s^2 above 20 m/s), acceleration (4 / 2 m/s^2) and jerk (5 / 2.5 m/s^3), linear in between.
The MPC's inputs are held inside that envelope at the current speed. When a leader needs more
than the envelope's deceleration to keep ``min_gap_m`` (:func:`required_decel`), the ECU raises a
takeover request to the driver (:func:`next_takeover`); braking beyond the envelope is the
emergency-brake function's (:mod:`lcacc_ecu.core.aeb`), never the ACC's.
Pure functions of plain values; time enters as ``t_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lcacc_ecu.core.params import Envelope


@dataclass(frozen=True, slots=True)
class Limits:
    """Bounds on a_x_des for one cycle: decel/accel magnitudes (m/s^2), jerk (m/s^3)."""

    decel_mps2: float
    accel_mps2: float
    jerk_mps3: float


def _blend(v: float, low: float, high: float, e: Envelope) -> float:
    if v <= e.v_low_mps:
        return low
    if v >= e.v_high_mps:
        return high
    return low + (high - low) * (v - e.v_low_mps) / (e.v_high_mps - e.v_low_mps)


def iso_limits(speed_mps: float, e: Envelope) -> Limits:
    """ISO 15622's following limits at ``speed_mps`` (a non-finite speed: the high-speed ones)."""
    v = speed_mps if math.isfinite(speed_mps) else math.inf
    return Limits(_blend(v, e.decel_low_mps2, e.decel_high_mps2, e),
                  _blend(v, e.accel_low_mps2, e.accel_high_mps2, e),
                  _blend(v, e.jerk_low_mps3, e.jerk_high_mps3, e))


def command_limits(speed_mps: float, e: Envelope) -> Limits:
    """What the ECU commands on its own: the ISO limits, ``e.margin`` inside them."""
    lim = iso_limits(speed_mps, e)
    m = e.margin
    return Limits(m * lim.decel_mps2, m * lim.accel_mps2, m * lim.jerk_mps3)


def required_decel(gap_m: float, v_h: float, v_l: float, a_l: float, min_gap_m: float) -> float:
    """Smallest constant deceleration (>= 0) of the host that keeps ``min_gap_m`` to a leader
    ``gap_m`` ahead moving at ``v_l`` with constant acceleration ``a_l`` (braking to a stop).

    While the leader still moves when the speeds meet: (v_h - v_l)^2 / (2 room) on top of the
    leader's own deceleration; if the leader stops first: both stopping distances. Already
    inside ``min_gap_m`` and closing: infinite.
    """
    if not all(math.isfinite(x) for x in (gap_m, v_h, v_l, a_l)):
        return 0.0
    v_h, v_l = max(v_h, 0.0), max(v_l, 0.0)
    room = gap_m - min_gap_m
    b_l = max(-a_l, 0.0)  # the leader's deceleration
    closing = v_h - v_l
    if closing <= 0.0 and b_l == 0.0:
        return 0.0
    if room <= 0.0:
        return math.inf
    if closing > 0.0 and (b_l == 0.0 or 2.0 * room / closing < v_l / b_l):
        # the speeds meet while the leader still moves: relative deceleration closes the gap
        return b_l + closing * closing / (2.0 * room)
    # the leader stops first: both stopping distances
    return v_h * v_h / (2.0 * (room + v_l * v_l / (2.0 * b_l)))


@dataclass(frozen=True, slots=True)
class Takeover:
    """The takeover request's memory: on, and since when."""

    active: bool = False
    since_s: float = 0.0


def next_takeover(prev: Takeover, need_mps2: float, limit_mps2: float, t_s: float,
                  e: Envelope) -> Takeover:
    """On when the required deceleration exceeds ``takeover_on`` x the limit; off once it is
    below ``takeover_off`` x the limit and the request has stood ``takeover_hold_s``."""
    if not prev.active:
        if need_mps2 > e.takeover_on * limit_mps2:
            return Takeover(True, t_s)
        return prev
    if need_mps2 < e.takeover_off * limit_mps2 and t_s - prev.since_s >= e.takeover_hold_s:
        return Takeover(False, t_s)
    return prev
