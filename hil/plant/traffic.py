"""Surrounding traffic: scripted vehicles with IDM car-following, including on the host.

Each vehicle's free-road behaviour follows its script exactly (a reference speed ramped at the
event's acceleration, or a fixed deceleration during a brake event); the IDM interaction term
(Treiber's ``-a (s*/s)^2``) is added on the nearest body ahead that overlaps any lane the vehicle
occupies, the host included. So scripted speeds act as IDM desired speeds, a scripted brake is
exact for a free leader, and no vehicle drives through what is ahead of it (rear vehicles brake
for the host, up to ``max_decel_mps2``). A vehicle with ``reacts_to_host = False`` ignores the
host (not the other traffic); a ``scripted`` one ignores everyone and drives its script: the
paper's rear vehicles, which keep their speeds whatever happens ahead (``lcacc compare``'s
paper traffic, :func:`hil.scenario.schema.with_rear_traffic`). It may hit what is ahead of it:
the plant reports that as a collision, never drives it through.

A scripted lane change is *gap-aware*: it starts at its time only if the destination lane has
room (:meth:`Traffic.has_room`: no body there alongside, the one ahead at least
``GAP_ACCEPT_MIN_M`` ahead, the one behind at least that far behind and not reaching the
vehicle within ``GAP_ACCEPT_TTC_S``), otherwise it waits for room, as a driver looking over
the shoulder does: a cutter no longer steers into the side of a host that is overtaking it.
``scripted`` vehicles keep their script exactly; one that ignores the host ignores it here too.

Positions ``x_m`` are vehicle centres along the road; gaps are bumper to bumper.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from hil.plant.lateral import LateralMotion, lane_centre, lane_of
from lcacc_ecu.core.types import Role

GAP_ACCEPT_MIN_M = 2.0  # a lane change needs this much bumper-to-bumper room ahead and behind
GAP_ACCEPT_TTC_S = 2.0  # ... and the follower there must not reach it sooner than this


@dataclass(frozen=True)
class IdmParams:
    """Car-following parameters of one vehicle (Treiber et al. 2000 typical highway values)."""

    time_gap_s: float = 1.5
    min_gap_m: float = 2.0
    accel_mps2: float = 1.5
    comfort_decel_mps2: float = 2.0
    max_decel_mps2: float = 9.0  # tyre limit on dry asphalt: IDM's demand is clipped here
    speed_gain_s: float = 2.0  # time constant pulling the speed back onto the script


@dataclass(frozen=True)
class SpeedEvent:
    """From ``at_s`` the reference speed ramps to ``speed_mps`` at ``accel_mps2`` (> 0)."""

    at_s: float
    speed_mps: float
    accel_mps2: float


@dataclass(frozen=True)
class BrakeEvent:
    """Brake at ``decel_mps2`` (> 0) for ``duration_s``, then hold the speed reached."""

    at_s: float
    decel_mps2: float
    duration_s: float


@dataclass(frozen=True)
class LaneChangeEvent:
    """Move to lane ``to_lane`` along a quintic lateral path lasting ``duration_s``."""

    at_s: float
    to_lane: int
    duration_s: float


Event = SpeedEvent | BrakeEvent | LaneChangeEvent


@dataclass(frozen=True)
class VehicleSpec:
    """Initial state and script of one surrounding vehicle."""

    name: str
    lane: int
    x_m: float
    speed_mps: float
    length_m: float = 4.5
    width_m: float = 1.8
    events: tuple[Event, ...] = ()
    idm: IdmParams = field(default_factory=IdmParams)
    reacts_to_host: bool = True  # False: the host is not among the bodies it follows
    v2v: bool = True  # broadcasts V2V messages (False: seen by radar only)
    #: True: its script alone, whoever is ahead (no IDM term at all): the paper's Ro and Rd in
    #: ``lcacc compare`` ("the speed of Ro changes to 70 km/h" and nothing else). Following
    #: the other traffic instead, a Ro that ignored H IDM-followed Lo through H.
    scripted: bool = False


@dataclass(frozen=True)
class Body:
    """A vehicle's footprint and speed, as other vehicles see it."""

    x_m: float
    v_mps: float
    length_m: float
    y_m: float
    width_m: float


def gap_between(ahead: Body, behind: Body) -> float:
    """Bumper-to-bumper distance from ``behind``'s front to ``ahead``'s rear (< 0: overlap)."""
    return ahead.x_m - behind.x_m - (ahead.length_m + behind.length_m) / 2.0


def lane_span(y_m: float, width_m: float, lane_width_m: float, n_lanes: int) -> tuple[int, int]:
    """(lowest, highest) lane whose strip the body (centre ``y_m``, ``width_m`` wide) overlaps:
    the lanes form one contiguous range, so two bodies share a lane exactly when their spans
    overlap (cheaper than sets)."""
    half = width_m / 2.0
    return (lane_of(y_m - half, lane_width_m, n_lanes),
            lane_of(y_m + half, lane_width_m, n_lanes))


def overlaps(a: Body, b: Body) -> bool:
    """True when two bodies touch (lateral and longitudinal overlap): a collision."""
    lateral = abs(a.y_m - b.y_m) < (a.width_m + b.width_m) / 2.0
    longitudinal = abs(a.x_m - b.x_m) < (a.length_m + b.length_m) / 2.0
    return lateral and longitudinal


def idm_interaction(v: float, gap_m: float, v_ahead: float, idm: IdmParams) -> float:
    """IDM braking term ``-a (s*/s)^2`` for a body ``gap_m`` ahead moving at ``v_ahead``."""
    s_star = idm.min_gap_m + max(
        0.0, v * idm.time_gap_s + v * (v - v_ahead) / (2.0 * math.sqrt(
            idm.accel_mps2 * idm.comfort_decel_mps2))
    )
    return -idm.accel_mps2 * (s_star / max(gap_m, 1e-3)) ** 2


class TrafficVehicle:
    """Mutable state of one surrounding vehicle and its script."""

    def __init__(self, spec: VehicleSpec, lane_width_m: float) -> None:
        self.spec = spec
        self.x_m = spec.x_m
        self.v_mps = spec.speed_mps
        self.a_mps2 = 0.0
        self.lateral = LateralMotion(lane_centre(spec.lane, lane_width_m))
        self._lane_width_m = lane_width_m
        self._v_ref = spec.speed_mps
        self._v_target = spec.speed_mps
        self._ramp = 0.0  # |rate| of the active speed ramp
        self._brake: tuple[float, float] | None = None  # (decel, end time)
        self._pending = sorted(spec.events, key=lambda e: e.at_s)
        self._waiting: LaneChangeEvent | None = None  # a lane change due, waiting for room

    @property
    def name(self) -> str:
        return self.spec.name

    def y_m(self, t_s: float) -> float:
        return self.lateral.state(t_s).y_m

    def body(self, t_s: float) -> Body:
        return Body(self.x_m, self.v_mps, self.spec.length_m, self.y_m(t_s), self.spec.width_m)

    def fire_events(self, t_s: float, room: Callable[[int], bool] = lambda lane: True) -> None:
        """Start every scripted event whose time has come; a lane change only once
        ``room(to_lane)`` says the destination lane has room (it waits until then)."""
        while self._pending and self._pending[0].at_s <= t_s + 1e-9:
            ev = self._pending.pop(0)
            if isinstance(ev, SpeedEvent):
                self._brake = None
                self._v_ref = self.v_mps
                self._v_target, self._ramp = ev.speed_mps, ev.accel_mps2
            elif isinstance(ev, BrakeEvent):
                self._brake = (ev.decel_mps2, ev.at_s + ev.duration_s)
            else:
                self._waiting = ev
        if self._waiting is not None and room(self._waiting.to_lane):
            ev, self._waiting = self._waiting, None
            self.lateral.steer_to(lane_centre(ev.to_lane, self._lane_width_m), t_s,
                                  ev.duration_s)

    def free_accel(self, t_s: float, dt_s: float) -> float:
        """Script's acceleration demand for this substep; advances the reference speed."""
        idm = self.spec.idm
        if self._brake is not None:
            decel, end = self._brake
            if t_s < end - 1e-9:
                self._v_ref = self._v_target = self.v_mps
                return -decel
            self._brake = None
            self._v_ref = self._v_target = self.v_mps  # then constant speed
            self._ramp = 0.0
        rate = 0.0
        if self._v_ref != self._v_target:
            step = self._ramp * dt_s
            diff = self._v_target - self._v_ref
            rate = math.copysign(self._ramp, diff) if abs(diff) > step else diff / dt_s
            self._v_ref += rate * dt_s
        demand = rate + (self._v_ref - self.v_mps) / idm.speed_gain_s
        return min(max(demand, -idm.max_decel_mps2), max(idm.accel_mps2, self._ramp))


class Traffic:
    """All surrounding vehicles on a road of ``n_lanes`` lanes, advanced in lock-step."""

    def __init__(self, specs: Sequence[VehicleSpec], lane_width_m: float, n_lanes: int) -> None:
        self.lane_width_m = lane_width_m
        self.n_lanes = n_lanes
        self.vehicles = [TrafficVehicle(s, lane_width_m) for s in specs]

    def by_name(self, name: str) -> TrafficVehicle:
        return next(v for v in self.vehicles if v.name == name)

    def lane(self, vehicle: TrafficVehicle, t_s: float) -> int:
        """Lane the vehicle's centre is in."""
        return lane_of(vehicle.y_m(t_s), self.lane_width_m, self.n_lanes)

    def _span(self, b: Body) -> tuple[int, int]:
        return lane_span(b.y_m, b.width_m, self.lane_width_m, self.n_lanes)

    @staticmethod
    def _leader_term(me: int, bodies: Sequence[Body], spans: Sequence[tuple[int, int]],
                     host: Body | None, host_span: tuple[int, int], idm: IdmParams) -> float:
        """IDM interaction of ``bodies[me]`` with the nearest body ahead sharing a lane (0 when
        none): the other bodies in order, then ``host`` (None: ignored); ``spans`` and
        ``host_span`` are the bodies' :func:`lane_span`, computed once per substep."""
        mine = bodies[me]
        lo, hi = spans[me]
        x = mine.x_m
        best: Body | None = None
        for j, o in enumerate(bodies):
            if j == me or o.x_m <= x:
                continue
            o_lo, o_hi = spans[j]
            if o_lo > hi or lo > o_hi:  # no lane in common
                continue
            if best is None or o.x_m < best.x_m:
                best = o
        if host is not None and not (host.x_m <= x or host_span[0] > hi or lo > host_span[1]) \
                and (best is None or host.x_m < best.x_m):
            best = host
        if best is None:
            return 0.0
        return idm_interaction(mine.v_mps, gap_between(best, mine), best.v_mps, idm)

    def has_room(self, me: TrafficVehicle, lane: int, t_s: float,
                 host: Body | None = None) -> bool:
        """Room for ``me`` in ``lane`` (module docstring): every other body with a part in
        that lane, the host included unless ``me`` ignores it, is clear ahead or behind."""
        mine = me.body(t_s)
        others = [v.body(t_s) for v in self.vehicles if v is not me]
        if host is not None and me.spec.reacts_to_host:
            others.append(host)
        for o in others:
            o_lo, o_hi = self._span(o)
            if not o_lo <= lane <= o_hi:
                continue
            if o.x_m >= mine.x_m:
                if gap_between(o, mine) < GAP_ACCEPT_MIN_M:
                    return False
                continue
            gap = gap_between(mine, o)
            closing = o.v_mps - mine.v_mps
            if gap < GAP_ACCEPT_MIN_M or (closing > 0.0 and gap < closing * GAP_ACCEPT_TTC_S):
                return False
        return True

    def advance(self, t_s: float, dt_s: float, host: Body | None = None) -> None:
        """Advance every vehicle from ``t_s`` by ``dt_s`` (synchronous update, ballistic)."""
        for v in self.vehicles:
            if v.spec.scripted:
                v.fire_events(t_s)
            else:
                v.fire_events(t_s, functools.partial(self.has_room, v, t_s=t_s, host=host))
        bodies = [v.body(t_s) for v in self.vehicles]
        spans = [self._span(b) for b in bodies]  # once per body, not once per pair
        host_span = self._span(host) if host is not None else (0, 0)
        accels = []
        for i, v in enumerate(self.vehicles):
            a = v.free_accel(t_s, dt_s)
            if not v.spec.scripted:
                a += self._leader_term(i, bodies, spans,
                                       host if v.spec.reacts_to_host else None, host_span,
                                       v.spec.idm)
            accels.append(max(a, -v.spec.idm.max_decel_mps2))
        for v, a in zip(self.vehicles, accels, strict=True):
            _integrate(v, a, dt_s)


def _integrate(v: TrafficVehicle, a: float, dt_s: float) -> None:
    """Ballistic step that stops at standstill instead of reversing."""
    v_new = v.v_mps + a * dt_s
    if v_new < 0.0:  # only possible with a < 0: stops within this step
        v.x_m += v.v_mps**2 / (2.0 * -a)
        v.a_mps2 = -v.v_mps / dt_s
        v.v_mps = 0.0
        return
    v.x_m += v.v_mps * dt_s + 0.5 * a * dt_s**2
    v.v_mps = v_new
    v.a_mps2 = a


def assign_roles(
    traffic: Traffic, t_s: float, host: Body, origin_lane: int, dest_lane: int | None
) -> dict[Role, TrafficVehicle | None]:
    """Nearest vehicle ahead/behind the host in the origin (Lo/Ro) and destination (Ld/Rd) lane.

    A vehicle belongs to the lane its centre is in; ahead/behind compares centres.
    """
    roles: dict[Role, TrafficVehicle | None] = dict.fromkeys(Role)
    slots = [(origin_lane, Role.LO, Role.RO)]
    if dest_lane is not None:
        slots.append((dest_lane, Role.LD, Role.RD))
    lanes = [(v, traffic.lane(v, t_s)) for v in traffic.vehicles]  # once per vehicle
    for lane, lead_role, rear_role in slots:
        ahead = [v for v, v_lane in lanes if v_lane == lane and v.x_m > host.x_m]
        behind = [v for v, v_lane in lanes if v_lane == lane and v.x_m <= host.x_m]
        roles[lead_role] = min(ahead, key=lambda v: v.x_m, default=None)
        roles[rear_role] = max(behind, key=lambda v: v.x_m, default=None)
    return roles


def role_gap(vehicle: TrafficVehicle, t_s: float, host: Body) -> float:
    """Bumper-to-bumper gap between the host and a role vehicle, >= 0 (ahead or behind)."""
    other = vehicle.body(t_s)
    gap = gap_between(other, host) if other.x_m > host.x_m else gap_between(host, other)
    return max(gap, 0.0)
