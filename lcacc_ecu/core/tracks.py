"""Object tracks smoothed over time: radar/V2V noise must not reach the MPC as phantom braking.

Each role's track is a small constant-acceleration estimate (gap, the object's speed and
acceleration) predicted one cycle ahead and corrected towards the measurement with fixed gains
(an alpha-beta filter: the steady-state form of a Kalman filter). The prediction keeps the
estimate unbiased on a braking or closing object, so smoothing costs little reaction time; an
acceleration that jumps beyond the noise (a leader starting to brake) is followed at once. A
new object (another OBJECT_ID, or a measurement outside the gates around the prediction), an
absent track restarts the estimate from the measurement. The input is the fused track
(fusion.py); its source and V2V age pass through. Pure: the estimate is a value the controller
keeps; time enters as ``T``.

A *lost* track (its frames invalid or missing) whose role may coast (Lo: modes rule 5) is
predicted on from its last estimate until it is seen again (a valid measurement, with or without
a vehicle): for ``tracks.coast_s`` (a dropout) with the acceleration it had if that was braking
and 0 otherwise (never an acceleration it cannot be seen doing), so a leader that was braking
when its radar track dropped is assumed to go on braking; beyond that as the worst plausible
leader, braking at least ``tracks.unseen_decel_mps2`` until it stands (a leader nobody sees may
have stopped; forgetting it is driving blind). The prediction comes out ``coasted`` (not
``valid``) with ``age_s`` = how long it has been predicted: it constrains the MPC and the
takeover kinematics, but nobody follows it and no lane change is assessed safe on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lcacc_ecu.core.params import Tracks
from lcacc_ecu.core.types import Lane, ObjectTrack, Source


@dataclass(frozen=True, slots=True)
class TrackEstimate:
    """The smoothed state of one object."""

    object_id: int
    gap_m: float
    speed_mps: float
    accel_mps2: float
    coast_s: float = 0.0  # how long the estimate has been predicted without a measurement


def smooth_speed(prev: float | None, speed_mps: float, accel_mps2: float, T: float,
                 gain: float) -> float:
    """The host speed: predicted with the measured acceleration, corrected with ``gain``."""
    if prev is None:
        return speed_mps
    pred = prev + T * accel_mps2
    return max(pred + gain * (speed_mps - pred), 0.0)


def coast_track(prev: TrackEstimate | None, meas: ObjectTrack, v_h: float, T: float,
                p: Tracks) -> tuple[ObjectTrack, TrackEstimate | None]:
    """A lost track predicted one cycle on from ``prev`` (see the module docstring), or the
    measurement itself when there is nothing to predict from."""
    if prev is None:
        return meas, None
    coast = prev.coast_s + T
    accel = min(prev.accel_mps2, 0.0)
    if _beyond_dropout(coast, p):  # unseen for longer than a dropout: it may be stopping
        accel = min(accel, -p.unseen_decel_mps2)
    speed = max(prev.speed_mps + T * accel, 0.0)
    gap = max(prev.gap_m + T * (prev.speed_mps - v_h), 0.0)
    accel = accel if speed > 0.0 else 0.0
    est = TrackEstimate(prev.object_id, gap, speed, accel, coast)
    out = ObjectTrack(True, False, coast, gap, speed - v_h, speed, accel, Lane.OWN,
                      prev.object_id, Source.NONE, math.inf, True)
    return out, est


def _beyond_dropout(coast_s: float, p: Tracks) -> bool:
    """Predicted longer than ``tracks.coast_s`` (a sum of cycle times: 1e-9 absorbs its
    rounding, so the 40th cycle of 50 ms is still inside 2 s on every CPU)."""
    return coast_s > p.coast_s + 1e-9


def unseen(track: ObjectTrack, p: Tracks) -> bool:
    """A coasted track predicted for longer than a dropout (``tracks.coast_s``)."""
    return track.coasted and _beyond_dropout(track.age_s, p)


def smooth_track(prev: TrackEstimate | None, meas: ObjectTrack, v_h: float, T: float,
                 p: Tracks, *, coast: bool = False) -> tuple[ObjectTrack, TrackEstimate | None]:
    """(the track the algorithm uses, the estimate to keep) for one cycle's measurement;
    ``coast``: a lost measurement is predicted on (:func:`coast_track`)."""
    if not meas.usable:
        if coast and not meas.valid:
            return coast_track(prev, meas, v_h, T, p)
        return meas, None
    gap = speed = 0.0
    if prev is not None and prev.object_id == meas.object_id:
        gap = prev.gap_m + T * (prev.speed_mps - v_h)
        speed = prev.speed_mps + T * prev.accel_mps2
    if (prev is None or prev.object_id != meas.object_id or abs(meas.gap_m - gap) > p.gap_gate_m
            or abs(meas.speed_mps - speed) > p.speed_gate_mps):  # not the object estimated
        est = TrackEstimate(meas.object_id, meas.gap_m, meas.speed_mps, meas.accel_mps2)
        return meas, est
    accel = prev.accel_mps2
    gap += p.gap_gain * (meas.gap_m - gap)
    speed += p.speed_gain * (meas.speed_mps - speed)
    innovation = meas.accel_mps2 - accel
    # a change beyond the noise (a leader starting to brake) is taken at once, noise is smoothed
    gain = p.accel_gain if abs(innovation) < p.accel_jump_mps2 else p.accel_jump_gain
    accel += gain * innovation
    gap, speed = max(gap, 0.0), max(speed, 0.0)
    est = TrackEstimate(meas.object_id, gap, speed, accel)
    # the constructor, not dataclasses.replace: this runs four times a cycle (~5 us saved each)
    out = ObjectTrack(meas.present, meas.valid, meas.age_s, gap, speed - v_h, speed, accel,
                      meas.lane, meas.object_id, meas.source, meas.v2v_age_s)
    return out, est
