"""One controller cycle: Inputs -> lane progress -> warning -> modes -> weights -> MPC -> inverse.

Pure apart from its memory: the controller's own is one frozen :class:`ControllerMemory` value
(mode state, the last a_x_des, the lag model and inner loop, the last good speed and gear, the
takeover request, the inverse model's actuator in charge, the track and host-speed estimates),
replaced as a whole each cycle and readable/settable as ``Controller.memory``. The MPCs keep
theirs inside themselves: the QP backends' warm starts and each MPC's last plan (its fallback),
both reset when the system disengages (OFF, FAULT) and by ``reset()``. Time enters only as
``Inputs.t_s``; the solver time is measured by an injected ``timer`` (none: 0.0). Same sequence
of inputs -> bit-identical outputs, except ``solver_time_us``.

What each mode commands:

- OFF: zero throttle and brake; a_x_des is reported as 0 and the jerk-limit memory follows the
  measured acceleration, so engaging is bumpless.
- FAULT: zero throttle; a_x_des ramps from its last value to ``modes.fault_decel_mps2`` within
  the jerk limit and is realised by the brake alone (held at standstill). Leaving FAULT
  (automatic recovery, see modes.py) starts the lag model from the measured acceleration and
  the jerk limit from the ramp's last command, so a_x_des stays continuous.
- Hold (engaged, host/driver inputs transiently lost, ``ModeState.holding``): zero throttle;
  a_x_des ramps within the jerk limit to min(last a_x_des, 0): braking is kept, acceleration
  ends (the car coasts). Realised by the brake alone from the last good speed and gear.
- Lo lost: CC, the MPC's set speed capped at ``ModeState.cap_mps`` (the speed when Lo was
  lost, lowered to the coasted Lo's speed). Until Lo is seen again its last estimate is
  predicted on (tracks.py): for ``tracks.coast_s`` still braking if it was, then as a leader
  braking to a stop, with a takeover request. It constrains the MPC and the takeover
  kinematics as a present Lo does in CC, so a leader lost while braking, or stopping unseen,
  is not driven into.
- Every cycle first smooths the object tracks and the host speed (tracks.py) and derives the
  time gap the ECU targets (the driver's, clamped and rounded; eq. 11's leader THW floors are
  ordered below it, one MPC pair per gap).
- CC / ACC / LCACC: the MPC, inside this cycle's authority (envelope.py: ISO 15622 at the
  current speed, whatever the takeover request). Braking beyond it is the emergency-brake
  function's (aeb.py): while it brakes the command is at least its demand, which follows the
  in-path leaders' required deceleration. While following, a plan that follows and
  one that cruises at the set speed are both solved and the smaller first input wins (ACC
  arbitration, :func:`arbitrate`: first inputs within ``solver.plan_tie_mps2`` of each other
  are a tie that the horizon, then the plan applied last cycle decides, so rounding never
  picks the plan). ACC
  follows Lo only (weights 1/0, Lo's safety constraint). CC
  follows nobody (weights 0/0: the MPC tracks the set speed) but a present Lo still constrains.
  During a manoeuvre (LCACC, or CC inside a manoeuvre) Ld, Ro and Rd are passed too, so their
  safety constraints apply; outside a manoeuvre they are not (rear vehicles constrain only in
  LCACC). Once H's centre is across the line Lo leaves the request and the weight system gives
  its weight to Ld (weights.neglect_lo); Ro stays until the change is complete. A leader beyond
  the ACC work range gets weight 0. ``Outputs.plan``/``weights_eff``: the plan the arbitration
  applied and its tracking weights (ECU_WEIGHTS). With ``controller = "acc"`` (the
  section-8 baseline) the weights are 0/1 around the line and the safety index is off.
- The MPC's host acceleration a_h is the state of the lag model a_x = K_g/(T_g s + 1) a_x_des
  driven by the applied a_x_des (exact ZOH per cycle), started from the measured acceleration
  when the system engages. Feeding back the *measured* acceleration instead, with the one-cycle
  transport delay of the bus and the real powertrain's shifts, made the MPC limit-cycle at the
  jerk limit in the HIL runs (a_des swinging +-0.4 m/s^2 at ~3 Hz); speed and gaps are still
  measured every cycle, so model errors are corrected through them.
- Gas pedal pressed (driver override, any mode): the brake request is forced to 0; the throttle
  request stays (the engine controller applies the larger of pedal and request).
"""

from __future__ import annotations

import dataclasses
import math
import operator
from dataclasses import dataclass, field
from typing import NamedTuple

from lcacc_ecu.core import lane
from lcacc_ecu.core.aeb import Aeb, next_aeb, time_to_collision
from lcacc_ecu.core.envelope import Takeover, command_limits, next_takeover, required_decel
from lcacc_ecu.core.fusion import cooperative
from lcacc_ecu.core.inverse import InverseModel
from lcacc_ecu.core.modes import ModeConditions, ModeState, degraded_flags, next_state
from lcacc_ecu.core.mpc import (
    Mpc,
    MpcRequest,
    MpcResult,
    Timer,
    VehiclePrediction,
    desired_gap,
    tracking_weights,
)
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.qpmaps import build_all_patterns
from lcacc_ecu.core.tracks import TrackEstimate, smooth_speed, smooth_track, unseen
from lcacc_ecu.core.types import Inputs, Mode, ObjectTrack, Outputs, Plan
from lcacc_ecu.core.warning import LaneChangeAssessment, assess_lane_change
from lcacc_ecu.core.weights import (
    FollowingWeights,
    acc_baseline_weights,
    fuzzy_inputs,
    neglect_lo,
)

#: How far below the ACC's lowest a_x_des last cycle's command must be to count as left there by
#: the emergency function (and so return at its jerk): far above the last bits in which the
#: MPC's output differs per CPU (BLAS), below any real excursion (one jerk step is ~0.1
#: m/s^2). The MPC drives the command onto the bound itself; a bare comparison then picked the
#: release jerk by rounding (signal_while_closing: the release a cycle apart, 125 kPa).
BEYOND_AUTHORITY_MPS2 = 1e-6


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _fresh(valid: bool, age_s: float, p: Params) -> bool:
    return valid and age_s <= p.modes.max_input_age_s


def prediction(track: ObjectTrack) -> VehiclePrediction | None:
    """ObjectTrack -> MPC vehicle (None when not usable)."""
    if not track.usable:
        return None
    return VehiclePrediction(gap_m=track.gap_m, speed_mps=track.speed_mps,
                             accel_mps2=track.accel_mps2)


def in_range(track: ObjectTrack, p: Params, v_h: float, tau_s: float, followed_in: Mode) -> bool:
    """Measured (valid, present) and within the ACC work range: a leader the ACC may follow.
    A coasted track (tracks.py) only constrains. ``followed_in``: the mode that followed this
    leader last cycle (CC, OFF, FAULT: none). With ``modes.work_range = "state"`` the paper's
    range of the LCACC process is one in the state the MPC tracks: a leader more than
    ``tracking.dd_max / S_DE`` beyond the held gap and pulling away leaves enough space to
    cruise - let go when followed in LCACC last cycle only if faster than H by more than
    ``modes.work_range_hysteresis_mps``, not taken up (from CC) while faster at all. A leader
    the ACC follows is kept within ``acc_range_m`` whatever its state: the paper's ACC keeps an
    accelerating leader's errors within the desired range rather than let it go."""
    m = p.modes
    if not (track.present and track.valid and track.gap_m <= m.acc_range_m):
        return False
    if m.work_range == "distance" or followed_in == Mode.ACC:
        return True
    t = p.tracking
    far = track.gap_m - hold_gap(tau_s, v_h, p) > t.dd_max / t.S_DE
    hysteresis = m.work_range_hysteresis_mps if followed_in == Mode.LCACC else 0.0
    return not (far and track.speed_mps - v_h > hysteresis)


def effective_time_gap(driver_gap_s: float, p: Params) -> float:
    """The time gap the ECU targets: the driver's selection clamped to the supported range
    (``following.tau_min_s..tau_max_s``) and rounded to ``tau_step_s``; the default when the
    selection is unusable. ECU_STATUS_TIME_GAP reports it, so a clamp is visible."""
    f = p.following
    if not (math.isfinite(driver_gap_s) and driver_gap_s > 0.0):
        return f.tau
    g = min(max(driver_gap_s, f.tau_min_s), f.tau_max_s)
    return min(max(round(round(g / f.tau_step_s) * f.tau_step_s, 6), f.tau_min_s), f.tau_max_s)


def hold_gap(tau_s: float, speed_mps: float, p: Params) -> float:
    """The gap the ECU holds behind a leader at ``speed_mps`` (the MPC's d_des, mpc.py)."""
    return desired_gap(tau_s, speed_mps, p.following)


def leader_floor_params(p: Params, tau_s: float) -> Params:
    """``p`` with the leaders' eq. 11 THW floors ordered below the tracking target:
    min(Table II, ``safety.leader_thw_fraction`` x tau)."""
    sf = p.safety
    floor = sf.leader_thw_fraction * tau_s
    return p.replace(safety=dataclasses.replace(sf, thw_lo=min(sf.thw_lo, floor),
                                                thw_ld=min(sf.thw_ld, floor)))


def warm_up_request(tau_s: float, params: Params) -> MpcRequest:
    """A steady following request at 90 km/h, the leader at the time gap: what warms an MPC
    for the weights of the cycles that follow (:meth:`Controller.prepare_for_real_time`)."""
    v = 25.0
    lo = VehiclePrediction(max(tau_s * v, params.following.d_safe), v, 0.0)
    return MpcRequest(v_h=v, a_h=0.0, u_prev=0.0, v_set=v + 5.0, time_gap_s=tau_s, lo=lo,
                      ld=None, ro=None, rd=None, lambda_lo=1.0, lambda_ld=0.0,
                      safety=params.controller == "lcacc")


def without_weights(req: MpcRequest) -> MpcRequest:
    """``req`` following nobody (the cruising plan's request). The constructor, because
    ``dataclasses.replace`` costs ~7 us a call; a test pins it to the replace result."""
    return MpcRequest(req.v_h, req.a_h, req.u_prev, req.v_set, req.time_gap_s, req.lo, req.ld,
                      req.ro, req.rd, 0.0, 0.0, req.safety, req.tracking_limits, req.a_bounds,
                      req.jerk_mps3, req.gentle_recovery)


def arbitrate(following: tuple[float, ...], cruising: tuple[float, ...], previous: Plan,
              tie_mps2: float, weights: list[float] | None = None,
              hysteresis_mps2: float = 0.0) -> Plan:
    """Which plan the ACC arbitration applies, from the two plans' inputs over the horizon:
    the one whose first input asks for less acceleration (a production ACC's min(a_cc,
    a_follow)) by more than ``tie_mps2``. Closer than that the first inputs are a tie - both
    plans on the same jerk ramp or bound, apart by solver and BLAS rounding only (1e-13 m/s^2
    one way on one CPU's kernels, the other way on another's) - and the plan that asks for
    less over the whole horizon (its mean input, by more than ``tie_mps2``) governs. Two plans
    alike over the horizon (both braking at the jerk limit for a close leader's safety bound)
    keep the plan applied last cycle; from no plan (engaging) the following plan governs, as
    the leader's bound is what shapes both. Leaving the plan applied last cycle takes
    ``hysteresis_mps2`` (``modes.plan_hysteresis_mps2``) instead of the tie: two plans whose
    first inputs cross back and forth do not swap every few cycles. ``weights``: each
    input's share of the horizon's time (None: equal steps)."""
    if weights is None:
        means = (sum(following) / len(following), sum(cruising) / len(cruising))
    else:  # a horizon of unequal steps: the mean over time (the same products, in order)
        if not len(weights) == len(following) == len(cruising):
            raise ValueError("a weight for each input of both plans")
        means = (sum(map(operator.mul, weights, following)),
                 sum(map(operator.mul, weights, cruising)))
    # leaving the plan applied last cycle takes the hysteresis on top of the tie
    leave = max(tie_mps2, hysteresis_mps2)
    to_cruise = leave if previous == Plan.FOLLOWING else tie_mps2
    to_follow = leave if previous == Plan.CRUISING else tie_mps2
    for f, c in ((following[0], cruising[0]), means):
        if c < f - to_cruise:
            return Plan.CRUISING
        if f < c - to_follow:
            return Plan.FOLLOWING
    return previous if previous in (Plan.FOLLOWING, Plan.CRUISING) else Plan.FOLLOWING


class StopNeed(NamedTuple):
    """The deceleration that stops at ``following.d_safe`` behind the in-path leaders, and
    whether one of them stands (slower than ``envelope.stopped_leader_mps``)."""

    decel_mps2: float = 0.0
    leader_standing: bool = False


def rd_closing_inside(rd: ObjectTrack, v_h: float, p: Params) -> bool:
    """Rd usable, faster than H and inside its eq. 11 safe distance to H."""
    if not rd.usable or rd.speed_mps <= v_h:
        return False
    sf = p.safety
    return rd.gap_m < max(sf.thw_rd * rd.speed_mps, sf.ttc_rd * (rd.speed_mps - v_h))


def mode_conditions(
    inputs: Inputs, assessment: LaneChangeAssessment, p: Params, tau_s: float, previous: Mode
) -> ModeConditions:
    """The facts of this cycle the mode logic needs (validity, intent, leaders, safety).
    ``tau_s``: the effective time gap; ``previous``: last cycle's mode (the work range's
    hysteresis, :func:`in_range`)."""
    h, d, c = inputs.host, inputs.driver, inputs.camera
    v_h = h.speed_mps if _finite(h.speed_mps) else 0.0
    ld_followed = previous if previous == Mode.LCACC else Mode.CC
    tracks = (inputs.lo, inputs.ld, inputs.ro, inputs.rd)
    return ModeConditions(
        host_ok=_fresh(h.valid, h.age_s, p) and _finite(h.speed_mps, h.accel_mps2),
        driver_ok=_fresh(d.valid, d.age_s, p),
        camera_ok=_fresh(c.valid, c.age_s, p) and _finite(c.lat_offset_m, c.lane_width_m)
        and c.lane_width_m > 0.0,
        activated=d.acc_main and math.isfinite(d.set_speed_mps) and d.set_speed_mps > 0.0,
        brake_pedal=d.brake_pedal,
        speed_mps=h.speed_mps,
        turn_signal=d.turn_signal,
        lane_index=c.lane_index,
        lat_offset_m=c.lat_offset_m,
        lo_in_range=in_range(inputs.lo, p, v_h, tau_s, previous),
        ld_in_range=in_range(inputs.ld, p, v_h, tau_s, ld_followed),
        lo_invalid=not inputs.lo.valid,
        ld_invalid=not inputs.ld.valid,
        lc_safe=assessment.safe and all(t.valid for t in tracks),
        rear_lost=not (inputs.ro.valid and inputs.rd.valid),
        lo_coast_mps=inputs.lo.speed_mps if inputs.lo.coasted else math.inf,
    )


@dataclass(frozen=True, slots=True)
class ControllerMemory:
    """Everything the controller carries from one cycle to the next (its MPCs' warm starts
    and last plans aside: they live in the MPCs). Replaced as a whole each cycle; test
    equipment sets it with ``ctrl.memory = dataclasses.replace(ctrl.memory, ...)``."""

    state: ModeState = field(default_factory=ModeState)
    u_prev: float = 0.0  # a_x_des applied last cycle (the jerk limit's reference)
    a_model: float = 0.0  # state of the lag model a_x = K_g/(T_g s + 1) a_x_des
    a_corr: float = 0.0  # inner acceleration loop: integral of (model - measured)
    last_speed: float = 0.0  # last good host speed and gear (the brake ramps use them)
    last_gear: int = 0
    takeover: Takeover = field(default_factory=Takeover)  # the takeover request (envelope.py)
    aeb: Aeb = field(default_factory=Aeb)  # the emergency-brake function (aeb.py)
    kinematic_floor: bool = False  # the command follows the required deceleration (see step)
    actuator: str | None = None  # the inverse model's actuator in charge (inverse.py)
    tracks: tuple[TrackEstimate | None, ...] = (None,) * 4  # lo, ld, ro, rd (tracks.py)
    v_est: float | None = None  # smoothed host speed (for the MPC)
    plan: Plan = Plan.NONE  # the plan the ACC arbitration applied last cycle (its tie rule)


class Controller:
    """The LCACC ECU's algorithm: ``step`` once per cycle (T = params.timing.T).

    ``timer``: a nanosecond counter (``time.perf_counter_ns``) the MPCs measure their solver
    time with (``Outputs.solver_time_us``); without one that is 0.0."""

    def __init__(self, params: Params, *, timer: Timer | None = None) -> None:
        self.params = params
        self._timer = timer
        self._mpcs: dict[float, tuple[Mpc, Mpc]] = {}  # time gap -> (following, cruising) MPC
        self.mpc_pair(effective_time_gap(params.following.tau, params))
        self._weights = FollowingWeights(params.fuzzy)
        self._inverse = InverseModel(params.vehicle)
        self._lag = 1.0 - math.exp(-params.timing.T / params.powertrain.T_g)  # ZOH of the lag
        self.reset()

    def reset(self, resume: bool = False) -> None:
        """Back to the freshly built state: OFF, no plan, no memory. ``resume``: the system was
        engaged and the ECU restarts it itself, so it re-engages at any speed (modes rule 2)."""
        self._memory = ControllerMemory(state=ModeState(resume=resume))
        self._reset_mpcs()

    def _reset_mpcs(self) -> None:
        for pair in self._mpcs.values():
            for mpc in pair:
                mpc.reset()

    @property
    def state(self) -> ModeState:
        return self._memory.state

    @property
    def memory(self) -> ControllerMemory:
        """The controller's memory after the last cycle."""
        return self._memory

    @memory.setter
    def memory(self, memory: ControllerMemory) -> None:
        """Continue from ``memory`` (test equipment: a state the bus could not produce)."""
        self._memory = memory

    def mpc_pair(self, tau_s: float) -> tuple[Mpc, Mpc]:
        """The MPCs for a time gap (built on first use, ~7 ms each): one that follows the
        leaders, one that cruises at the set speed under the same constraints and, with the
        arbitration on, copies the following one's weight-independent assembly. Public for
        test equipment (the benchmark records the QPs the following MPC solves)."""
        pair = self._mpcs.get(tau_s)
        if pair is None:
            p = leader_floor_params(self.params, tau_s)
            pair = self._mpcs[tau_s] = (Mpc(p, timer=self._timer), Mpc(p, timer=self._timer))
            if self.params.modes.plan_arbitration:  # the cruising plan shares the request's
                pair[1].share_from(pair[0])
        return pair

    def prepare_for_real_time(self) -> int:
        """Build and warm, before a real-time loop, everything a cycle can need, so nothing
        is built on first use inside it (issue 26): the MPC pair of every time gap the driver
        can select (``tau_min_s`` to ``tau_max_s`` by ``tau_step_s``; a first use cost ~50 ms,
        a 286 ms stall under --rt at start-up), every constraint pattern's gather indices, and
        in each MPC H and the solver's set-up for steady following and cruising (a time-gap
        change cost 1.1-1.4 ms more than a steady cycle without it). Returns how many pairs
        exist. Lock-step runs build lazily: their results do not depend on it."""
        f = self.params.following
        n = round((f.tau_max_s - f.tau_min_s) / f.tau_step_s)
        for k in range(n + 1):
            tau = effective_time_gap(f.tau_min_s + k * f.tau_step_s, self.params)
            follow, cruise = self.mpc_pair(tau)
            req = warm_up_request(tau, self.params)
            follow.warm_up([req])
            cruise.warm_up([without_weights(req), dataclasses.replace(req, lo=None,
                                                                       lambda_lo=0.0)])
        build_all_patterns(follow.P)  # every MPC has the same horizon: one set for all
        return len(self._mpcs)

    # --- the pieces ---------------------------------------------------------------------
    def _progress(self, s: ModeState, inputs: Inputs) -> float:
        if not s.manoeuvre:
            return 0.0
        c = inputs.camera
        return lane.progress(c.lat_offset_m, c.lane_width_m, c.lane_index, s.origin_lane,
                             s.direction)

    def _lambdas(self, s: ModeState, inputs: Inputs, progress: float, tau_s: float
                 ) -> tuple[float, float]:
        p = self.params
        v_h = inputs.host.speed_mps if _finite(inputs.host.speed_mps) else 0.0
        lo_ok = in_range(inputs.lo, p, v_h, tau_s, s.mode)
        ld_ok = in_range(inputs.ld, p, v_h, tau_s, s.mode if s.mode == Mode.LCACC else Mode.CC)
        if s.mode == Mode.ACC:
            lam = (1.0, 0.0)
        elif s.mode != Mode.LCACC:
            lam = (0.0, 0.0)
        elif p.controller == "acc" or not cooperative(inputs.lo, inputs.ld):
            lam = acc_baseline_weights(progress)  # radar alone: the ACC's switch (fusion.py)
        else:
            gap, rel = fuzzy_inputs(inputs.lo.gap_m if lo_ok else None,
                                    inputs.ld.gap_m if ld_ok else None)
            lam = self._weights.weights(progress, gap, rel)
            lam = (lam[0] if lo_ok else 0.0, lam[1] if ld_ok else 0.0)
            return neglect_lo(lam) if s.crossed and ld_ok else lam
        return (lam[0] if lo_ok else 0.0, lam[1] if ld_ok else 0.0)

    def _authority(self, s: ModeState, inputs: Inputs, origin: bool, progress: float,
                   takeover: Takeover, aeb: Aeb, u_prev: float
                   ) -> tuple[float, float, float, Takeover, Aeb, StopNeed]:
        """(lowest, highest a_x_des, jerk limit) of the ACC this cycle, the takeover request and
        the emergency-brake function updated from the in-path leaders' required deceleration
        (to keep ``envelope.min_gap_m``), and the deceleration that stops at the standstill
        distance ``following.d_safe`` (the ACC's, see :meth:`_kinematic_floor`). The ACC stays
        inside ISO 15622 at the current speed whatever the situation (braking bounded in front
        of a closing Rd mid-manoeuvre, unless a takeover request stands); braking beyond it is
        the emergency function's (aeb.py), and a command it left beyond the ACC's limit returns
        inside at its jerk (at the ACC's, the release over-braked for seconds). Ld is in the
        path from ``envelope.ld_in_path_progress`` of the lane change on, Lo while ``origin``."""
        p, v = self.params, inputs.host.speed_mps
        e = p.envelope
        if not e.iso_limits:  # the paper's bounds: comfort alone, nobody to hand over to
            return p.comfort.a_min, p.comfort.a_max, p.comfort.j_max, takeover, Aeb(), StopNeed()
        lim = command_limits(v, e)
        need, ttc, stop, standing = 0.0, math.inf, 0.0, False
        ld_in_path = s.manoeuvre and progress >= e.ld_in_path_progress
        for track, used in ((inputs.lo, origin), (inputs.ld, ld_in_path)):
            if used and track.usable:
                need = max(need, required_decel(track.gap_m, v, track.speed_mps,
                                                track.accel_mps2, e.min_gap_m))
                ttc = min(ttc, time_to_collision(track.gap_m, v, track.speed_mps))
                stop = max(stop, required_decel(track.gap_m, v, track.speed_mps,
                                                track.accel_mps2, p.following.d_safe))
                standing = standing or track.speed_mps < e.stopped_leader_mps
        need_stop = StopNeed(stop, standing)
        takeover = next_takeover(takeover, need, lim.decel_mps2, inputs.t_s, e)
        if not takeover.active and unseen(inputs.lo, p.tracks):  # driving on a prediction
            takeover = Takeover(True, inputs.t_s)
        aeb = next_aeb(aeb, need, lim.decel_mps2, takeover.active, ttc, e)
        a_lo = max(p.comfort.a_min, -lim.decel_mps2)
        a_hi = min(p.comfort.a_max, lim.accel_mps2)
        if e.rd_brake_bound and not takeover.active and s.manoeuvre \
                and rd_closing_inside(inputs.rd, v, p):
            a_lo = max(a_lo, -e.rd_brake_mps2)
        jerk = min(p.comfort.j_max, lim.jerk_mps3)
        if u_prev < -lim.decel_mps2 - BEYOND_AUTHORITY_MPS2 and not aeb.braking:
            jerk = e.hard_jerk_mps3
        return a_lo, a_hi, jerk, takeover, aeb, need_stop

    def request(self, s: ModeState, inputs: Inputs, progress: float) -> MpcRequest:
        """The MPC request for an engaged mode (pure given the controller's memory; changes
        nothing)."""
        m = self._memory
        tau = effective_time_gap(inputs.driver.time_gap_s, self.params)
        return self._request(s, inputs, progress, tau, m.v_est, m.a_model, m.u_prev,
                             m.takeover, m.aeb)[0]

    def _request(self, s: ModeState, inputs: Inputs, progress: float, tau_s: float,
                 v_est: float | None, a_h: float, u_prev: float, takeover: Takeover,
                 aeb: Aeb) -> tuple[MpcRequest, Takeover, Aeb, StopNeed]:
        """The MPC request for the effective time gap ``tau_s`` and the smoothed host speed
        ``v_est`` (None: the measured one), the updated takeover request and emergency-brake
        function, and the deceleration that stops at the standstill distance (see
        :meth:`_authority`)."""
        p, d = self.params, inputs.driver
        lam_lo, lam_ld = self._lambdas(s, inputs, progress, tau_s)
        v_set = min(d.set_speed_mps, p.modes.v_set_max_mps, s.cap_mps)
        m = s.manoeuvre
        # Once H's centre is across the line, Lo is beside H's path, not in it: it stops
        # constraining and the weight system neglects it (weights.neglect_lo). Ro constrains
        # for the whole manoeuvre: until the change is complete H can still return in front
        # of it (modes rule 7, aborted), the paper's reason for Ro's safety index.
        origin = not (m and s.crossed)
        a_lo, a_hi, jerk, takeover, aeb, need_stop = self._authority(
            s, inputs, origin, progress, takeover, aeb, u_prev)
        req = MpcRequest(
            v_h=v_est if v_est is not None else inputs.host.speed_mps,
            a_h=a_h,
            u_prev=u_prev,
            v_set=v_set,
            time_gap_s=tau_s,
            lo=prediction(inputs.lo) if origin else None,
            ld=prediction(inputs.ld) if m else None,
            ro=prediction(inputs.ro) if m else None,
            rd=prediction(inputs.rd) if m else None,
            lambda_lo=lam_lo,
            lambda_ld=lam_ld,
            safety=p.controller == "lcacc",
            a_bounds=(a_lo, a_hi),
            jerk_mps3=jerk,
            gentle_recovery=not takeover.active,
        )
        return req, takeover, aeb, need_stop

    def _solve(self, req: MpcRequest, previous: Plan) -> tuple[MpcResult, Plan]:
        """ACC arbitration: following the leaders or cruising at the set speed, whichever
        asks for less acceleration (:func:`arbitrate`; ``previous``: the plan applied last
        cycle). The cruising plan keeps every safety constraint; it governs while the leaders
        are far, so the set speed is a tracking target, not a bound the follower leans on
        (which chattered). Returns the applied plan and which one it is."""
        follow, cruise = self.mpc_pair(req.time_gap_s)
        if req.lambda_lo + req.lambda_ld <= 0.0:
            return cruise.solve(req), Plan.CRUISING
        if not self.params.modes.plan_arbitration:  # the paper's one dual-target MPC
            return follow.solve(req), Plan.FOLLOWING
        following = follow.solve(req)
        cruising = cruise.solve(without_weights(req))
        plan = arbitrate(following.plan, cruising.plan, previous,
                         self.params.solver.plan_tie_mps2, follow.mean_weights,
                         self.params.modes.plan_hysteresis_mps2)
        return (cruising, plan) if plan == Plan.CRUISING else (following, plan)

    def _brake_ramp(self, target: float, u_prev: float, speed_mps: float, gear: int
                    ) -> tuple[float, float, float]:
        """a_x_des one step from ``u_prev`` towards ``target`` within the jerk the ECU may
        command at the last good speed, throttle 0, brake alone."""
        p = self.params
        jerk = min(p.comfort.j_max, command_limits(speed_mps, p.envelope).jerk_mps3)
        du = jerk * p.timing.T
        a = u_prev + min(max(target - u_prev, -du), du)
        brake = self._inverse.brake_only(a, speed_mps, gear)
        return a, 0.0, brake

    def _kinematic_floor(self, req: MpcRequest, aeb: Aeb, takeover: Takeover,
                         need_stop: StopNeed, u_prev: float, was_on: bool
                         ) -> tuple[float, bool]:
        """The most a_x_des may be this cycle given the leaders' required deceleration, and
        whether the takeover floor is on: the emergency function's demand while it brakes (at
        its jerk); from a takeover request on, ``takeover_brake_factor`` x the deceleration
        that stops at the standstill distance (``need_stop``), inside the ACC's own authority
        and jerk, until that is below ``kinematic_floor_off`` x the authority (the request
        itself ends earlier); while an in-path leader stands, the deceleration that stops at
        the standstill distance x ``stop_brake_factor`` (about one constant-deceleration
        stop) - so never a request to accelerate towards a standing car - and at
        rest at least ``standstill_hold_mps2`` (held until it moves); otherwise none."""
        e, T = self.params.envelope, self.params.timing.T
        if aeb.braking:
            return max(-aeb.demand_mps2, u_prev - e.hard_jerk_mps3 * T), True
        if req.a_bounds is None or req.jerk_mps3 is None:
            return math.inf, False
        a_lo, ramp = req.a_bounds[0], u_prev - req.jerk_mps3 * T
        stop = need_stop.decel_mps2
        if takeover.active or (was_on and stop > -e.kinematic_floor_off * a_lo):
            return max(-e.takeover_brake_factor * stop, a_lo, ramp), True
        if need_stop.leader_standing:  # one constant-deceleration stop at d_safe, then held
            if req.v_h < e.stopped_leader_mps:  # (nearly) at rest: held, whatever is left to
                # d_safe (2 cm inside it at 1e-5 m/s the need was infinite: -4.75 m/s^2 held)
                stop = e.standstill_hold_mps2 / e.stop_brake_factor
            return max(-e.stop_brake_factor * stop, a_lo, ramp), False
        return math.inf, False

    # --- the cycle ----------------------------------------------------------------------
    def _smoothed(self, inputs: Inputs, tracks: tuple[TrackEstimate | None, ...],
                  v_est: float | None
                  ) -> tuple[Inputs, tuple[TrackEstimate | None, ...], float | None]:
        """The object tracks through their alpha-beta filters (tracks.py), their new estimates
        and the host speed's (for the MPC)."""
        T, tp = self.params.timing.T, self.params.tracks
        host = inputs.host
        if host.valid and _finite(host.speed_mps, host.accel_mps2):
            v_est = smooth_speed(v_est, host.speed_mps, host.accel_mps2, T, tp.host_speed_gain)
        else:
            v_est = None
        v_h = v_est if v_est is not None else 0.0
        smoothed = []
        estimates = []
        for i, (est, track) in enumerate(zip(tracks, (inputs.lo, inputs.ld, inputs.ro, inputs.rd),
                                             strict=True)):
            out, new = smooth_track(est, track, v_h, T, tp, coast=i == 0)  # Lo: rule 5
            smoothed.append(out)
            estimates.append(new)
        return (Inputs(inputs.t_s, inputs.host, inputs.camera, inputs.driver, *smoothed),
                tuple(estimates), v_est)

    def step(self, inputs: Inputs) -> Outputs:
        """One control cycle."""
        p = self.params
        mem = self._memory
        inputs, tracks, v_est = self._smoothed(inputs, mem.tracks, mem.v_est)
        host = inputs.host
        tau = effective_time_gap(inputs.driver.time_gap_s, p)
        v_h = host.speed_mps if _finite(host.speed_mps) else 0.0
        assessment = assess_lane_change(v_h, inputs.lo, inputs.ld, inputs.ro, inputs.rd,
                                        inputs.driver.style, p.mss, hold_gap(tau, v_h, p))
        cond = mode_conditions(inputs, assessment, p, tau, mem.state.mode)
        prev, s = mem.state, next_state(mem.state, cond, p)
        u_prev, a_model, a_corr = mem.u_prev, mem.a_model, mem.a_corr
        last_speed, last_gear = mem.last_speed, mem.last_gear
        takeover, actuator, aeb_prev = mem.takeover, mem.actuator, mem.aeb
        kinematic = mem.kinematic_floor
        if cond.host_ok:
            last_speed, last_gear = host.speed_mps, host.gear
        if s.mode != prev.mode and s.mode in (Mode.OFF, Mode.FAULT):
            self._reset_mpcs()
            actuator = None
            takeover = Takeover()
            aeb_prev = Aeb()
            kinematic = False
        disengaged = (Mode.OFF, Mode.FAULT)
        if prev.mode in disengaged and s.mode not in disengaged:  # engaging (host_ok is guaranteed)
            a_model = host.accel_mps2
            a_corr = 0.0
            if prev.mode == Mode.OFF:  # from FAULT the command goes on from the brake ramp
                u_prev = host.accel_mps2

        progress = self._progress(s, inputs)
        lam = (0.0, 0.0)
        plan, weights_eff = Plan.NONE, (0.0, 0.0, 0.0)
        result: MpcResult | None = None
        aeb = Aeb()
        if s.mode == Mode.OFF:
            a_des, throttle, brake = 0.0, 0.0, 0.0
            u_prev = host.accel_mps2 if cond.host_ok else 0.0
            a_model = u_prev
        elif s.mode == Mode.FAULT:
            a_des, throttle, brake = self._brake_ramp(p.modes.fault_decel_mps2, u_prev,
                                                      last_speed, last_gear)
            u_prev = a_des
        elif s.holding:
            a_des, throttle, brake = self._brake_ramp(min(u_prev, 0.0), u_prev, last_speed,
                                                      last_gear)
            a_model += self._lag * (p.powertrain.K_g * a_des - a_model)
            u_prev = a_des
        else:
            req, takeover, aeb, need_stop = self._request(s, inputs, progress, tau, v_est,
                                                          a_model, u_prev, takeover, aeb_prev)
            lam = (req.lambda_lo, req.lambda_ld)
            result, plan = self._solve(req, mem.plan)
            weights_eff = tracking_weights(req) if plan == Plan.FOLLOWING else (0.0, 0.0, 1.0)
            a_des = result.a_des
            floor, kinematic = self._kinematic_floor(req, aeb, takeover, need_stop, u_prev,
                                                     kinematic)
            a_des = min(a_des, floor)
            pt = p.powertrain
            # inner loop: the car should accelerate as the lag model says; integrate the miss
            miss = a_model - host.accel_mps2
            corr = min(max(a_corr + pt.accel_ki * p.timing.T * miss, -pt.accel_corr_max),
                       pt.accel_corr_max)
            a_model += self._lag * (pt.K_g * a_des - a_model)
            throttle, brake, actuator = self._inverse.actuate(
                a_des + corr, host.speed_mps, host.gear, host.engine_speed_rpm, actuator)
            if throttle > 0.0 and need_stop.leader_standing:  # never towards a standing car:
                # coast and brake (a_des <= 0 here: the floor); the coast may brake harder
                throttle, actuator = 0.0, "brake"
                brake = self._inverse.brake_only(a_des + corr, host.speed_mps, host.gear)
            if not self._inverse.saturated(throttle, brake, miss):
                a_corr = corr  # conditional integration: no windup against a saturated pedal
            u_prev = a_des
        if cond.driver_ok and inputs.driver.gas_pedal:
            brake = 0.0  # driver override, also over the FAULT ramp
        self._memory = ControllerMemory(
            state=s, u_prev=u_prev, a_model=a_model, a_corr=a_corr, last_speed=last_speed,
            last_gear=last_gear, takeover=takeover, actuator=actuator, tracks=tracks,
            v_est=v_est, plan=plan, aeb=aeb, kinematic_floor=kinematic)

        sp = assessment.spacing
        return Outputs(
            mode=s.mode,
            a_des_mps2=a_des,
            throttle_deg=throttle,
            brake_pressure_pa=brake,
            lambda_lo=lam[0],
            lambda_ld=lam[1],
            warning=s.warning,
            warning_mask=assessment.mask,
            mss_margin_m=(sp[0].margin_m, sp[1].margin_m, sp[2].margin_m, sp[3].margin_m),
            lane_progress=progress,
            solver_ok=result.ok if result else True,
            solver_fallback=result.fallback if result else False,
            solver_iterations=result.iterations if result else 0,
            solver_time_us=result.solve_time_us if result else 0.0,
            valid=cond.host_ok and cond.driver_ok and not cond.lo_invalid
            and (cond.camera_ok or not (s.manoeuvre or prev.manoeuvre)),
            degraded=int(degraded_flags(s, cond)),
            takeover=takeover.active and s.mode in (Mode.CC, Mode.ACC, Mode.LCACC),
            time_gap_s=tau,
            plan=plan,
            weights_eff=weights_eff,
            coop=cooperative(inputs.lo, inputs.ld),
            profile=p.profile,
            aeb=aeb.stage,
            aeb_demand_mps2=aeb.demand_mps2,
            aeb_need_mps2=aeb.need_mps2,
            ttc_s=aeb.ttc_s,
        )
