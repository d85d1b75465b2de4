"""Lane-change progress from the lane camera, shared by the ECU and the plant simulator.

Conventions: ``lane_index`` counts lanes from the right-most (0) leftwards; ``lat_offset_m`` is
measured from the centre of the CURRENT lane, positive to the left; ``direction`` is +1 for a
change to the left and -1 for a change to the right. Progress is 0 at the origin lane centre,
0.5 on the lane line and 1 at the destination lane centre.
"""

from __future__ import annotations


def _check(lane_width_m: float, direction: int) -> None:
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 (left) or -1 (right), not {direction!r}")
    if not lane_width_m > 0.0:
        raise ValueError(f"lane width must be > 0 m, not {lane_width_m!r}")


def progress(
    lat_offset_m: float,
    lane_width_m: float,
    lane_index: int,
    origin_lane_index: int,
    direction: int,
) -> float:
    """p = direction*((lane_index - origin)*width + offset)/width, clipped to [0, 1]."""
    _check(lane_width_m, direction)
    raw = direction * ((lane_index - origin_lane_index) * lane_width_m + lat_offset_m)
    return min(max(raw / lane_width_m, 0.0), 1.0)


def crossed(lane_index: int, origin_lane_index: int, direction: int) -> bool:
    """The host's reference point has crossed into a lane in the manoeuvre's direction."""
    return direction * (lane_index - origin_lane_index) >= 1


def complete(
    lat_offset_m: float,
    lane_index: int,
    origin_lane_index: int,
    direction: int,
    done_offset_m: float,
) -> bool:
    """In the destination lane (origin + direction) and within ``done_offset_m`` of its centre.

    ``done_offset_m`` is ``params.modes.lane_done_offset_m`` on both sides of the bus.
    """
    return lane_index == origin_lane_index + direction and abs(lat_offset_m) <= done_offset_m
