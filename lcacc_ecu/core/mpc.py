"""The LCACC model predictive controller (paper sections 3-7) as a condensed, softened QP.

The host and the surrounding vehicles are predicted as in :mod:`lcacc_ecu.core.hostmodel`
(lag model condensed over P steps; constant acceleration, stopping at v = 0).

Decision vector z = [u_0 .. u_{P-1}, e_0 .. e_6]: the inputs and one slack per constraint
family (Lo, Ld, Ro, Rd safety; set speed; tracking range in distance; speed range). Cost per
predicted step i = 1..P (eq. 9, 12), with d_des = tau (v_h + T a_h) + d_safe (eq. 6)::

    sum_l lambda_l (w_dd (s_l,i - s_i - d_des)^2 + w_dv (v_i - v_l,i)^2)
      + lambda_cc w_dv (v_i - v_ref,i)^2 + w_a u_{i-1}^2,  lambda_cc = max(0, 1 - sum_l lambda_l)
    + sum_k c_k (w_slack e_k^2 + w_slack_lin e_k)

with v_ref,i = max(v_set, v_h - recovery_decel t_i) (see constraint management below) and
d_des,i = min(d_des, gap + max_close_error_m + close_rate_mps t_i) for the followed leaders (a
reference gap that reopens at a stated pace after a cut-in),
c_k = 1 for the leaders' safety slacks and the set speed, ``safety.secondary_slack_factor``
for the others (rear vehicles, tracking range, speed range), so a tailgater or a tracking wish
never pushes H into its leader or far beyond the set speed.

The horizon (:mod:`lcacc_ecu.core.hostmodel`): the paper's P steps of T, and in the product
profile a coarse tail (``timing.tail_steps`` of ``tail_dt_s``, one input each; the jerk limit
of a tail input scales with its step) that sees a stop or a gap recovery seconds ahead. The
driver's ranges (eq. 10) and the rear vehicles' safety bound the first P steps only; the
leaders' safety and the set speed span the whole horizon.

The constraint rows (eq. 10, 11, 13: 14 families of P rows, A constant, absent ones at +-INF)
and the precomputed maps of a step's f and bounds are :mod:`lcacc_ecu.core.qpmaps`'s; this
module assembles them per request (:meth:`Mpc._assemble`), manages violated constraints,
solves and falls back.

Constraint management (:meth:`Mpc._manage`): a bound the current state already violates is
relaxed along the horizon so that its violation shrinks at a recovery rate instead of being
repaired at a_min (the slack alone cannot: the horizon is too short), never grows, and a
comfortable recovery plan needs no slack; where braking recovers it and holding u_prev would
not, u_0 must tighten at the recovery jerk. The set-speed bound sits ``max(lambda_cc *
safety.set_speed_margin_mps, safety.set_speed_margin_acc_mps)`` above v_set (a bound at the
tracking target limit-cycles) and bounds the settled speed v + T_g a: with v alone the MPC did
not see, within its 0.5 s horizon, the speed its acceleration would still add, and overshot
and braked in turn (+-1.3 m/s^2 following a far leader at v_set in S1), and
the CC target ramps down to a lower v_set at ``safety.recovery_decel_mps2``.

Per step only f, lower and upper change: two matrix-vector products into preallocated buffers
plus a few index gathers (:class:`~lcacc_ecu.core.qpmaps.StepMaps`); H is rebuilt only when
the effective weights change (exact comparison). The ACC arbitration's cruising MPC copies,
from the following one that just assembled the same request, what the weights do not change
(:meth:`Mpc.share_from`): the second plan of a cycle costs its own cost terms, constraint
management and gathers.

The MPC measures no time itself: ``solve_time_us`` is measured by the ``timer`` it is given
(a nanosecond counter such as ``time.perf_counter_ns``, passed by the node and the benchmark),
0.0 without one.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from lcacc_ecu.core.hostmodel import accel_response, horizon, predict_vehicles
from lcacc_ecu.core.params import Following, Params
from lcacc_ecu.core.qp import INF, BackendFactory, QpBackend, make_backend
from lcacc_ecu.core.qpmaps import (
    C_LD_TTC,
    C_LO_TTC,
    C_V_HI_LD,
    C_V_HI_LO,
    C_VSET,
    D_AH,
    D_DDES,
    D_ONE,
    D_VEH,
    D_VH,
    D_VSET,
    N_CAND,
    N_D,
    N_DW,
    N_FAMILIES,
    N_SLACK,
    ROW_JERK,
    MapInputs,
    StepMaps,
    row_families,
)

#: A monotonic nanosecond counter (``time.perf_counter_ns``), injected by the shell.
Timer = Callable[[], int]


@dataclass(frozen=True, slots=True)
class VehiclePrediction:
    """A surrounding vehicle now; predicted with constant acceleration over the horizon."""

    gap_m: float  # bumper-to-bumper longitudinal gap, >= 0 (ahead for leaders, behind for rears)
    speed_mps: float  # its own speed (V2V)
    accel_mps2: float  # its own acceleration (V2V)


@dataclass(frozen=True, slots=True)
class MpcRequest:
    """Everything one MPC solve needs; absent vehicles are None."""

    v_h: float  # host speed
    a_h: float  # host acceleration (state of the lag model)
    u_prev: float  # a_x_des applied last cycle (for the jerk limit)
    v_set: float  # set speed: soft upper speed bound; speed target when no leader is followed
    time_gap_s: float  # tau of d_des = tau*v_h + d_safe (driver's time-gap setting)
    lo: VehiclePrediction | None
    ld: VehiclePrediction | None
    ro: VehiclePrediction | None
    rd: VehiclePrediction | None
    lambda_lo: float  # car-following weights in [0, 1]
    lambda_ld: float
    safety: bool  # eq. 11 safety constraints on (False for the conventional-ACC baseline)
    tracking_limits: bool = True  # eq. 10 driver's desired range constraints on followed leaders
    # this cycle's authority: (lowest, highest) a_x_des and the jerk limit; None: comfort.*
    a_bounds: tuple[float, float] | None = None
    jerk_mps3: float | None = None
    # constraint management of a leader's violated safety bound: comfortable (a cut-in) or,
    # False while a takeover request stands, as fast as the authority allows
    gentle_recovery: bool = True


def desired_gap(tau_s: float, speed_mps: float, f: Following) -> float:
    """d_des at ``speed_mps``: eq. 6 as ISO's time gap, max(tau v, d_safe), or as the paper
    writes it, tau v + d_safe (``following.gap_model = "eq6"``)."""
    if f.gap_model == "eq6":
        return tau_s * speed_mps + f.d_safe
    return max(tau_s * speed_mps, f.d_safe)


def tracking_weights(req: MpcRequest) -> tuple[float, float, float]:
    """The weights the tracking cost gives Lo, Ld and the set speed for ``req``: each leader's
    lambda clamped to [0, 1], 0 for an absent leader (it cannot be tracked), and
    ``lambda_cc = max(0, 1 - lambda_lo - lambda_ld)``."""
    lam_lo = min(max(req.lambda_lo, 0.0), 1.0) if req.lo is not None else 0.0
    lam_ld = min(max(req.lambda_ld, 0.0), 1.0) if req.ld is not None else 0.0
    return lam_lo, lam_ld, max(0.0, 1.0 - lam_lo - lam_ld)


def _same_but_weights(a: MpcRequest, b: MpcRequest) -> bool:
    """``a`` and ``b`` hold the very same objects in every field but the weights (as
    ``without_weights`` copies them): what any assembly reads from them is the same."""
    return (a.v_h is b.v_h and a.a_h is b.a_h and a.u_prev is b.u_prev and a.v_set is b.v_set
            and a.time_gap_s is b.time_gap_s and a.lo is b.lo and a.ld is b.ld
            and a.ro is b.ro and a.rd is b.rd and a.safety is b.safety
            and a.tracking_limits is b.tracking_limits and a.a_bounds is b.a_bounds
            and a.jerk_mps3 is b.jerk_mps3 and a.gentle_recovery is b.gentle_recovery)


@dataclass(frozen=True, slots=True)
class MpcResult:
    """First input to apply, the whole plan, and how the solver fared."""

    a_des: float  # first input of the plan, within a_min..a_max and the jerk limit of u_prev
    plan: tuple[float, ...]  # the P inputs
    ok: bool  # solver converged (status solved)
    fallback: bool  # True when the shifted previous plan was used instead
    status: str  # solver's status text
    iterations: int
    solve_time_us: float  # backend update + solve by the injected timer (0.0 without):
    # the only non-deterministic field


@dataclass(frozen=True, slots=True)
class QpProblem:
    """min 1/2 z'Hz + f'z  s.t.  lower <= [I; A] z <= upper (first n entries bound z)."""

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def clip_plan(plan: np.ndarray | list[float], u_prev: float, a_min: float, a_max: float,
              du_max: float, steps: list[float] | None = None) -> list[float]:
    """Clip a plan to the input bounds and, in sequence from ``u_prev``, the jerk limit
    (``du_max`` per period; ``steps``: periods before each input, 1 each by default)."""
    out: list[float] = []
    last = u_prev
    for k, u in enumerate(plan):
        du = du_max if steps is None else du_max * steps[k]
        lo, hi = last - du, last + du
        lo, hi = (lo if lo > a_min else a_min), (hi if hi < a_max else a_max)
        u = float(u)
        last = lo if u < lo else (hi if u > hi else u)  # min/max calls cost more than this
        out.append(last)
    return out


def first_input_gains(mpc: Mpc) -> tuple[float, float]:
    """The unconstrained first input's response to the followed leader being 1 m farther than
    d_des (m/s^2 per m) and 1 m/s slower (m/s^2 per m/s, negative), of eq. 9's tracking term
    alone (no rows, no kinematic closing law). The QP is linear-quadratic, so the operating
    point (25 m/s, tau 1.5 s) does not matter."""
    v, tau = 25.0, 1.5
    d = desired_gap(tau, v, mpc._following)
    saved, mpc._closing_b = mpc._closing_b, 0.0

    def u0(extra: float, slower: float) -> float:
        req = MpcRequest(v, 0.0, 0.0, v + 10.0, tau,
                         VehiclePrediction(d + extra, v - slower, 0.0), None, None, None,
                         1.0, 0.0, False, tracking_limits=False)
        qp = mpc.problem(req)
        return float(np.linalg.solve(qp.H[:mpc.P, :mpc.P], -qp.f[:mpc.P])[0])

    try:
        base = u0(0.0, 0.0)
        return u0(1.0, 0.0) - base, u0(0.0, 1.0) - base
    finally:
        mpc._closing_b = saved


class Mpc:
    """The dual-target MPC: build once, then :meth:`solve` each cycle; never raises."""

    def __init__(self, params: Params, *, backend_factory: BackendFactory | None = None,
                 timer: Timer | None = None) -> None:
        self._timer = timer
        tm = params.timing
        T = tm.T
        pt, tr, sf, cf = params.powertrain, params.tracking, params.safety, params.comfort
        hz = self.horizon = horizon(pt.K_g, pt.T_g, T, tm.P, tm.tail_steps, tm.tail_dt_s)
        P = self.P = hz.P
        self._steps = hz.jerk_steps  # periods before each input (its jerk limit's share)
        self._steps_list = self._steps.tolist()
        # the plan's mean over time (arbitration): the inputs weighted by their lengths
        self.mean_weights = (hz.dt / hz.t[-1]).tolist() if tm.tail_steps else None
        self.Ad, self.Bd = hz.Ad, hz.Bd
        self.Phi_s, self.Phi_v, self.Phi_a = hz.Phi_s, hz.Phi_v, hz.Phi_a
        self.G_s, self.G_v, self.G_a = hz.G_s, hz.G_v, hz.G_a
        self._t = hz.t
        self._t_end = float(self._t[-1])
        self._accel_tau = tm.accel_tau_s
        # what a vehicle's acceleration adds to its speed by the horizon's end
        self._h_end = float(accel_response(self._t[-1:], tm.accel_tau_s)[1][0])
        self._T = T
        self._a_min, self._a_max = cf.a_min, cf.a_max
        self._du = cf.j_max * T
        self._w_dd, self._w_dv, self._w_a = tr.w_dd, tr.w_dv, tr.w_a
        self._following = params.following
        self._close_cap = tr.max_close_error_m
        self._closing_b = tr.closing_decel_mps2
        self._fine, self._dv_hi = tm.P, tr.dv_max / tr.S_VE
        self._standing_mps = tr.standing_mps
        self.n = P + N_SLACK
        # Per-vehicle constraint coefficients on the host speed, order [lo, ld, ro, rd].
        thw = np.array([sf.thw_lo, sf.thw_ld, sf.thw_ro, sf.thw_rd])
        ttc = np.array([sf.ttc_lo, sf.ttc_ld, sf.ttc_ro, sf.ttc_rd])
        self._sign = (1.0, 1.0, -1.0, -1.0)
        self.A, Phi_rows, Phi_rows0 = row_families(hz, thw, ttc, self.n)
        # Leaders' safety slacks at full weight; rear, tracking and speed ones yield to them.
        self._slack_scale = np.array([1.0, 1.0, sf.secondary_slack_factor,
                                      sf.secondary_slack_factor, 1.0,
                                      sf.secondary_slack_factor, sf.secondary_slack_factor])
        n = self.n
        self._H_s = np.zeros((n, n))
        self._H_v = np.zeros((n, n))
        self._H_c = np.zeros((n, n))
        self._H_s[:P, :P] = 2.0 * self._w_dd * (self.G_s.T @ self.G_s)
        self._H_v[:P, :P] = 2.0 * self._w_dv * (self.G_v.T @ self.G_v)
        self._H_c[:P, :P] = 2.0 * self._w_a * np.eye(P)
        self._H_c[P:, P:] = 2.0 * sf.w_slack * np.diag(self._slack_scale)
        self._maps = StepMaps(MapInputs(
            horizon=hz, A=self.A, Phi_rows=Phi_rows, Phi_rows0=Phi_rows0, safety=sf,
            w_dd=self._w_dd, w_dv=self._w_dv,
            dd_lo=tr.dd_min / tr.S_DE, dd_hi=tr.dd_max / tr.S_DE,
            dv_lo=tr.dv_min / tr.S_VE, dv_hi=tr.dv_max / tr.S_VE, du=self._du,
            fine_steps=tm.P, close_rate=tr.close_rate_mps, accel_tau=tm.accel_tau_s))
        self._close_ramp = tr.close_rate_mps > 0.0
        self._approach_b = sf.approach_decel_mps2
        self._ttc_leaders = (sf.ttc_lo, sf.ttc_ld)
        # the bounds _approach and _admit_closing raised this step, and whether any did
        self._shift = np.zeros((N_CAND, P))
        self._shifted = False
        # Per-step buffers, written in place by _assemble (never handed out: see problem()).
        self._d = np.zeros(N_D)
        self._d[D_ONE] = 1.0
        self._dw = np.zeros(N_DW)
        # [e0 (N_CAND) | Y (N_CAND P) | +INF, -INF]: one product fills e0 and Y.
        self._ybig = np.empty(N_CAND + N_CAND * P + 2)
        self._ybig[-2:] = INF, -INF
        self._y = self._ybig[N_CAND:]
        self._e0 = self._ybig[:N_CAND]
        self._thr = np.zeros(N_CAND)  # violated means e0 > thr (the set speed: its margin)
        self._hit = np.zeros(N_CAND, dtype=bool)
        self._rh = np.empty(2 * N_CAND * P)
        self._mbuf = (np.empty((N_CAND, P)), np.empty((N_CAND, P)))
        self._ramp = np.cumsum(self._steps)  # periods from now to each input
        self._rbuf = np.empty(P)
        self._limits(MpcRequest(0.0, 0.0, 0.0, 0.0, 1.0, None, None, None, None, 0.0, 0.0,
                                False))
        m = N_FAMILIES * P
        self._up_cands, self._lo_cands = np.empty((2, m)), np.empty((3, m))  # gathered
        self._up_c, self._lo_c = tuple(self._up_cands), tuple(self._lo_cands)  # their rows
        self._f = np.zeros(n)
        self._f[P:] = sf.w_slack_lin * self._slack_scale
        self._lower0, self._upper0 = self._static_bounds()
        self._lower = self._lower0.copy()
        self._upper = self._upper0.copy()
        self._lower_rows, self._upper_rows = self._lower[n:], self._upper[n:]  # views
        j = n + ROW_JERK * P
        self._lower_u, self._upper_u = self._lower[:P], self._upper[:P]
        self._lower_j, self._upper_j = self._lower[j:j + P], self._upper[j:j + P]
        # The weight-independent part of the last assembly, for a cruising MPC that shares it
        # (share_from): Y and e0 with the approach's shift, that shift, and u_0's upper bound
        # before constraint management, valid for the request in _share_req.
        self._params = params
        self._source: Mpc | None = None
        self._records = False
        self._share_req: MpcRequest | None = None
        self._share_y = np.empty(N_CAND + N_CAND * P)
        self._share_shift = np.zeros((N_CAND, P))
        self._share_shifted = False
        self._share_u0 = 0.0
        self._key: tuple[float, float] | None = None
        self._H0 = self.hessian(0.0, 0.0)
        factory = backend_factory or (
            lambda H, A, lo, up, s: make_backend(s.backend, H, A, lo, up, s)
        )
        self._factory = factory
        self._backend: QpBackend = factory(self._H0, self.A, self._lower0, self._upper0,
                                           params.solver)
        self._plan: list[float] | None = None
        self._closing_k = 1.0  # the tracking term's own closing speed per m of excess
        if self._closing_b > 0.0:
            per_m, per_mps = first_input_gains(self)
            self._closing_k = per_m / -per_mps  # 0.205 / 0.828 = 0.25 /s for the product

    def _admit_closing(self, req: MpcRequest, lam_lo: float, lam_ld: float, d_full: float
                       ) -> bool:
        """Eq. 10's closing-speed bound (v - v_l <= dv_max) of a followed leader beyond d_des
        admits a kinematic approach, sqrt(2 b (gap - d_des)) with b =
        ``safety.approach_decel_mps2``, above the speed the tracking term itself closes at
        (``tracking.closing_decel_mps2``; at that same b the bound sat on the approach and the
        command pulsed between -1.5 and -0.2 m/s^2). At 3 m/s alone it braked a 120 km/h
        approach on an 80 km/h car at 1 m/s^2 from 110 m down to 25 km/h faster, then let go
        and the cost closed again. Writes Y, e0 and the shift; True when a bound moved."""
        moved = False
        P, fine, y, e0 = self.P, self._fine, self._y, self._e0
        for c, veh, lam in ((C_V_HI_LO, req.lo, lam_lo), (C_V_HI_LD, req.ld, lam_ld)):
            if veh is None or lam <= 0.0 or veh.gap_m <= d_full:
                continue
            extra = math.sqrt(2.0 * self._approach_b * (veh.gap_m - d_full)) - self._dv_hi
            if extra > 0.0:
                self._shift[c, :fine] = extra
                y[c * P:c * P + fine] += extra
                e0[c] -= extra
                moved = True
        return moved

    def _static_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds with every optional row open: variable bounds first, then the rows."""
        P, m = self.P, N_FAMILIES * self.P
        lower = np.full(self.n + m, -INF)
        upper = np.full(self.n + m, INF)
        lower[:P], upper[:P] = self._a_min, self._a_max
        lower[P:self.n] = 0.0
        j = self.n + ROW_JERK * P
        lower[j:j + P], upper[j:j + P] = -self._du * self._steps, self._du * self._steps
        return lower, upper

    def hessian(self, lam_lo: float, lam_ld: float) -> np.ndarray:
        """H of 1/2 z'Hz for effective weights (absent leaders already at 0); a new array."""
        lam_s = lam_lo + lam_ld
        lam_v = lam_s + max(0.0, 1.0 - lam_s)
        return self._H_c + lam_s * self._H_s + lam_v * self._H_v

    def share_from(self, source: Mpc) -> None:
        """Assemble a cruising request (no weights) of the very request ``source`` assembled
        last from ``source``'s work (the ACC arbitration's pair, built from the same
        parameters): the input and jerk bounds, the prediction's candidate bounds and the
        approach's admissions do not depend on the weights, and copying them is what the
        second plan's assembly cost most. The same numbers as assembling alone, to the bit:
        they are the same operations' results."""
        if source._params is not self._params or source is self:
            raise ValueError("an MPC shares only with another one of the same parameters")
        self._source = source
        source._records = True

    # --- per-step ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm start and the previous plan (back to the freshly built state)."""
        self._backend.reset()
        self._key = None
        self._plan = None
        self._share_req = None

    def warm_up(self, requests: Iterable[MpcRequest]) -> None:
        """Solve ``requests`` once each and forget their plans: the gather patterns, H and the
        solver's set-up for their weights are ready, so the first real solve costs what every
        later one does (real time: nothing is built on first use inside the loop)."""
        for req in requests:
            self.solve(req)
        self._plan = None

    def solve(self, req: MpcRequest) -> MpcResult:
        """One MPC step; solver trouble yields the shifted previous plan (``fallback``)."""
        self._limits(req)
        u_prev = min(max(req.u_prev, self._lo_outer), self._hi_outer) if math.isfinite(
            req.u_prev) else 0.0
        try:
            key = self._assemble(req, u_prev)
        except ValueError as exc:
            return self._fallback(u_prev, f"invalid request: {exc}", 0, 0.0)
        H = None
        if key != self._key:  # exact comparison: H changes only with the weights
            H = self.hessian(*key)
            self._key = key
        timer = self._timer
        t0 = timer() if timer is not None else 0
        try:
            sol = self._backend.solve(self._f, self._lower, self._upper, H)
        except Exception as exc:  # a backend must not raise, but the loop must survive one
            dt = (timer() - t0) / 1000.0 if timer is not None else 0.0
            self._key = None
            return self._fallback(u_prev, f"backend error: {exc}", 0, dt)
        dt = (timer() - t0) / 1000.0 if timer is not None else 0.0
        if not sol.ok or sol.x is None:
            self._key = None  # hand H over again next time, whatever the failure left behind
            return self._fallback(u_prev, sol.status, sol.iterations, dt)
        plan = clip_plan(sol.x[:self.P].tolist(), u_prev, self._lo_outer, self._hi_outer,
                         self._du_step, self._steps_list)
        self._plan = plan
        return MpcResult(a_des=plan[0], plan=tuple(plan), ok=True, fallback=False,
                         status=sol.status, iterations=sol.iterations, solve_time_us=dt)

    def problem(self, req: MpcRequest) -> QpProblem:
        """The QP this request poses (for inspection and tests; does not touch solver state).

        Raises ValueError on a non-finite request (``solve`` turns that into a fallback)."""
        self._limits(req)
        u_prev = min(max(req.u_prev, self._lo_outer), self._hi_outer)
        key = self._assemble(req, u_prev)
        return QpProblem(H=self.hessian(*key), f=self._f.copy(), A=self.A,
                         lower=self._lower.copy(), upper=self._upper.copy())

    def _fallback(self, u_prev: float, status: str, iterations: int, dt: float) -> MpcResult:
        """Previous plan shifted by one (last repeated), or u_prev held, clipped."""
        prev = self._plan
        shifted = [*prev[1:], prev[-1]] if prev else [u_prev] * self.P
        plan = clip_plan(shifted, u_prev, self._lo_outer, self._hi_outer, self._du_step,
                         self._steps_list)
        self._plan = plan
        return MpcResult(a_des=plan[0], plan=tuple(plan), ok=False, fallback=True,
                         status=status, iterations=iterations, solve_time_us=dt)

    def _limits(self, req: MpcRequest) -> None:
        """This cycle's input bounds and jerk step (the request's, else comfort's)."""
        lo, hi = req.a_bounds if req.a_bounds is not None else (self._a_min, self._a_max)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            lo, hi = self._a_min, self._a_max
        j = req.jerk_mps3
        du = j * self._T if j is not None and math.isfinite(j) and j > 0.0 else self._du
        self._a_lo, self._a_hi, self._du_step = lo, hi, du
        self._lo_outer, self._hi_outer = min(lo, self._a_min), max(hi, self._a_max)
        self._gentle = req.gentle_recovery

    def _write_input_bounds(self, u_prev: float, src: Mpc | None) -> None:
        """a_lo <= u_k <= a_hi and |u_k - u_k-1| <= du; a u_prev outside the bounds (the
        authority just shrank) may return to them at the jerk limit, no faster. Sharing,
        ``src``'s as it wrote them (its constraint management moves u_0's upper bound)."""
        lo, up = self._lower_u, self._upper_u
        if src is not None:
            np.copyto(lo, src._lower_u)
            np.copyto(up, src._upper_u)
            up[0] = src._share_u0
            return
        np.multiply(self._ramp, self._du_step, out=self._rbuf)
        np.add(self._rbuf, u_prev, out=lo)
        np.minimum(lo, self._a_lo, out=lo)
        np.subtract(u_prev, self._rbuf, out=up)
        np.maximum(up, self._a_hi, out=up)
        self._share_u0 = up[0]

    def _write_jerk_rows(self, u_prev: float, src: Mpc | None) -> None:
        """|u_k - u_k-1| <= du with u_-1 = u_prev (this cycle's jerk limit); sharing,
        ``src``'s."""
        lo, up = self._lower_j, self._upper_j
        if src is not None:
            np.copyto(lo, src._lower_j)
            np.copyto(up, src._upper_j)
            return
        du = self._du_step
        np.multiply(self._steps, -du, out=lo)
        np.multiply(self._steps, du, out=up)
        lo[0] += u_prev
        up[0] += u_prev

    def _data(self, req: MpcRequest, u_prev: float, lam_lo: float, lam_ld: float
              ) -> tuple[list[float], bool, float, float]:
        """The data vector d of ``req`` (:data:`N_D` floats), whether a vehicle stops within
        the horizon (its prediction is then explicit), d_des before the tracking term's
        shortfall cap, and the shortfall beyond the cap. ValueError when non-finite."""
        vehicles = (req.lo, req.ld, req.ro, req.rd)
        d = [max(req.v_h, 0.0), req.a_h]
        stops = False
        for sign, veh in zip(self._sign, vehicles, strict=True):
            if veh is None:
                d += (0.0, 0.0, 0.0)
                continue
            v0, a0 = max(veh.speed_mps, 0.0), veh.accel_mps2
            d += (sign * veh.gap_m, v0, a0)
            stops = stops or (a0 < 0.0 and v0 < -a0 * self._h_end)
        v_h, a_h = d[0], req.a_h
        if not math.isfinite(sum(d) + req.v_h + req.lambda_lo + req.lambda_ld):
            raise ValueError("non-finite value")
        # eq. 6 with ISO 15622's time gap (clearance / speed); the shortfall the tracking term
        # sees is capped, so a short gap opens gradually instead of all at once
        d_des = desired_gap(req.time_gap_s, v_h + self._T * a_h, self._following)
        gaps = [veh.gap_m for veh, lam in ((req.lo, lam_lo), (req.ld, lam_ld))
                if veh is not None and lam > 0.0]
        beyond = 0.0  # shortfall beyond the cap, seen at close_rate along the horizon
        d_full = d_des
        if gaps:
            if self._closing_b > 0.0 and min(gaps) > d_des:  # far behind: a kinematic approach
                excess = min(gaps) - d_des
                seen = math.sqrt(2.0 * self._closing_b * excess) / self._closing_k
                d_des = max(d_des, min(gaps) - seen)
            capped = min(gaps) + self._close_cap
            if self._close_ramp:
                beyond = d_des - capped
            d_des = min(d_des, capped)
        d += (req.v_set, d_des, u_prev, 1.0)
        if not math.isfinite(d_des):
            raise ValueError("non-finite value")
        return d, stops, d_full, beyond

    def _sharing(self, req: MpcRequest, lam_lo: float, lam_ld: float, stops: bool
                 ) -> Mpc | None:
        """The MPC whose weight-independent work this assembly copies (:meth:`share_from`):
        the source, when ``req`` is the cruising request of the request it assembled last -
        the same data but d_des, which only the tracking rows read, and a plan that follows
        nobody uses none of them - over the linear prediction."""
        src = self._source
        if src is None or lam_lo > 0.0 or lam_ld > 0.0 or stops or src._share_req is None:
            return None
        return src if _same_but_weights(req, src._share_req) else None

    def _admissions(self, v_h: float, req: MpcRequest, lams: tuple[float, float],
                    src: Mpc | None) -> bool:
        """:meth:`_approach`'s admissions (the shift of its bounds; sharing, ``src``'s: they
        are in the copied Y already); True when a bound moved."""
        if src is not None:
            if src._share_shifted:
                np.copyto(self._shift, src._share_shift)
            elif self._shifted:
                self._shift.fill(0.0)
            return src._share_shifted
        if self._approach_b <= 0.0:
            return False
        if self._shifted:  # last step's admissions out of the way
            self._shift.fill(0.0)
        return self._approach(v_h, req.lo, req.ld, lams)

    def _assemble(self, req: MpcRequest, u_prev: float) -> tuple[float, float]:
        """Write f, lower, upper of this request into the step buffers; return the effective
        weights (the key of H). Two matrix-vector products and a few gathers."""
        self._share_req = None
        lam_lo, lam_ld, lam_cc = tracking_weights(req)
        d, stops, d_full, beyond = self._data(req, u_prev, lam_lo, lam_ld)
        v_h, a_h, d_des = d[0], req.a_h, d[D_DDES]
        src = self._sharing(req, lam_lo, lam_ld, stops)
        self._write_input_bounds(u_prev, src)
        lam_s = lam_lo + lam_ld
        lam_v = lam_s + lam_cc
        maps, y, P = self._maps, self._y, self.P
        f_u = self._f[:P]
        self._d[:] = d
        full = None
        if not stops:
            self._dw[:] = (lam_s * v_h, lam_s * a_h, lam_v * v_h, lam_v * a_h,
                           lam_lo * d[2], lam_lo * d[3], lam_lo * d[4],
                           lam_ld * d[5], lam_ld * d[6], lam_ld * d[7],
                           lam_s * d_des, lam_cc * req.v_set)
            if src is None:
                np.dot(maps.M_lin, self._d, out=self._ybig[:-2])
            else:
                np.copyto(self._ybig[:-2], src._share_y)
            np.dot(maps.K, self._dw, out=f_u)
        else:
            full = self._assemble_explicit(d, lam_lo, lam_ld, lam_s, lam_v, lam_cc)
        if beyond > 0.0:  # the reference gap reopens along the horizon at close_rate
            ramp = np.minimum(maps.close_t, beyond)
            f_u += lam_s * (maps.gs_ref @ ramp)
        if lam_cc > 0.0 and v_h > req.v_set:  # CC target: down to v_set at recovery_decel
            rho = v_h - req.v_set - maps.ref_t
            np.maximum(rho, 0.0, out=rho)
            f_u -= lam_cc * (maps.gv_ref @ rho)
        safety, trk = req.safety, req.tracking_limits
        iu, jl, used = maps.indices((
            safety and req.lo is not None, safety and req.ld is not None,
            safety and req.ro is not None, safety and req.rd is not None,
            trk and lam_lo > 0.0, trk and lam_ld > 0.0))
        # the bound sits above v_set: most where v_set is the target (CC), a little while
        # following (safety.set_speed_margin_acc_mps)
        margin = max(lam_cc * maps.vset_margin, maps.vset_margin_acc)
        shifted = self._admissions(v_h, req, (lam_lo, lam_ld), src)
        record = self._records and src is None and not stops
        if record:  # what a cruising plan of this request shares: before the weighted rows
            np.copyto(self._share_y, self._ybig[:-2])
            if shifted:
                np.copyto(self._share_shift, self._shift)
            self._share_shifted = shifted
        if self._approach_b > 0.0 and trk:
            shifted = self._admit_closing(req, lam_lo, lam_ld, d_full) or shifted
        self._shifted = shifted
        self._manage(used, full, u_prev, margin, shifted)
        if margin > 0.0:
            y[maps.vset_rows] += margin
        y.take(iu, out=self._up_cands)  # ndarray methods: no Python-level dispatch wrapper
        u1, u2 = self._up_c
        np.minimum(u1, u2, out=self._upper_rows)
        y.take(jl, out=self._lo_cands)
        l1, l2, l3 = self._lo_c
        np.maximum(l1, l2, out=l1)
        np.maximum(l1, l3, out=self._lower_rows)
        self._write_jerk_rows(u_prev, src)
        if record:
            self._share_req = req
        return (lam_lo, lam_ld)

    def _approach(self, v_h: float, lo: VehiclePrediction | None,
                  ld: VehiclePrediction | None, lams: tuple[float, float]) -> bool:
        """Admit, in a leader's TTC bound (eq. 11: s + TTC v <= s_l + TTC v_l), the closing
        speed that still matches the leader's speed at ``d_safe`` at ``approach_decel_mps2``
        = b, along the nominal approach (one constant relative deceleration from now to d_safe:
        room_i shrinks to 0, and the admission with it): the bound rises by TTC x max(0,
        sqrt(2 b room_i) - gap_i / TTC), fading to none as the leader's braking reaches b
        (then its own stop is what counts). TTC_lo = 8.41 s alone caps the closing speed at
        gap / 8.41: an exponential crawl towards a standing car, and closing on a slower car
        from far it rode the bound in 1.1 s braking pulses. Writes Y and e0, and the shift
        _manage applies to its plans; True when a bound moved. Towards a standing leader
        (fading out by ``tracking.standing_mps``) the followed one's speed reference is the
        nominal approach's closing speed at ``tracking.closing_decel_mps2`` (writes f)."""
        moved = False
        P, y, e0, t = self.P, self._y, self._e0, self._t
        d_safe = self._following.d_safe
        for c, veh, ttc, lam in ((C_LO_TTC, lo, self._ttc_leaders[0], lams[0]),
                                 (C_LD_TTC, ld, self._ttc_leaders[1], lams[1])):
            if veh is None:
                continue
            fade = min(1.0, 1.0 + veh.accel_mps2 / self._approach_b)
            room = veh.gap_m - d_safe
            if fade <= 0.0 or room <= 0.0:
                continue
            standing = fade * (1.0 - max(veh.speed_mps, 0.0) / self._standing_mps)
            reference = lam > 0.0 and standing > 0.0 and self._closing_b > 0.0
            extra0 = fade * (math.sqrt(2.0 * self._approach_b * room) - veh.gap_m / ttc)
            if not (reference or extra0 > 0.0):
                continue
            closing = max(v_h, 0.0) - max(veh.speed_mps, 0.0)
            # the nominal approach: relative deceleration closing^2 / (2 room) to d_safe
            te = np.minimum(t, 2.0 * room / closing) if closing > 0.0 else np.zeros_like(t)
            room_i = np.maximum(room - closing * te
                                + closing * closing / (4.0 * room) * te * te, 0.0)
            if reference:
                # eq. 9's speed term towards a standing car: v - 0 asked to lose the whole
                # speed at once (3.9 m/s^2 for a car 40 m ahead at 10 m/s, 1.45 needed); it
                # tracks the nominal approach's closing speed at closing_decel_mps2 instead
                ref = standing * np.sqrt(2.0 * self._closing_b * room_i)
                self._f[:P] -= lam * (self._maps.gv_ref @ ref)
            if extra0 <= 0.0:
                continue
            row = self._shift[c]
            extra = fade * (np.sqrt(2.0 * self._approach_b * room_i) - (room_i + d_safe) / ttc)
            np.multiply(np.maximum(extra, 0.0), ttc, out=row)
            y[c * P:(c + 1) * P] += row
            e0[c] -= ttc * extra0
            moved = True
        return moved

    def _manage(self, used: np.ndarray, full: np.ndarray | None, u_prev: float,
                margin: float, shifted: bool = False) -> None:
        """Constraint management: relax, in the candidate bounds ``Y``, each bound in use that
        the current state already violates (by e0 > 0; the set speed counts as violated only
        beyond its ``margin``) to the allowed violation

            a_i = min(e0, max(0, e0 - r t_i, e_rec_i))

        with r the family's recovery rate and e_rec its violation under the comfortable
        recovery plan U_c (u_prev tightened at the recovery jerk): U_c needs no slack, yet a
        violation is never accepted to grow. Where braking recovers (leaders, set speed,
        tracking/speed upper limits) and holding u_prev would not meet e0 - r t_i, the first
        input must tighten: u_0 <= u_prev - j_rec T (the horizon is too short for the rows
        alone to force that: a plan could always postpone its braking). The data of this step
        are in ``self._d`` (and ``full`` when a vehicle stops within the horizon)."""
        maps, e0, hit = self._maps, self._e0, self._hit
        self._thr[C_VSET] = margin
        np.greater(e0, self._thr, out=hit)
        hit &= used
        if not hit.any():  # the usual step: nothing violated now
            return
        rh = self._rh
        np.dot(maps.M_rh if full is None else maps.M_rh_full,
               self._d if full is None else full, out=rh)
        e_rec, e_hold = rh.reshape(2, N_CAND, self.P)
        if shifted:  # the bounds _approach and _admit_closing raised: violated that much less
            e_rec -= self._shift
            e_hold -= self._shift
        line, allowed = self._mbuf
        e0c = e0[:, None]
        np.subtract(e0c, maps.rate_t, out=line)
        np.maximum(line, 0.0, out=line)  # the recovery line, >= 0
        gentle = self._gentle and bool((hit & maps.gentle).any())
        if gentle:  # the leaders' recovery plan moves to the recovery brake level and stays
            delta = np.clip(maps.brake_floor - u_prev, -maps.reach, maps.reach)
            e_rec[maps.gentle_idx] = e_hold[maps.gentle_idx] + maps.A_gentle @ delta
        np.maximum(line, e_rec, out=allowed)
        cap = np.where(maps.gentle[:, None], np.inf, e0c) if gentle else e0c
        np.minimum(allowed, cap, out=allowed)
        allowed *= (hit * maps.sign)[:, None]  # only the violated bounds, on their side
        self._y[:-2] += allowed.ravel()
        b = hit & maps.braking_side
        if b.any():
            e_hold -= line
            if e_hold.max(axis=1)[b].max() > 1e-9:
                # never beyond this cycle's jerk limit (the jerk row would make it infeasible)
                step = min(maps.u0_step, self._du_step)
                u0 = u_prev - step
                if self._gentle:  # the comfortable plan's first step: towards the recovery level
                    u0 = min(max(maps.brake_floor, u0), u_prev + step)
                self._upper[0] = max(min(u0, self._upper[0]), self._lower[0])

    def _assemble_explicit(self, d: list[float], lam_lo: float, lam_ld: float, lam_s: float,
                           lam_v: float, lam_cc: float) -> np.ndarray:
        """Y and f_U over the explicit vehicle trajectories (a vehicle stops in the horizon);
        returns the full data vector they were built from."""
        P, maps = self.P, self._maps
        s0 = np.array(d[D_VEH:D_VEH + 12:3])
        v0 = np.array(d[D_VEH + 1:D_VEH + 12:3])
        a0 = np.array(d[D_VEH + 2:D_VEH + 12:3])
        s_veh, v_veh = predict_vehicles(s0, v0, a0, self._t, self._accel_tau)
        full = np.concatenate(([d[D_VH], d[D_AH]], s_veh.ravel(), v_veh.ravel(),
                               d[D_VSET:D_ONE + 1]))
        np.dot(maps.M_full, full, out=self._y[:-2])
        np.dot(maps.E0, self._d, out=self._e0)
        dw = np.concatenate(([lam_s * d[D_VH], lam_s * d[D_AH], lam_v * d[D_VH],
                              lam_v * d[D_AH]], lam_lo * s_veh[0], lam_lo * v_veh[0],
                             lam_ld * s_veh[1], lam_ld * v_veh[1],
                             [lam_s * d[D_DDES], lam_cc * d[D_VSET]]))
        np.dot(maps.K_full, dw, out=self._f[:P])
        return full
