"""The LCACC model predictive controller (paper sections 3-7) as a condensed, softened QP.

Host model (eq. 3-5): x = [s, v, a], a lags a_x_des through K_g / (T_g s + 1); zero-order
hold at T. Prediction over P steps is condensed once: s = Phi_s x0 + G_s U, v = Phi_v x0 + G_v U.
Surrounding vehicles move with constant acceleration (eq. 7), a braking one stopping at v = 0.
Positions are gap-based, the host at s = 0 now: a leader at +gap, a rear vehicle at -gap.

Decision vector z = [u_0 .. u_{P-1}, e_0 .. e_6]: the inputs and one slack per constraint
family (Lo, Ld, Ro, Rd safety; set speed; tracking range in distance; speed range). Cost per
predicted step i = 1..P (eq. 9, 12), with d_des = tau (v_h + T a_h) + d_safe (eq. 6)::

    sum_l lambda_l (w_dd (s_l,i - s_i - d_des)^2 + w_dv (v_i - v_l,i)^2)
      + lambda_cc w_dv (v_i - v_set)^2 + w_a u_{i-1}^2,   lambda_cc = max(0, 1 - sum_l lambda_l)
    + sum_k c_k (w_slack e_k^2 + w_slack_lin e_k)

with c_k = 1 for the leaders' safety slacks and the set speed, ``safety.secondary_slack_factor``
for the others (rear vehicles, tracking range, speed range), so a tailgater or a tracking wish
never pushes H into its leader or far beyond the set speed.

Rows, 14 families of P rows each (eq. 10, 11, 13), A constant, absent ones at +-INF:

- safety of a leader l (eq. 11, linear in the predicted host state, exact):
  s_i + THW_l v_i - e_l <= s_l,i  and  s_i + TTC_l v_i - e_l <= s_l,i + TTC_l v_l,i
- safety of a rear vehicle r: s_i + e_r >= s_r,i + THW_r v_r,i  and
  s_i + TTC_r v_i + e_r >= s_r,i + TTC_r v_r,i
- tracking range (eq. 10) of the followed leaders, the tightest of them:
  max_l(s_l,i - d_des - dd_max/S_DE) <= s_i (+-e_T) <= min_l(s_l,i - d_des - dd_min/S_DE)
- set speed: v_i - e_S <= v_set
- speed range: max(0, v_l,i + dv_min/S_VE) <= v_i (+-e_V) <= min_l(v_l,i + dv_max/S_VE)
- jerk (hard): |u_k - u_{k-1}| <= j_max T with u_{-1} = u_prev; inputs a_min..a_max (hard).

Per step only f, lower and upper are assembled (a few small matrix products); H is rebuilt
only when the effective weights change (exact comparison).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from lcacc_ecu.core.params import Params
from lcacc_ecu.core.qp import INF, BackendFactory, QpBackend, make_backend

N_SLACK = 7
SLACK_LO, SLACK_LD, SLACK_RO, SLACK_RD, SLACK_VSET, SLACK_TRK, SLACK_SPD = range(N_SLACK)
# Row families, each P rows, in this order.
(ROW_LO_THW, ROW_LO_TTC, ROW_LD_THW, ROW_LD_TTC, ROW_RO_THW, ROW_RO_TTC, ROW_RD_THW,
 ROW_RD_TTC, ROW_VSET, ROW_TRK_HI, ROW_TRK_LO, ROW_V_HI, ROW_V_LO, ROW_JERK) = range(14)
N_FAMILIES = 14
_SPEED_ROWS = (ROW_VSET, ROW_V_HI, ROW_V_LO)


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


@dataclass(frozen=True, slots=True)
class MpcResult:
    """First input to apply, the whole plan, and how the solver fared."""

    a_des: float  # first input of the plan, within a_min..a_max and the jerk limit of u_prev
    plan: tuple[float, ...]  # the P inputs
    ok: bool  # solver converged (status solved)
    fallback: bool  # True when the shifted previous plan was used instead
    status: str  # solver's status text
    iterations: int
    solve_time_us: float  # backend update + solve, measured: the only non-deterministic field


@dataclass(frozen=True, slots=True)
class QpProblem:
    """min 1/2 z'Hz + f'z  s.t.  lower <= [I; A] z <= upper (first n entries bound z)."""

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def discretise(K_g: float, T_g: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold (Ad, Bd) of the host model of eq. 4-5, via the augmented expm."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / T_g]])
    B = np.array([0.0, 0.0, K_g / T_g])
    M = np.zeros((4, 4))
    M[:3, :3] = A
    M[:3, 3] = B
    E = expm(M * T)
    return E[:3, :3].copy(), E[:3, 3].copy()


def condense(Ad: np.ndarray, Bd: np.ndarray, P: int) -> tuple[np.ndarray, np.ndarray]:
    """X = Phi x0 + Gamma U with X = [x_1; ...; x_P] (3P rows) and U = [u_0 .. u_{P-1}]."""
    n = Ad.shape[0]
    Phi = np.zeros((n * P, n))
    Gamma = np.zeros((n * P, P))
    powers = [np.eye(n)]
    for _ in range(P):
        powers.append(powers[-1] @ Ad)
    for i in range(P):  # x_{i+1} = Ad^{i+1} x0 + sum_j Ad^{i-j} Bd u_j
        Phi[n * i:n * (i + 1)] = powers[i + 1]
        for j in range(i + 1):
            Gamma[n * i:n * (i + 1), j] = powers[i - j] @ Bd
    return Phi, Gamma


def predict_vehicles(
    s0: np.ndarray, v0: np.ndarray, a0: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Constant-acceleration positions and speeds (rows: vehicles, columns: times ``t``).

    A vehicle braking to a stop stays stopped (no reversing): its time is frozen at the stop.
    """
    t_stop = np.array([v / -a if a < 0.0 else math.inf for v, a in zip(v0.tolist(), a0.tolist(),
                                                                      strict=True)])
    te = np.minimum(t[None, :], t_stop[:, None])
    s = s0[:, None] + te * (v0[:, None] + 0.5 * a0[:, None] * te)
    v = v0[:, None] + a0[:, None] * te
    return s, v


def clip_plan(plan: np.ndarray | list[float], u_prev: float, a_min: float, a_max: float,
              du_max: float) -> list[float]:
    """Clip a plan to the input bounds and, in sequence from ``u_prev``, the jerk limit."""
    out: list[float] = []
    last = u_prev
    for u in plan:
        u = min(max(float(u), last - du_max, a_min), last + du_max, a_max)
        out.append(u)
        last = u
    return out


class Mpc:
    """The dual-target MPC: build once, then :meth:`solve` each cycle; never raises."""

    def __init__(self, params: Params, *, backend_factory: BackendFactory | None = None) -> None:
        self._params = params
        T, P = params.timing.T, params.timing.P
        pt, tr, sf, cf = params.powertrain, params.tracking, params.safety, params.comfort
        self.P = P
        self.Ad, self.Bd = discretise(pt.K_g, pt.T_g, T)
        Phi, Gamma = condense(self.Ad, self.Bd, P)
        self.Phi_s, self.Phi_v = Phi[0::3], Phi[1::3]
        self.G_s, self.G_v = Gamma[0::3], Gamma[1::3]
        self._t = T * np.arange(1, P + 1)
        self._T = T
        self._a_min, self._a_max = cf.a_min, cf.a_max
        self._du = cf.j_max * T
        self._w_dd, self._w_dv, self._w_a = tr.w_dd, tr.w_dv, tr.w_a
        self._d_safe = params.following.d_safe
        self._dd_lo, self._dd_hi = tr.dd_min / tr.S_DE, tr.dd_max / tr.S_DE
        self._dv_lo, self._dv_hi = tr.dv_min / tr.S_VE, tr.dv_max / tr.S_VE
        self.n = P + N_SLACK
        # Per-vehicle constraint coefficients on the host speed, order [lo, ld, ro, rd].
        self._thw = np.array([sf.thw_lo, sf.thw_ld, sf.thw_ro, sf.thw_rd])
        self._ttc = np.array([sf.ttc_lo, sf.ttc_ld, sf.ttc_ro, sf.ttc_rd])
        self._sign = np.array([1.0, 1.0, -1.0, -1.0])
        # Safety bound of family k (rows 0..7) = s_veh[veh[k]] + coef[k] * v_veh[veh[k]];
        # leaders' rows (0..3) are upper bounds, rear vehicles' rows (4..7) lower bounds.
        self._safe_veh = np.array([0, 0, 1, 1, 2, 2, 3, 3])
        self._safe_coef = np.array([0.0, sf.ttc_lo, 0.0, sf.ttc_ld,
                                    sf.thw_ro, sf.ttc_ro, sf.thw_rd, sf.ttc_rd])[:, None]
        self.A, self._Phi_rows = self._constraint_matrix()
        self._GsvT = np.hstack([self.G_s.T, self.G_v.T])  # f_U = 2 [G_s' G_v'] r
        # Leaders' safety slacks at full weight; rear, tracking and speed ones yield to them.
        self._slack_scale = np.array([1.0, 1.0, sf.secondary_slack_factor,
                                      sf.secondary_slack_factor, 1.0,
                                      sf.secondary_slack_factor, sf.secondary_slack_factor])
        self._f_slack = sf.w_slack_lin * self._slack_scale
        self._key: tuple[float, float] | None = None
        self._H0 = self.hessian(0.0, 0.0)
        self._lower0, self._upper0 = self._static_bounds()
        factory = backend_factory or (
            lambda H, A, lo, up, s: make_backend(s.backend, H, A, lo, up, s)
        )
        self._factory = factory
        self._backend: QpBackend = factory(self._H0, self.A, self._lower0, self._upper0,
                                           params.solver)
        self._plan: list[float] | None = None

    # --- construction-time assembly -------------------------------------------------------
    def _constraint_matrix(self) -> tuple[np.ndarray, np.ndarray]:
        """Constant rows (13 families x P) over z, and each row's free-response map of x0."""
        P, n = self.P, self.n
        Gs, Gv, Ps, Pv = self.G_s, self.G_v, self.Phi_s, self.Phi_v
        A = np.zeros((N_FAMILIES * P, n))
        Phi_rows = np.zeros((N_FAMILIES * P, 3))

        def put(fam: int, c_v: float, slack: int | None, sign: float) -> None:
            r = slice(fam * P, (fam + 1) * P)
            A[r, :P] = Gv if fam in _SPEED_ROWS else Gs + c_v * Gv
            Phi_rows[r] = Pv if fam in _SPEED_ROWS else Ps + c_v * Pv
            if slack is not None:
                A[r, P + slack] = sign

        th, tt = self._thw, self._ttc
        put(ROW_LO_THW, th[0], SLACK_LO, -1.0)
        put(ROW_LO_TTC, tt[0], SLACK_LO, -1.0)
        put(ROW_LD_THW, th[1], SLACK_LD, -1.0)
        put(ROW_LD_TTC, tt[1], SLACK_LD, -1.0)
        put(ROW_RO_THW, 0.0, SLACK_RO, 1.0)
        put(ROW_RO_TTC, tt[2], SLACK_RO, 1.0)
        put(ROW_RD_THW, 0.0, SLACK_RD, 1.0)
        put(ROW_RD_TTC, tt[3], SLACK_RD, 1.0)
        put(ROW_VSET, 0.0, SLACK_VSET, -1.0)
        put(ROW_TRK_HI, 0.0, SLACK_TRK, -1.0)
        put(ROW_TRK_LO, 0.0, SLACK_TRK, 1.0)
        put(ROW_V_HI, 0.0, SLACK_SPD, -1.0)
        put(ROW_V_LO, 0.0, SLACK_SPD, 1.0)
        r = slice(ROW_JERK * P, (ROW_JERK + 1) * P)
        A[r, :P] = np.eye(P) - np.eye(P, k=-1)  # u_k - u_{k-1}; row 0 is u_0 alone
        return A, Phi_rows

    def _static_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds with every optional row open: variable bounds first, then the rows."""
        P, m = self.P, N_FAMILIES * self.P
        lower = np.full(self.n + m, -INF)
        upper = np.full(self.n + m, INF)
        lower[:P], upper[:P] = self._a_min, self._a_max
        lower[P:self.n] = 0.0
        j = self.n + ROW_JERK * P
        lower[j:j + P], upper[j:j + P] = -self._du, self._du
        return lower, upper

    def hessian(self, lam_lo: float, lam_ld: float) -> np.ndarray:
        """H of 1/2 z'Hz for effective weights (absent leaders already at 0)."""
        P = self.P
        lam_s = lam_lo + lam_ld
        lam_v = lam_s + max(0.0, 1.0 - lam_s)
        H = np.zeros((self.n, self.n))
        H[:P, :P] = 2.0 * (self._w_dd * lam_s * (self.G_s.T @ self.G_s)
                           + self._w_dv * lam_v * (self.G_v.T @ self.G_v)
                           + self._w_a * np.eye(P))
        H[P:, P:] = 2.0 * self._params.safety.w_slack * np.diag(self._slack_scale)
        return H

    # --- per-step ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm start and the previous plan (back to the freshly built state)."""
        self._backend.reset()
        self._key = None
        self._plan = None

    def solve(self, req: MpcRequest) -> MpcResult:
        """One MPC step; solver trouble yields the shifted previous plan (``fallback``)."""
        u_prev = min(max(req.u_prev, self._a_min), self._a_max) if math.isfinite(
            req.u_prev) else 0.0
        try:
            f, lower, upper, key = self._assemble(req, u_prev)
        except ValueError as exc:
            return self._fallback(u_prev, f"invalid request: {exc}", 0, 0.0)
        H = None
        if key != self._key:  # exact comparison: H changes only with the weights
            H = self.hessian(*key)
            self._key = key
        t0 = time.perf_counter_ns()
        try:
            sol = self._backend.solve(f, lower, upper, H)
        except Exception as exc:  # a backend must not raise, but the loop must survive one
            dt = (time.perf_counter_ns() - t0) / 1000.0
            self._key = None
            return self._fallback(u_prev, f"backend error: {exc}", 0, dt)
        dt = (time.perf_counter_ns() - t0) / 1000.0
        if not sol.ok or sol.x is None:
            self._key = None  # hand H over again next time, whatever the failure left behind
            return self._fallback(u_prev, sol.status, sol.iterations, dt)
        plan = clip_plan(sol.x[:self.P], u_prev, self._a_min, self._a_max, self._du)
        self._plan = plan
        return MpcResult(a_des=plan[0], plan=tuple(plan), ok=True, fallback=False,
                         status=sol.status, iterations=sol.iterations, solve_time_us=dt)

    def problem(self, req: MpcRequest) -> QpProblem:
        """The QP this request poses (for inspection and tests; does not touch solver state).

        Raises ValueError on a non-finite request (``solve`` turns that into a fallback)."""
        u_prev = min(max(req.u_prev, self._a_min), self._a_max)
        f, lower, upper, key = self._assemble(req, u_prev)
        return QpProblem(H=self.hessian(*key), f=f, A=self.A, lower=lower, upper=upper)

    def _fallback(self, u_prev: float, status: str, iterations: int, dt: float) -> MpcResult:
        """Previous plan shifted by one (last repeated), or u_prev held, clipped."""
        prev = self._plan
        shifted = [*prev[1:], prev[-1]] if prev else [u_prev] * self.P
        plan = clip_plan(shifted, u_prev, self._a_min, self._a_max, self._du)
        self._plan = plan
        return MpcResult(a_des=plan[0], plan=tuple(plan), ok=False, fallback=True,
                         status=status, iterations=iterations, solve_time_us=dt)

    def _assemble(
        self, req: MpcRequest, u_prev: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float]]:
        """f, lower, upper for this request and the effective weights (the key of H)."""
        P, n = self.P, self.n
        vehicles = (req.lo, req.ld, req.ro, req.rd)
        present = [veh is not None for veh in vehicles]
        gaps, speeds, accels = [0.0] * 4, [0.0] * 4, [0.0] * 4
        for k, veh in enumerate(vehicles):
            if veh is not None:
                gaps[k], speeds[k], accels[k] = veh.gap_m, max(veh.speed_mps, 0.0), veh.accel_mps2
        scalars = (req.v_h, req.a_h, req.v_set, req.time_gap_s, req.lambda_lo, req.lambda_ld,
                   *gaps, *speeds, *accels)
        if not all(math.isfinite(x) for x in scalars):
            raise ValueError("non-finite value")
        v_h = max(req.v_h, 0.0)
        x0 = np.array([0.0, v_h, req.a_h])
        s_veh, v_veh = predict_vehicles(self._sign * np.array(gaps, dtype=float),
                                        np.array(speeds, dtype=float),
                                        np.array(accels, dtype=float), self._t)
        lam_lo = min(max(req.lambda_lo, 0.0), 1.0) if present[0] else 0.0
        lam_ld = min(max(req.lambda_ld, 0.0), 1.0) if present[1] else 0.0
        lam_s = lam_lo + lam_ld
        lam_cc = max(0.0, 1.0 - lam_s)
        d_des = req.time_gap_s * (v_h + self._T * req.a_h) + self._d_safe

        # Linear cost: f_U = 2 G_s' w_dd (lam_s s_free - ms) + 2 G_v' w_dv (lam_v v_free - mv).
        free = self._Phi_rows @ x0  # free response of every row
        s_free = free[ROW_TRK_HI * P:(ROW_TRK_HI + 1) * P]  # tracking rows: s alone
        v_free = free[ROW_V_HI * P:(ROW_V_HI + 1) * P]  # speed rows: v alone
        ms = lam_lo * (s_veh[0] - d_des) + lam_ld * (s_veh[1] - d_des)
        mv = lam_lo * v_veh[0] + lam_ld * v_veh[1] + lam_cc * req.v_set
        r = np.concatenate((self._w_dd * (lam_s * s_free - ms),
                            self._w_dv * ((lam_s + lam_cc) * v_free - mv)))
        f = np.concatenate((2.0 * (self._GsvT @ r), self._f_slack))

        lower = self._lower0.copy()
        upper = self._upper0.copy()
        rows_lo = lower[n:].reshape(N_FAMILIES, P)  # views into lower/upper
        rows_hi = upper[n:].reshape(N_FAMILIES, P)
        if req.safety and any(present):
            idx = self._safe_veh
            bound = s_veh[idx] + self._safe_coef * v_veh[idx]
            on = np.repeat(present, 2)[:, None]
            rows_hi[:4] = np.where(on[:4], bound[:4], INF)
            rows_lo[4:8] = np.where(on[4:], bound[4:], -INF)
        rows_hi[ROW_VSET] = req.v_set
        v_hi = rows_hi[ROW_V_HI]  # view: open unless a followed leader limits it
        v_lo = np.zeros(P)
        if req.tracking_limits:
            for k, lam in ((0, lam_lo), (1, lam_ld)):
                if lam > 0.0:
                    base = s_veh[k] - d_des
                    np.minimum(rows_hi[ROW_TRK_HI], base - self._dd_lo, out=rows_hi[ROW_TRK_HI])
                    np.maximum(rows_lo[ROW_TRK_LO], base - self._dd_hi, out=rows_lo[ROW_TRK_LO])
                    np.minimum(v_hi, v_veh[k] + self._dv_hi, out=v_hi)
                    np.maximum(v_lo, v_veh[k] + self._dv_lo, out=v_lo)
        rows_lo[ROW_V_LO] = v_lo
        # Shift the state rows by their free response. Open rows stay open: INF - x == INF in
        # floating point for any |x| < 1e13.
        m_state = ROW_JERK * P
        lower[n:n + m_state] -= free[:m_state]
        upper[n:n + m_state] -= free[:m_state]
        j = n + ROW_JERK * P
        lower[j] += u_prev
        upper[j] += u_prev

        return f, lower, upper, (lam_lo, lam_ld)
