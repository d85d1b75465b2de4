"""The LCACC model predictive controller (paper sections 3-7) as a condensed, softened QP.

Host model (eq. 3-5): x = [s, v, a], a lags a_x_des through K_g / (T_g s + 1); zero-order
hold at T. Prediction over P steps is condensed once: s = Phi_s x0 + G_s U, v = Phi_v x0 + G_v U.
Surrounding vehicles move with constant acceleration (eq. 7), a braking one stopping at v = 0.
Positions are gap-based, the host at s = 0 now: a leader at +gap, a rear vehicle at -gap.

Decision vector z = [u_0 .. u_{P-1}, e_0 .. e_6]: the inputs and one slack per constraint
family (Lo, Ld, Ro, Rd safety; set speed; tracking range in distance; speed range). Cost per
predicted step i = 1..P (eq. 9, 12), with d_des = tau (v_h + T a_h) + d_safe (eq. 6)::

    sum_l lambda_l (w_dd (s_l,i - s_i - d_des)^2 + w_dv (v_i - v_l,i)^2)
      + lambda_cc w_dv (v_i - v_ref,i)^2 + w_a u_{i-1}^2,  lambda_cc = max(0, 1 - sum_l lambda_l)
    + sum_k c_k (w_slack e_k^2 + w_slack_lin e_k)

with v_ref,i = max(v_set, v_h - recovery_decel t_i) (see constraint management below),
c_k = 1 for the leaders' safety slacks and the set speed, ``safety.secondary_slack_factor``
for the others (rear vehicles, tracking range, speed range), so a tailgater or a tracking wish
never pushes H into its leader or far beyond the set speed.

Rows, 14 families of P rows each (eq. 10, 11, 13), A constant, absent ones at +-INF:

- safety of a leader l (eq. 11, linear in the predicted host state, exact):
  s_i + THW_l v_i - e_l <= s_l,i  and  s_i + TTC_l v_i - e_l <= s_l,i + TTC_l v_l,i
- safety of a rear vehicle r: s_i + e_r >= s_r,i + THW_r v_r,i  and
  s_i + TTC_r v_i + e_r >= s_r,i + TTC_r v_r,i
- tracking range (eq. 10) of the followed leaders, the tightest of them:
  max_l(s_l,i - d_des - dd_max/S_DE) <= s_i (+-e_T) <= min_l(s_l,i - d_des - dd_min/S_DE)
- set speed, on the settled speed (the lag's a decays with T_g once the input is released):
  v_i + T_g a_i - e_S <= v_set + max(lambda_cc set_speed_margin, set_speed_margin_acc)
- speed range: max(0, v_l,i + dv_min/S_VE) <= v_i (+-e_V) <= min_l(v_l,i + dv_max/S_VE)
- jerk (hard): |u_k - u_{k-1}| <= j_max T with u_{-1} = u_prev; inputs a_min..a_max (hard).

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

Per step only f, lower and upper change, and they are linear in the request: :class:`StepMaps`
folds the free response, the vehicle predictions and every bound family into two precomputed
matrices, so a step is two matrix-vector products into preallocated buffers plus a few index
gathers (no loop over the horizon); H is rebuilt only when the effective weights change (exact
comparison). A vehicle stopping within the horizon (non-linear prediction) takes the same maps
over explicit trajectories.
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
    # this cycle's authority: (lowest, highest) a_x_des and the jerk limit; None: comfort.*
    a_bounds: tuple[float, float] | None = None
    jerk_mps3: float | None = None
    # constraint management of a leader's violated safety bound: comfortable (a cut-in) or,
    # False while a takeover request stands, as fast as the authority allows
    gentle_recovery: bool = True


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
        lo, hi = last - du_max, last + du_max
        lo, hi = (lo if lo > a_min else a_min), (hi if hi < a_max else a_max)
        u = float(u)
        last = lo if u < lo else (hi if u > hi else u)  # min/max calls cost more than this
        out.append(last)
    return out


# Per-step data vector d of the linear maps (no vehicle stops within the horizon).
D_VH, D_AH, D_VEH, D_VSET, D_DDES, D_UPREV, D_ONE = 0, 1, 2, 14, 15, 16, 17
N_D = 18
# Candidate bound families (P rows each): row bound minus the row's free response.
(C_LO_THW, C_LO_TTC, C_LD_THW, C_LD_TTC, C_RO_THW, C_RO_TTC, C_RD_THW, C_RD_TTC, C_VSET,
 C_TRK_HI_LO, C_TRK_HI_LD, C_TRK_LO_LO, C_TRK_LO_LD, C_V_HI_LO, C_V_HI_LD, C_V_LO_LO,
 C_V_LO_LD, C_V_LO_ZERO, C_JERK_HI, C_JERK_LO) = range(20)
N_CAND = 20
# Each candidate's row family (None: jerk, never managed) and side: +1 an upper bound
# (violated when the row exceeds it), -1 a lower bound.
_CAND_FAMILY: tuple[int | None, ...] = (
    ROW_LO_THW, ROW_LO_TTC, ROW_LD_THW, ROW_LD_TTC, ROW_RO_THW, ROW_RO_TTC, ROW_RD_THW,
    ROW_RD_TTC, ROW_VSET, ROW_TRK_HI, ROW_TRK_HI, ROW_TRK_LO, ROW_TRK_LO, ROW_V_HI, ROW_V_HI,
    ROW_V_LO, ROW_V_LO, ROW_V_LO, None, None)
_CAND_SIGN = (1, 1, 1, 1, -1, -1, -1, -1, 1, 1, 1, -1, -1, 1, 1, -1, -1, -1, 1, -1)
_SPEED_CANDS = frozenset((C_VSET, C_V_HI_LO, C_V_HI_LD, C_V_LO_LO, C_V_LO_LD, C_V_LO_ZERO))
# Weighted data of the linear cost: [lam_s v_h, lam_s a_h, lam_v v_h, lam_v a_h,
# lam_lo (s0, v0, a0)_lo, lam_ld (s0, v0, a0)_ld, lam_s d_des, lam_cc v_set].
N_DW = 12


class StepMaps:
    """Precomputed linear maps from one step's data to the QP's f and row bounds.

    Everything per step that is linear in the request is folded into two matrices built
    once: ``Y = M d`` gives every candidate row bound (bound minus free response), and
    ``f_U = K dw`` the linear cost, with ``d``/``dw`` short data vectors (18 and 12 floats).
    The bounds are then gathered from ``Y`` by per-pattern index arrays (absent rows point at
    a +-INF entry; the tracking and speed ranges of two followed leaders take the tighter
    candidate). A vehicle that stops within the horizon makes its trajectory non-linear in
    (s0, v0, a0): those steps use the same maps over the explicit trajectories instead.
    """

    def __init__(self, mpc: Mpc, Phi_rows: np.ndarray, Phi_rows0: np.ndarray) -> None:
        P = mpc.P
        t = mpc._t
        sf = mpc._params.safety
        M, L, layout = self._bound_map(mpc, t, Phi_rows)
        f_uprev, f_one = layout
        self.n_full = M.shape[1]
        # Constraint management (see Mpc): the candidates' values now (t = 0) and each one's
        # violation along the horizon under its comfortable recovery plan U_c = u_prev -/+
        # j_rec T (k+1), both linear in the data, built from the margin-free bounds.
        M0, L0, _ = self._bound_map(mpc, np.zeros(1), Phi_rows0)
        sign = np.array([_CAND_SIGN[c] for c in range(N_CAND)])
        # e0 = -sign * Y0: each candidate's violation now (> 0: violated).
        self.E0 = np.ascontiguousarray(-sign[:, None] * (M0 @ L0))
        self.sign = sign.astype(float)
        rates = [sf.recovery_decel_mps2 if c in _SPEED_CANDS else sf.recovery_rate_mps
                 for c in range(N_CAND)]
        self.rate_t = np.array(rates)[:, None] * t[None, :]  # (N_CAND, P): r_c t_i
        j_step = sf.recovery_jerk_mps3 * mpc._T
        ramp = np.arange(1.0, P + 1.0)
        M_hold = np.zeros_like(M)  # violation if u_prev is held: sg (A_c u_prev 1 - Y_c)
        M_rec = np.zeros_like(M)  # ... under U_c = u_prev 1 - sg j_rec T (k+1)
        for c in range(N_CAND):
            fam = _CAND_FAMILY[c]
            if fam is None:
                continue
            rows = slice(c * P, (c + 1) * P)
            A_c = mpc.A[fam * P:(fam + 1) * P, :P]
            sg = sign[c]
            M_hold[rows] = -sg * M[rows]
            M_hold[rows, f_uprev] += sg * A_c.sum(axis=1)
            M_rec[rows] = M_hold[rows]
            M_rec[rows, f_one] -= j_step * (A_c @ ramp)
        # [e_rec; e_hold] of every candidate, one product (over d, or the full data).
        self.M_rh_full = np.ascontiguousarray(np.vstack([M_rec, M_hold]))
        self.M_rh = np.ascontiguousarray(self.M_rh_full @ L)
        # Upper-side families (braking recovers them) get the first-input requirement.
        self.braking_side = np.array([_CAND_FAMILY[c] is not None and sign[c] > 0
                                      for c in range(N_CAND)])
        self.u0_step = j_step
        # Leaders' safety bounds that a cut-in violated: the comfortable recovery plan moves to
        # safety.recovery_brake_mps2 at the recovery jerk (braking or releasing) and stays, and
        # the violation may grow along it (a real emergency is the takeover request's, which
        # turns this off).
        self.gentle = np.array([c in (C_LO_THW, C_LO_TTC, C_LD_THW, C_LD_TTC)
                                for c in range(N_CAND)])
        self.gentle_idx = np.flatnonzero(self.gentle)
        self.A_gentle = np.stack([mpc.A[_CAND_FAMILY[c] * P:(_CAND_FAMILY[c] + 1) * P, :P]
                                  for c in self.gentle_idx])  # (4, P, P)
        self.reach = j_step * ramp
        self.brake_floor = -sf.recovery_brake_mps2
        self.M_full = M
        self.M = np.ascontiguousarray(M @ L)
        self.M_lin = np.ascontiguousarray(np.vstack([self.E0, self.M]))  # [e0; Y] in one product
        # CC speed target ramp: f_U -= lam_cc gv_ref max(0, v_h - v_set - a_rec t).
        self.gv_ref = 2.0 * mpc._w_dv * mpc.G_v.T
        self.ref_t = sf.recovery_decel_mps2 * t
        self.vset_rows = slice(C_VSET * P, (C_VSET + 1) * P)
        self.vset_margin = sf.set_speed_margin_mps
        self.vset_margin_acc = sf.set_speed_margin_acc_mps

        # Linear cost over the weighted full data [lam_s v_h, lam_s a_h, lam_v v_h, lam_v a_h,
        # lam_lo S_lo, lam_lo V_lo, lam_ld S_ld, lam_ld V_ld, lam_s d_des, lam_cc v_set]:
        # f_U = 2 G_s' w_dd (lam_s s_free - ms) + 2 G_v' w_dv (lam_v v_free - mv).
        gs = 2.0 * mpc._w_dd * mpc.G_s.T
        gv = 2.0 * mpc._w_dv * mpc.G_v.T
        K = np.zeros((P, 4 + 4 * P + 2))
        K[:, 0], K[:, 1] = gs @ mpc.Phi_s[:, 1], gs @ mpc.Phi_s[:, 2]
        K[:, 2], K[:, 3] = gv @ mpc.Phi_v[:, 1], gv @ mpc.Phi_v[:, 2]
        for k in range(2):
            K[:, 4 + 2 * k * P:4 + (2 * k + 1) * P] = -gs
            K[:, 4 + (2 * k + 1) * P:4 + (2 * k + 2) * P] = -gv
        K[:, -2] = gs.sum(axis=1)
        K[:, -1] = -gv.sum(axis=1)
        self.K_full = K

        Lf = np.zeros((K.shape[1], N_DW))
        Lf[:4, :4] = np.eye(4)
        for k in range(2):
            base = 4 + 2 * k * P
            Lf[base:base + P, 4 + 3 * k], Lf[base:base + P, 5 + 3 * k] = 1.0, t
            Lf[base:base + P, 6 + 3 * k] = 0.5 * t * t
            Lf[base + P:base + 2 * P, 5 + 3 * k], Lf[base + P:base + 2 * P, 6 + 3 * k] = 1.0, t
        Lf[-2, 10] = Lf[-1, 11] = 1.0
        self.K = np.ascontiguousarray(K @ Lf)
        self._P = P
        self._patterns: dict[tuple[bool, ...], tuple[np.ndarray, ...]] = {}

    @staticmethod
    def _bound_map(mpc: Mpc, t: np.ndarray, Phi_rows: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        """Candidate bounds (bound minus free response) at the times ``t`` as a matrix over
        the full data [v_h, a_h, S (4 len(t)), V (4 len(t)), v_set, d_des, u_prev, 1], the map
        L from the short data d to that full data (no vehicle stops), and the columns of
        u_prev and of the constant 1 in the full data."""
        P = len(t)
        fs, fv = 2, 2 + 4 * P
        f_vset, f_ddes, f_uprev, f_one = fv + 4 * P, fv + 4 * P + 1, fv + 4 * P + 2, fv + 4 * P + 3
        n_full = f_one + 1
        M = np.zeros((N_CAND * P, n_full))
        eye = np.eye(P)

        def blk(c: int) -> slice:
            return slice(c * P, (c + 1) * P)

        def s_of(k: int) -> slice:
            return slice(fs + k * P, fs + (k + 1) * P)

        def v_of(k: int) -> slice:
            return slice(fv + k * P, fv + (k + 1) * P)

        def minus_free(c: int, fam: int) -> None:
            rows = Phi_rows[fam * P:(fam + 1) * P]
            M[blk(c), 0] -= rows[:, 1]  # the host starts at s = 0: only v_h and a_h act
            M[blk(c), 1] -= rows[:, 2]

        sf = mpc._params.safety
        safety = ((C_LO_THW, ROW_LO_THW, 0, 0.0), (C_LO_TTC, ROW_LO_TTC, 0, sf.ttc_lo),
                  (C_LD_THW, ROW_LD_THW, 1, 0.0), (C_LD_TTC, ROW_LD_TTC, 1, sf.ttc_ld),
                  (C_RO_THW, ROW_RO_THW, 2, sf.thw_ro), (C_RO_TTC, ROW_RO_TTC, 2, sf.ttc_ro),
                  (C_RD_THW, ROW_RD_THW, 3, sf.thw_rd), (C_RD_TTC, ROW_RD_TTC, 3, sf.ttc_rd))
        for c, fam, k, coef in safety:  # s_k + coef v_k
            M[blk(c), s_of(k)] += eye
            M[blk(c), v_of(k)] += coef * eye
            minus_free(c, fam)
        M[blk(C_VSET), f_vset] = 1.0
        minus_free(C_VSET, ROW_VSET)
        for k, (c_hi, c_lo) in enumerate(((C_TRK_HI_LO, C_TRK_LO_LO), (C_TRK_HI_LD, C_TRK_LO_LD))):
            for c, fam, off in ((c_hi, ROW_TRK_HI, mpc._dd_lo), (c_lo, ROW_TRK_LO, mpc._dd_hi)):
                M[blk(c), s_of(k)] += eye  # s_k - d_des - dd
                M[blk(c), f_ddes] = -1.0
                M[blk(c), f_one] = -off
                minus_free(c, fam)
        for k, (c_hi, c_lo) in enumerate(((C_V_HI_LO, C_V_LO_LO), (C_V_HI_LD, C_V_LO_LD))):
            for c, fam, off in ((c_hi, ROW_V_HI, mpc._dv_hi), (c_lo, ROW_V_LO, mpc._dv_lo)):
                M[blk(c), v_of(k)] += eye  # v_k + dv
                M[blk(c), f_one] = off
                minus_free(c, fam)
        minus_free(C_V_LO_ZERO, ROW_V_LO)  # v >= 0
        M[blk(C_JERK_HI), f_one] = mpc._du
        M[blk(C_JERK_LO), f_one] = -mpc._du
        M[C_JERK_HI * P, f_uprev] = M[C_JERK_LO * P, f_uprev] = 1.0  # u_0 - u_prev

        # Trajectories linear in (s0, v0, a0) while no vehicle stops: S = s0 + t v0 + t^2/2 a0.
        L = np.zeros((n_full, N_D))
        L[0, D_VH] = L[1, D_AH] = 1.0
        for k in range(4):
            j = D_VEH + 3 * k
            L[s_of(k), j], L[s_of(k), j + 1], L[s_of(k), j + 2] = 1.0, t, 0.5 * t * t
            L[v_of(k), j + 1], L[v_of(k), j + 2] = 1.0, t
        L[f_vset, D_VSET] = L[f_ddes, D_DDES] = L[f_uprev, D_UPREV] = L[f_one, D_ONE] = 1.0
        return M, L, (f_uprev, f_one)

    def indices(self, key: tuple[bool, ...]) -> tuple[np.ndarray, ...]:
        """Gather indices (upper: 2 candidates, lower: 3) into ``[Y, +INF, -INF]`` for a
        pattern (Lo, Ld, Ro, Rd constrained; Lo, Ld followed with tracking limits), and the
        mask of the candidates in use that constraint management may relax."""
        got = self._patterns.get(key)
        if got is None:
            got = self._patterns[key] = self._build_indices(*key)
        return got

    def _build_indices(self, c_lo: bool, c_ld: bool, c_ro: bool, c_rd: bool, f_lo: bool,
                       f_ld: bool) -> tuple[np.ndarray, ...]:
        P = self._P
        pos_inf, neg_inf = N_CAND * P, N_CAND * P + 1
        up: list[list[int | None]] = [[None] for _ in range(N_FAMILIES)]
        lo: list[list[int | None]] = [[None] for _ in range(N_FAMILIES)]
        for on, fams in ((c_lo, ((ROW_LO_THW, C_LO_THW), (ROW_LO_TTC, C_LO_TTC))),
                         (c_ld, ((ROW_LD_THW, C_LD_THW), (ROW_LD_TTC, C_LD_TTC)))):
            for fam, c in fams:
                up[fam] = [c if on else None]
        for on, fams in ((c_ro, ((ROW_RO_THW, C_RO_THW), (ROW_RO_TTC, C_RO_TTC))),
                         (c_rd, ((ROW_RD_THW, C_RD_THW), (ROW_RD_TTC, C_RD_TTC)))):
            for fam, c in fams:
                lo[fam] = [c if on else None]
        up[ROW_VSET] = [C_VSET]
        followed = [k for k, on in enumerate((f_lo, f_ld)) if on]
        if followed:
            up[ROW_TRK_HI] = [(C_TRK_HI_LO, C_TRK_HI_LD)[k] for k in followed]
            lo[ROW_TRK_LO] = [(C_TRK_LO_LO, C_TRK_LO_LD)[k] for k in followed]
            up[ROW_V_HI] = [(C_V_HI_LO, C_V_HI_LD)[k] for k in followed]
        lo[ROW_V_LO] = [C_V_LO_ZERO] + [(C_V_LO_LO, C_V_LO_LD)[k] for k in followed]
        up[ROW_JERK], lo[ROW_JERK] = [C_JERK_HI], [C_JERK_LO]

        def gather(fams: list[list[int | None]], count: int, open_end: int) -> list[np.ndarray]:
            out = []
            for j in range(count):
                idx = np.empty(N_FAMILIES * P, dtype=np.intp)
                for fam, cands in enumerate(fams):
                    c = cands[min(j, len(cands) - 1)]  # repeat the last: min/max unchanged
                    rows = slice(fam * P, (fam + 1) * P)
                    idx[rows] = open_end if c is None else c * P + np.arange(P)
                out.append(idx)
            return out

        used = np.zeros(N_CAND, dtype=bool)  # candidates in use, jerk excluded (never managed)
        for cands in (*up, *lo):
            used[[c for c in cands if c is not None and _CAND_FAMILY[c] is not None]] = True
        return (*gather(up, 2, pos_inf), *gather(lo, 3, neg_inf), used)


class Mpc:
    """The dual-target MPC: build once, then :meth:`solve` each cycle; never raises."""

    def __init__(self, params: Params, *, backend_factory: BackendFactory | None = None) -> None:
        self._params = params
        T, P = params.timing.T, params.timing.P
        pt, tr, sf, cf = params.powertrain, params.tracking, params.safety, params.comfort
        self.P = P
        self.Ad, self.Bd = discretise(pt.K_g, pt.T_g, T)
        Phi, Gamma = condense(self.Ad, self.Bd, P)
        self.Phi_s, self.Phi_v, self.Phi_a = Phi[0::3], Phi[1::3], Phi[2::3]
        self.G_s, self.G_v, self.G_a = Gamma[0::3], Gamma[1::3], Gamma[2::3]
        self._T_g = pt.T_g  # released input: a decays with T_g, so v settles at v + T_g a
        self._t = T * np.arange(1, P + 1)
        self._t_end = float(self._t[-1])
        self._T = T
        self._a_min, self._a_max = cf.a_min, cf.a_max
        self._du = cf.j_max * T
        self._w_dd, self._w_dv, self._w_a = tr.w_dd, tr.w_dv, tr.w_a
        self._d_safe = params.following.d_safe
        self._close_cap = tr.max_close_error_m
        self._dd_lo, self._dd_hi = tr.dd_min / tr.S_DE, tr.dd_max / tr.S_DE
        self._dv_lo, self._dv_hi = tr.dv_min / tr.S_VE, tr.dv_max / tr.S_VE
        self.n = P + N_SLACK
        # Per-vehicle constraint coefficients on the host speed, order [lo, ld, ro, rd].
        self._thw = np.array([sf.thw_lo, sf.thw_ld, sf.thw_ro, sf.thw_rd])
        self._ttc = np.array([sf.ttc_lo, sf.ttc_ld, sf.ttc_ro, sf.ttc_rd])
        self._sign = (1.0, 1.0, -1.0, -1.0)
        self.A, Phi_rows, Phi_rows0 = self._constraint_matrix()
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
        self._maps = StepMaps(self, Phi_rows, Phi_rows0)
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
        self._ramp = np.arange(1.0, P + 1.0)
        self._rbuf = np.empty(P)
        self._limits(MpcRequest(0.0, 0.0, 0.0, 0.0, 1.0, None, None, None, None, 0.0, 0.0,
                                False))
        m = N_FAMILIES * P
        self._tmp = (np.empty(m), np.empty(m))
        self._f = np.zeros(n)
        self._f[P:] = sf.w_slack_lin * self._slack_scale
        self._lower0, self._upper0 = self._static_bounds()
        self._lower = self._lower0.copy()
        self._upper = self._upper0.copy()
        self._lower_rows, self._upper_rows = self._lower[n:], self._upper[n:]  # views
        self._key: tuple[float, float] | None = None
        self._H0 = self.hessian(0.0, 0.0)
        factory = backend_factory or (
            lambda H, A, lo, up, s: make_backend(s.backend, H, A, lo, up, s)
        )
        self._factory = factory
        self._backend: QpBackend = factory(self._H0, self.A, self._lower0, self._upper0,
                                           params.solver)
        self._plan: list[float] | None = None

    # --- construction-time assembly -------------------------------------------------------
    def _constraint_matrix(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Constant rows (14 families x P) over z, each row's free-response map of x0, and
        each family's row map at t = 0 (of x0 itself)."""
        P, n = self.P, self.n
        Gs, Gv, Ps, Pv = self.G_s, self.G_v, self.Phi_s, self.Phi_v
        A = np.zeros((N_FAMILIES * P, n))
        Phi_rows = np.zeros((N_FAMILIES * P, 3))
        Phi_rows0 = np.zeros((N_FAMILIES, 3))  # the same rows at t = 0: x0 itself
        s0, v0 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])

        tg, a0 = self._T_g, np.array([0.0, 0.0, 1.0])

        def put(fam: int, c_v: float, slack: int | None, sign: float) -> None:
            r = slice(fam * P, (fam + 1) * P)
            if fam == ROW_VSET:  # the settled speed v + T_g a: anticipates the lag beyond P
                A[r, :P] = Gv + tg * self.G_a
                Phi_rows[r] = Pv + tg * self.Phi_a
                Phi_rows0[fam] = v0 + tg * a0
            else:
                A[r, :P] = Gv if fam in _SPEED_ROWS else Gs + c_v * Gv
                Phi_rows[r] = Pv if fam in _SPEED_ROWS else Ps + c_v * Pv
                Phi_rows0[fam] = v0 if fam in _SPEED_ROWS else s0 + c_v * v0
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
        return A, Phi_rows, Phi_rows0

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
        """H of 1/2 z'Hz for effective weights (absent leaders already at 0); a new array."""
        lam_s = lam_lo + lam_ld
        lam_v = lam_s + max(0.0, 1.0 - lam_s)
        return self._H_c + lam_s * self._H_s + lam_v * self._H_v

    # --- per-step ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm start and the previous plan (back to the freshly built state)."""
        self._backend.reset()
        self._key = None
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
        t0 = time.perf_counter_ns()
        try:
            sol = self._backend.solve(self._f, self._lower, self._upper, H)
        except Exception as exc:  # a backend must not raise, but the loop must survive one
            dt = (time.perf_counter_ns() - t0) / 1000.0
            self._key = None
            return self._fallback(u_prev, f"backend error: {exc}", 0, dt)
        dt = (time.perf_counter_ns() - t0) / 1000.0
        if not sol.ok or sol.x is None:
            self._key = None  # hand H over again next time, whatever the failure left behind
            return self._fallback(u_prev, sol.status, sol.iterations, dt)
        plan = clip_plan(sol.x[:self.P].tolist(), u_prev, self._lo_outer, self._hi_outer,
                         self._du_step)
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
        plan = clip_plan(shifted, u_prev, self._lo_outer, self._hi_outer, self._du_step)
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

    def _write_input_bounds(self, u_prev: float) -> None:
        """a_lo <= u_k <= a_hi and |u_k - u_k-1| <= du; a u_prev outside the bounds (the
        authority just shrank) may return to them at the jerk limit, no faster."""
        du, ramp = self._du_step, self._ramp
        lo, up = self._lower, self._upper
        np.multiply(ramp, du, out=self._rbuf)
        np.add(self._rbuf, u_prev, out=lo[:self.P])
        np.minimum(lo[:self.P], self._a_lo, out=lo[:self.P])
        np.subtract(u_prev, self._rbuf, out=up[:self.P])
        np.maximum(up[:self.P], self._a_hi, out=up[:self.P])

    def _write_jerk_rows(self, u_prev: float) -> None:
        """|u_k - u_k-1| <= du with u_-1 = u_prev (this cycle's jerk limit)."""
        du, j = self._du_step, self.n + ROW_JERK * self.P
        self._lower[j:j + self.P], self._upper[j:j + self.P] = -du, du
        self._lower[j] += u_prev
        self._upper[j] += u_prev

    def _assemble(self, req: MpcRequest, u_prev: float) -> tuple[float, float]:
        """Write f, lower, upper of this request into the step buffers; return the effective
        weights (the key of H). Two matrix-vector products and a few gathers."""
        vehicles = (req.lo, req.ld, req.ro, req.rd)
        d = [max(req.v_h, 0.0), req.a_h]
        stops = False
        for sign, veh in zip(self._sign, vehicles, strict=True):
            if veh is None:
                d += (0.0, 0.0, 0.0)
                continue
            v0, a0 = max(veh.speed_mps, 0.0), veh.accel_mps2
            d += (sign * veh.gap_m, v0, a0)
            stops = stops or (a0 < 0.0 and v0 < -a0 * self._t_end)
        v_h, a_h = d[0], req.a_h
        if not math.isfinite(sum(d) + req.v_h + req.lambda_lo + req.lambda_ld):
            raise ValueError("non-finite value")
        lo_on, ld_on = req.lo is not None, req.ld is not None
        lam_lo = min(max(req.lambda_lo, 0.0), 1.0) if lo_on else 0.0
        lam_ld = min(max(req.lambda_ld, 0.0), 1.0) if ld_on else 0.0
        # eq. 6 with ISO 15622's time gap (clearance / speed); the shortfall the tracking term
        # sees is capped, so a short gap opens gradually instead of all at once
        d_des = max(req.time_gap_s * (v_h + self._T * a_h), self._d_safe)
        gaps = [veh.gap_m for veh, lam in ((req.lo, lam_lo), (req.ld, lam_ld))
                if veh is not None and lam > 0.0]
        if gaps:
            d_des = min(d_des, min(gaps) + self._close_cap)
        d += (req.v_set, d_des, u_prev, 1.0)
        if not math.isfinite(d_des):
            raise ValueError("non-finite value")
        self._write_input_bounds(u_prev)
        lam_s = lam_lo + lam_ld
        lam_cc = max(0.0, 1.0 - lam_s)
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
            np.dot(maps.M_lin, self._d, out=self._ybig[:-2])
            np.dot(maps.K, self._dw, out=f_u)
        else:
            full = self._assemble_explicit(d, lam_lo, lam_ld, lam_s, lam_v, lam_cc)
        if lam_cc > 0.0 and v_h > req.v_set:  # CC target: down to v_set at recovery_decel
            rho = v_h - req.v_set - maps.ref_t
            np.maximum(rho, 0.0, out=rho)
            f_u -= lam_cc * (maps.gv_ref @ rho)
        safety, trk = req.safety, req.tracking_limits
        iu1, iu2, jl1, jl2, jl3, used = maps.indices((
            safety and lo_on, safety and ld_on, safety and req.ro is not None,
            safety and req.rd is not None, trk and lam_lo > 0.0, trk and lam_ld > 0.0))
        # the bound sits above v_set: most where v_set is the target (CC), a little while
        # following (safety.set_speed_margin_acc_mps)
        margin = max(lam_cc * maps.vset_margin, maps.vset_margin_acc)
        self._manage(used, full, u_prev, margin)
        if margin > 0.0:
            y[maps.vset_rows] += margin
        t1, t2 = self._tmp
        y.take(iu1, out=t1)  # ndarray methods: no Python-level dispatch wrapper
        y.take(iu2, out=t2)
        np.minimum(t1, t2, out=self._upper_rows)
        y.take(jl1, out=t1)
        y.take(jl2, out=t2)
        np.maximum(t1, t2, out=t1)
        y.take(jl3, out=t2)
        np.maximum(t1, t2, out=self._lower_rows)
        self._write_jerk_rows(u_prev)
        return (lam_lo, lam_ld)

    def _manage(self, used: np.ndarray, full: np.ndarray | None, u_prev: float,
                margin: float) -> None:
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
        s_veh, v_veh = predict_vehicles(s0, v0, a0, self._t)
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
