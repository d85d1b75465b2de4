"""Radar + V2V fusion: one track per role from whichever source is fresh, each value with its age.

Per role and cycle (``fuse_role``), from the radar report (OBJ_xx: gap, relative speed) and the
latest V2V message (V2V_xx: the sender's speed, acceleration and GNSS gap, ``age_s`` old):

- **V2V fresh**: valid, of an object (OBJECT_ID 0 is the on-board unit's "nobody in this role
  sends V2V"), not older than ``fusion.v2v_max_age_s`` and, when the radar sees an object, from
  the same OBJECT_ID. Its values are extrapolated by their age at constant
  acceleration: ``v = v_msg + a_msg age``.
- **Radar + V2V** (``Source.RADAR | Source.V2V``): gap and relative speed from the radar, speed and
  acceleration from V2V (the paper's assumption).
- **Radar only** (V2V stale, lost or the vehicle has none): speed = host speed + relative speed;
  acceleration from an alpha-beta filter on that speed (gains ``radar_alpha``, ``radar_beta``
  per radar frame, Benedict-Bordner: beta = alpha^2 / (2 - alpha)). While V2V is fresh the
  filter runs too, its acceleration held at the V2V value, so a V2V loss hands over without a
  jump; a new object (other OBJECT_ID) restarts it at acceleration 0.
- **V2V only** (the radar works and sees nothing in that role: the vehicle is outside every
  field of view, e.g. beside the host, or beyond the radars' range): the GNSS gap
  extrapolated by the age with the mean relative speed over it, shortened by
  ``v2v_only_margin_m`` (a wider safety margin: every gap constraint and the MSS then hold
  against a vehicle that much closer). A GNSS gap at the end of V2V_xx_GAP's range
  (``fusion.gap_max_m``, 250 m) is saturated: the vehicle is that far or farther, and the role
  is absent, as beyond the radars' range (its gap read constant while V2V said it pulled away:
  the plausibility guard marked the leader lost, and the ECU slowed the car for it).
- Radar invalid (timed out, faulty): the track is invalid, whatever V2V says (a failed sensor is
  a fault to report, not to bridge silently).
- **Implausible**: a V2V-only vehicle claimed where the radar looks (``radar_looks``: the own
  lane up to ``fusion.radar_front_view_m`` / ``radar_rear_view_m``, the adjacent lane beyond
  the blind zone) while the radar, working, sees nothing there: present and invalid, as a
  lost sensor (no hard braking for it: an Lo caps CC at the speed of the moment). Issue 25: 60
  forged, valid V2V_LO frames braked the car at -7 m/s^2 from 100 km/h to a standstill on an
  empty road.
- **Unverified**: a V2V-only vehicle in the radar's blind zone (gap <= ``fusion.blind_zone_m``:
  beside the host) whose V2V then goes silent, corrupt or stale is present and invalid, as
  behind a lost sensor, not absent: the driver was let change lanes into it (issue 25). The
  role is verified empty again only on evidence: the on-board unit's "nobody in this role"
  (a valid V2V message with OBJECT_ID 0), the radar taking the role over, or V2V back. A
  vehicle whose V2V is lost farther away is absent as before: it cannot come close without
  crossing the radar's view.
- Neither source: absent.

``cooperative`` says whether the leaders the LCACC blends are known by V2V: when not, the
controller falls back to the radar ACC's target switch (weights.acc_baseline_weights).
The MSS warning treats a radar-only track's estimated acceleration with a margin
(warning.mss_speed, ``mss.est_accel_margin_mps2``).
Pure: the memory (:class:`RoleMemory`) is a value the caller keeps; time enters as ``now_s``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from lcacc_ecu.core.params import Fusion as FusionParams
from lcacc_ecu.core.types import Lane, ObjectTrack, RadarObject, Role, Source, V2VObject

__all__ = ["FusionParams", "RadarEstimate", "RoleMemory", "V2VLossMeter", "cooperative",
           "fuse_role", "radar_looks", "source_mask"]

REAR = (Role.RO, Role.RD)


@dataclass(frozen=True, slots=True)
class RadarEstimate:
    """Alpha-beta state of one role's object speed from radar (radar-only acceleration)."""

    object_id: int
    t_meas_s: float  # time of the radar measurement last used
    speed_mps: float
    accel_mps2: float


@dataclass(frozen=True, slots=True)
class RoleMemory:
    """What the fusion keeps of one role between cycles."""

    radar: RadarEstimate | None = None  # the radar-only acceleration filter
    blind_id: int = 0  # OBJECT_ID of a V2V-only vehicle last seen in the blind zone (0: none)


def _radar_filter(prev: RadarEstimate | None, r: RadarObject, v_host: float, now_s: float,
                  v2v_accel: float | None, p: FusionParams) -> RadarEstimate:
    """The filter after this cycle's radar report (a frame already used is not used twice)."""
    t_meas = now_s - r.age_s
    z = v_host + r.rel_speed_mps
    if prev is None or prev.object_id != r.object_id or not math.isfinite(prev.speed_mps):
        return RadarEstimate(r.object_id, t_meas, z, v2v_accel if v2v_accel is not None else 0.0)
    dt = t_meas - prev.t_meas_s
    if dt <= 1e-9:
        return prev
    pred = prev.speed_mps + dt * prev.accel_mps2
    res = z - pred
    accel = prev.accel_mps2 + p.radar_beta / dt * res
    if v2v_accel is not None:
        accel = v2v_accel  # V2V knows it: the filter only keeps up for a handover
    return RadarEstimate(r.object_id, t_meas, pred + p.radar_alpha * res, accel)


def v2v_fresh(w: V2VObject, r: RadarObject, p: FusionParams) -> bool:
    """V2V usable for this role: valid, young enough, and of the radar's object if it sees one."""
    if not (w.valid and w.object_id != 0 and w.age_s <= p.v2v_max_age_s
            and math.isfinite(w.age_s)):
        return False  # OBJECT_ID 0: the OBU says nobody in this role sends V2V
    return not r.present or not r.valid or w.object_id == r.object_id


def radar_looks(role: Role, gap_m: float, p: FusionParams) -> bool:
    """The radar covers this gap in this role: the own lane from the bumper on, the adjacent
    lane beyond the blind zone beside the host, up to the radar's view (front or rear)."""
    view = p.radar_rear_view_m if role in REAR else p.radar_front_view_m
    if role in (Role.LO, Role.RO):  # straight ahead / behind: no blind zone
        return gap_m <= view
    return p.blind_zone_m < gap_m <= view


def _speed(speed_mps: float, p: FusionParams) -> float:
    """An object speed as a track may carry it: within [0, ``fusion.speed_max_mps``]."""
    return min(max(speed_mps, 0.0), p.speed_max_mps)


def fuse_role(prev: RoleMemory | None, r: RadarObject, w: V2VObject, v_host: float,
              a_host: float, now_s: float, role: Role, p: FusionParams
              ) -> tuple[ObjectTrack, RoleMemory]:
    """(the fused track, the memory to keep) of one role this cycle."""
    prev = prev or RoleMemory()
    fresh = v2v_fresh(w, r, p)
    if r.valid and r.present:
        a_v2v = w.accel_mps2 if fresh else None
        est = _radar_filter(prev.radar, r, v_host, now_s, a_v2v, p)
        if fresh:
            speed = _speed(w.speed_mps + w.accel_mps2 * w.age_s, p)
            return ObjectTrack(True, True, r.age_s, r.gap_m, r.rel_speed_mps, speed,
                               w.accel_mps2, r.lane, r.object_id, Source.RADAR | Source.V2V,
                               w.age_s), RoleMemory(est)
        speed = _speed(v_host + r.rel_speed_mps, p)
        return ObjectTrack(True, True, r.age_s, r.gap_m, r.rel_speed_mps, speed,
                           est.accel_mps2, r.lane, r.object_id, Source.RADAR,
                           math.inf), RoleMemory(est)
    if not r.valid:
        return (ObjectTrack(present=r.present, valid=False, age_s=r.age_s),
                RoleMemory(blind_id=prev.blind_id))
    if not fresh:
        if prev.blind_id and not (w.valid and w.object_id == 0):  # not "nobody", silence
            return (ObjectTrack(present=True, valid=False, age_s=w.age_s,
                                object_id=prev.blind_id, source=Source.NONE,
                                v2v_age_s=w.age_s), prev)
        return ObjectTrack(present=False, valid=True, age_s=r.age_s), RoleMemory()
    age = w.age_s
    if w.gap_m >= p.gap_max_m:  # V2V_xx_GAP saturated: the car is that far or farther
        return ObjectTrack(present=False, valid=True, age_s=age), RoleMemory()
    speed = _speed(w.speed_mps + w.accel_mps2 * age, p)
    mean_rel = (w.speed_mps + 0.5 * w.accel_mps2 * age) - (v_host - 0.5 * a_host * age)
    sign = -1.0 if role in REAR else 1.0  # a leader's gap grows, a rear one's shrinks, by rel
    gap = min(max(w.gap_m + sign * mean_rel * age - p.v2v_only_margin_m, 0.0), p.gap_max_m)
    if radar_looks(role, gap, p):  # the radar sees nothing where V2V claims a car: a forgery
        return (ObjectTrack(present=True, valid=False, age_s=age, object_id=w.object_id,
                            source=Source.NONE, v2v_age_s=age), RoleMemory())
    # the lane is not measured without radar (informational only: the role says the lane)
    blind = w.object_id if gap <= p.blind_zone_m else 0
    return (ObjectTrack(True, True, age, gap, speed - v_host, speed, w.accel_mps2, Lane.OWN,
                        w.object_id, Source.V2V, age), RoleMemory(blind_id=blind))


def cooperative(*leaders: ObjectTrack) -> bool:
    """Every usable leader's speed and acceleration are from fresh V2V (LCACC may blend them)."""
    return all(t.source & Source.V2V for t in leaders if t.usable)


def source_mask(tracks: tuple[ObjectTrack, ...]) -> int:
    """ECU_DIAG SOURCES: 2 bits per role in Role order (bit 2r radar, 2r+1 V2V), usable only."""
    return sum((int(t.source) & 3) << (2 * i) for i, t in enumerate(tracks) if t.usable)


@dataclass
class V2VLossMeter:
    """Fraction of expected V2V messages that did not arrive over a sliding window.

    Expected: one per ``period_s`` for every role with a usable track in the cycle (a vehicle is
    there to hear from); received: accepted V2V_xx frames of those roles. Shell-side bookkeeping
    of frame arrivals, pure in that time enters as a value."""

    period_s: float = 0.1
    window_s: float = 2.0
    _cycles: deque[tuple[float, float, int]] = field(default_factory=deque)  # t, expected, got

    def update(self, now_s: float, dt_s: float, roles_present: int, received: int) -> float:
        """Add one cycle (``dt_s`` long) and return the loss fraction over the window."""
        self._cycles.append((now_s, roles_present * dt_s / self.period_s, received))
        while self._cycles and self._cycles[0][0] <= now_s - self.window_s:
            self._cycles.popleft()
        expected = sum(c[1] for c in self._cycles)
        got = sum(c[2] for c in self._cycles)
        return min(max(1.0 - got / expected, 0.0), 1.0) if expected >= 1.0 else 0.0
