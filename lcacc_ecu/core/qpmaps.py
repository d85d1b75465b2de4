"""The QP's constant rows and the precomputed linear maps of one MPC step.

Rows, 14 families of P rows each (eq. 10, 11, 13), A constant, absent ones at +-INF
(:func:`row_families`); z = [u_0 .. u_{P-1}, e_0 .. e_6] as in :mod:`lcacc_ecu.core.mpc`:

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

Per step only f, lower and upper change, and they are linear in the request: :class:`StepMaps`
folds the free response, the vehicle predictions and every bound family into two precomputed
matrices, so a step is two matrix-vector products into preallocated buffers plus a few index
gathers (no loop over the horizon). The bounds are candidates: each row family's bound minus
the row's free response, per vehicle where two followed leaders give two (the tighter one is
gathered). A vehicle stopping within the horizon (non-linear prediction) takes the same maps
over explicit trajectories. The maps are built from a :class:`MapInputs` value (the condensed
host model, the rows, the weights and the management parameters); they never change after.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from lcacc_ecu.core.hostmodel import Horizon, accel_response
from lcacc_ecu.core.params import Safety
from lcacc_ecu.core.qp import INF

N_SLACK = 7
SLACK_LO, SLACK_LD, SLACK_RO, SLACK_RD, SLACK_VSET, SLACK_TRK, SLACK_SPD = range(N_SLACK)
# Row families, each P rows, in this order.
(ROW_LO_THW, ROW_LO_TTC, ROW_LD_THW, ROW_LD_TTC, ROW_RO_THW, ROW_RO_TTC, ROW_RD_THW,
 ROW_RD_TTC, ROW_VSET, ROW_TRK_HI, ROW_TRK_LO, ROW_V_HI, ROW_V_LO, ROW_JERK) = range(14)
N_FAMILIES = 14
_SPEED_ROWS = (ROW_VSET, ROW_V_HI, ROW_V_LO)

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


def _candidates(pair: tuple[int, int], followed: list[int]) -> list[int | None]:
    """The candidates of ``pair`` (Lo's, Ld's) for the followed targets."""
    return [pair[k] for k in followed]


def _family(candidate: int) -> int:
    """The family row of a candidate that has one (a bound, not the open end)."""
    family = _CAND_FAMILY[candidate]
    assert family is not None, f"candidate {candidate} has no family"
    return family


_CAND_SIGN = (1, 1, 1, 1, -1, -1, -1, -1, 1, 1, 1, -1, -1, 1, 1, -1, -1, -1, 1, -1)
_SPEED_CANDS = frozenset((C_VSET, C_V_HI_LO, C_V_HI_LD, C_V_LO_LO, C_V_LO_LD, C_V_LO_ZERO))
# Bounds over the paper's P steps only, open over a coarse tail: the driver's tracking and
# speed ranges around a followed leader (eq. 10) - over seconds they are a wish for where the
# gap should be long after now, which braked a close cut-in at 3.9 m/s^2 to be inside the
# range 3 s later (the cost already pulls the gap there) - and the rear vehicles' safety
# (eq. 11): a driver behind reacts to H, and extrapolating one for seconds pushed H forward in
# 1.2 s pulses of up to 1.7 m/s^2 during a lane change. The leaders' safety spans the tail.
_FINE_ONLY = (C_TRK_HI_LO, C_TRK_HI_LD, C_TRK_LO_LO, C_TRK_LO_LD, C_V_HI_LO, C_V_HI_LD,
              C_V_LO_LO, C_V_LO_LD, C_RO_THW, C_RO_TTC, C_RD_THW, C_RD_TTC)
# Weighted data of the linear cost: [lam_s v_h, lam_s a_h, lam_v v_h, lam_v a_h,
# lam_lo (s0, v0, a0)_lo, lam_ld (s0, v0, a0)_ld, lam_s d_des, lam_cc v_set].
N_DW = 12


def row_families(hz: Horizon, thw: np.ndarray, ttc: np.ndarray, n: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constant rows (14 families x P) over z (``n`` columns), each row's free-response map of
    x0, and each family's row map at t = 0 (of x0 itself). ``thw``/``ttc``: the vehicles'
    constraint coefficients on the host speed, order [lo, ld, ro, rd]."""
    P = hz.P
    Gs, Gv, Ps, Pv = hz.G_s, hz.G_v, hz.Phi_s, hz.Phi_v
    A = np.zeros((N_FAMILIES * P, n))
    Phi_rows = np.zeros((N_FAMILIES * P, 3))
    Phi_rows0 = np.zeros((N_FAMILIES, 3))  # the same rows at t = 0: x0 itself
    s0, v0 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    tg, a0 = hz.T_g, np.array([0.0, 0.0, 1.0])

    def put(fam: int, c_v: float, slack: int | None, sign: float) -> None:
        r = slice(fam * P, (fam + 1) * P)
        if fam == ROW_VSET:  # the settled speed v + T_g a: anticipates the lag beyond P
            A[r, :P] = Gv + tg * hz.G_a
            Phi_rows[r] = Pv + tg * hz.Phi_a
            Phi_rows0[fam] = v0 + tg * a0
        else:
            A[r, :P] = Gv if fam in _SPEED_ROWS else Gs + c_v * Gv
            Phi_rows[r] = Pv if fam in _SPEED_ROWS else Ps + c_v * Pv
            Phi_rows0[fam] = v0 if fam in _SPEED_ROWS else s0 + c_v * v0
        if slack is not None:
            A[r, P + slack] = sign

    put(ROW_LO_THW, thw[0], SLACK_LO, -1.0)
    put(ROW_LO_TTC, ttc[0], SLACK_LO, -1.0)
    put(ROW_LD_THW, thw[1], SLACK_LD, -1.0)
    put(ROW_LD_TTC, ttc[1], SLACK_LD, -1.0)
    put(ROW_RO_THW, 0.0, SLACK_RO, 1.0)
    put(ROW_RO_TTC, ttc[2], SLACK_RO, 1.0)
    put(ROW_RD_THW, 0.0, SLACK_RD, 1.0)
    put(ROW_RD_TTC, ttc[3], SLACK_RD, 1.0)
    put(ROW_VSET, 0.0, SLACK_VSET, -1.0)
    put(ROW_TRK_HI, 0.0, SLACK_TRK, -1.0)
    put(ROW_TRK_LO, 0.0, SLACK_TRK, 1.0)
    put(ROW_V_HI, 0.0, SLACK_SPD, -1.0)
    put(ROW_V_LO, 0.0, SLACK_SPD, 1.0)
    r = slice(ROW_JERK * P, (ROW_JERK + 1) * P)
    A[r, :P] = np.eye(P) - np.eye(P, k=-1)  # u_k - u_{k-1}; row 0 is u_0 alone
    return A, Phi_rows, Phi_rows0


@dataclass(frozen=True, eq=False)
class MapInputs:
    """What :class:`StepMaps` is built from (by :class:`~lcacc_ecu.core.mpc.Mpc`): the
    condensed host model, the constant rows of :func:`row_families`, the tracking weights and
    ranges, the comfort jerk step and the safety/management parameters."""

    horizon: Horizon
    A: np.ndarray  # the constraint rows (N_FAMILIES P) x n
    Phi_rows: np.ndarray  # each row's free-response map of x0, (N_FAMILIES P) x 3
    Phi_rows0: np.ndarray  # each family's row map at t = 0, N_FAMILIES x 3
    safety: Safety
    w_dd: float  # tracking weights (eq. 9)
    w_dv: float
    dd_lo: float  # tracking range in distance: dd_min / S_DE, dd_max / S_DE (eq. 10)
    dd_hi: float
    dv_lo: float  # speed range: dv_min / S_VE, dv_max / S_VE
    dv_hi: float
    du: float  # comfort jerk limit per period, j_max T (a tail step's is that x its periods)
    fine_steps: int  # the first steps of one period (timing.P); beyond them the coarse tail
    close_rate: float  # tracking.close_rate_mps: the seen shortfall's growth along the horizon
    accel_tau: float  # timing.accel_tau_s: the vehicles' acceleration decay (0: constant)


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

    def __init__(self, src: MapInputs) -> None:
        hz = src.horizon
        P = hz.P
        t = hz.t
        sf = src.safety
        M, L, layout = self._bound_map(src, t, src.Phi_rows)
        f_uprev, f_one = layout
        self.n_full = M.shape[1]
        # Constraint management (Mpc._manage): the candidates' values now (t = 0) and each one's
        # violation along the horizon under its comfortable recovery plan U_c = u_prev -/+
        # j_rec T (k+1), both linear in the data, built from the margin-free bounds.
        M0, L0, _ = self._bound_map(src, np.zeros(1), src.Phi_rows0)
        sign = np.array([_CAND_SIGN[c] for c in range(N_CAND)])
        # e0 = -sign * Y0: each candidate's violation now (> 0: violated).
        self.E0 = np.ascontiguousarray(-sign[:, None] * (M0 @ L0))
        self.sign = sign.astype(float)
        rates = [sf.recovery_decel_mps2 if c in _SPEED_CANDS else sf.recovery_rate_mps
                 for c in range(N_CAND)]
        self.rate_t = np.array(rates)[:, None] * t[None, :]  # (N_CAND, P): r_c t_i
        j_step = sf.recovery_jerk_mps3 * hz.T
        ramp = np.cumsum(hz.jerk_steps)  # periods from now to each input
        M_hold = np.zeros_like(M)  # violation if u_prev is held: sg (A_c u_prev 1 - Y_c)
        M_rec = np.zeros_like(M)  # ... under U_c = u_prev 1 - sg j_rec T (k+1)
        for c in range(N_CAND):
            fam = _CAND_FAMILY[c]
            if fam is None:
                continue
            rows = slice(c * P, (c + 1) * P)
            A_c = src.A[fam * P:(fam + 1) * P, :P]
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
        self.A_gentle = np.stack([src.A[_family(int(c)) * P:(_family(int(c)) + 1) * P, :P]
                                  for c in self.gentle_idx])  # (4, P, P)
        self.reach = j_step * ramp
        self.brake_floor = -sf.recovery_brake_mps2
        self.M_full = M
        self.M = np.ascontiguousarray(M @ L)
        self.M_lin = np.ascontiguousarray(np.vstack([self.E0, self.M]))  # [e0; Y] in one product
        # CC speed target ramp: f_U -= lam_cc gv_ref max(0, v_h - v_set - a_rec t).
        self.gv_ref = 2.0 * src.w_dv * hz.G_v.T
        self.ref_t = sf.recovery_decel_mps2 * t
        self.vset_rows = slice(C_VSET * P, (C_VSET + 1) * P)
        self.vset_margin = sf.set_speed_margin_mps
        self.vset_margin_acc = sf.set_speed_margin_acc_mps

        # Linear cost over the weighted full data [lam_s v_h, lam_s a_h, lam_v v_h, lam_v a_h,
        # lam_lo S_lo, lam_lo V_lo, lam_ld S_ld, lam_ld V_ld, lam_s d_des, lam_cc v_set]:
        # f_U = 2 G_s' w_dd (lam_s s_free - ms) + 2 G_v' w_dv (lam_v v_free - mv).
        gs = 2.0 * src.w_dd * hz.G_s.T
        gv = 2.0 * src.w_dv * hz.G_v.T
        # reference gap ramp: f_U += lam_s gs_ref min(shortfall beyond the cap, close_rate t)
        self.gs_ref = gs
        self.close_t = src.close_rate * t
        K = np.zeros((P, 4 + 4 * P + 2))
        K[:, 0], K[:, 1] = gs @ hz.Phi_s[:, 1], gs @ hz.Phi_s[:, 2]
        K[:, 2], K[:, 3] = gv @ hz.Phi_v[:, 1], gv @ hz.Phi_v[:, 2]
        for k in range(2):
            K[:, 4 + 2 * k * P:4 + (2 * k + 1) * P] = -gs
            K[:, 4 + (2 * k + 1) * P:4 + (2 * k + 2) * P] = -gv
        K[:, -2] = gs.sum(axis=1)
        K[:, -1] = -gv.sum(axis=1)
        self.K_full = K

        g_a, h_a = accel_response(t, src.accel_tau)
        Lf = np.zeros((K.shape[1], N_DW))
        Lf[:4, :4] = np.eye(4)
        for k in range(2):
            base = 4 + 2 * k * P
            Lf[base:base + P, 4 + 3 * k], Lf[base:base + P, 5 + 3 * k] = 1.0, t
            Lf[base:base + P, 6 + 3 * k] = g_a
            Lf[base + P:base + 2 * P, 5 + 3 * k], Lf[base + P:base + 2 * P, 6 + 3 * k] = 1.0, h_a
        Lf[-2, 10] = Lf[-1, 11] = 1.0
        self.K = np.ascontiguousarray(K @ Lf)
        self._P = P

    @staticmethod
    def _bound_map(src: MapInputs, t: np.ndarray, Phi_rows: np.ndarray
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

        sf = src.safety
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
            for c, fam, off in ((c_hi, ROW_TRK_HI, src.dd_lo), (c_lo, ROW_TRK_LO, src.dd_hi)):
                M[blk(c), s_of(k)] += eye  # s_k - d_des - dd
                M[blk(c), f_ddes] = -1.0
                M[blk(c), f_one] = -off
                minus_free(c, fam)
        for k, (c_hi, c_lo) in enumerate(((C_V_HI_LO, C_V_LO_LO), (C_V_HI_LD, C_V_LO_LD))):
            for c, fam, off in ((c_hi, ROW_V_HI, src.dv_hi), (c_lo, ROW_V_LO, src.dv_lo)):
                M[blk(c), v_of(k)] += eye  # v_k + dv
                M[blk(c), f_one] = off
                minus_free(c, fam)
        minus_free(C_V_LO_ZERO, ROW_V_LO)  # v >= 0
        steps = src.horizon.jerk_steps if P == src.horizon.P else np.ones(P)
        M[blk(C_JERK_HI), f_one] = src.du * steps
        M[blk(C_JERK_LO), f_one] = -src.du * steps
        M[C_JERK_HI * P, f_uprev] = M[C_JERK_LO * P, f_uprev] = 1.0  # u_0 - u_prev

        # Trajectories linear in (s0, v0, a0) while no vehicle stops: S = s0 + t v0 + g(t) a0,
        # V = v0 + h(t) a0 (constant acceleration: g = t^2/2, h = t).
        g_a, h_a = accel_response(t, src.accel_tau)
        L = np.zeros((n_full, N_D))
        L[0, D_VH] = L[1, D_AH] = 1.0
        for k in range(4):
            j = D_VEH + 3 * k
            L[s_of(k), j], L[s_of(k), j + 1], L[s_of(k), j + 2] = 1.0, t, g_a
            L[v_of(k), j + 1], L[v_of(k), j + 2] = 1.0, h_a
        L[f_vset, D_VSET] = L[f_ddes, D_DDES] = L[f_uprev, D_UPREV] = L[f_one, D_ONE] = 1.0
        fine = src.fine_steps
        if fine < P:  # the driver's ranges (eq. 10) span the paper's horizon, not the tail
            for c in _FINE_ONLY:
                rows = slice(c * P + fine, (c + 1) * P)
                M[rows] = 0.0
                M[rows, f_one] = _CAND_SIGN[c] * INF  # open: never binding, never violated
        return M, L, (f_uprev, f_one)

    def indices(self, key: tuple[bool, ...]) -> tuple[np.ndarray, ...]:
        """Gather indices into ``[Y, +INF, -INF]`` for a pattern (Lo, Ld, Ro, Rd
        constrained; Lo, Ld followed with tracking limits): the upper bounds' 2 candidates and
        the lower bounds' 3, one row each, and the mask of the candidates in use that
        constraint management may relax. They depend on the horizon length only: shared by
        every MPC of that length, read-only."""
        return pattern_indices(self._P, *key)


PATTERNS = tuple(tuple(bool(k >> b & 1) for b in range(6)) for k in range(64))


@functools.cache
def pattern_indices(P: int, c_lo: bool, c_ld: bool, c_ro: bool, c_rd: bool, f_lo: bool,
                    f_ld: bool) -> tuple[np.ndarray, ...]:
    """:meth:`StepMaps.indices` of one pattern for a horizon of ``P`` rows (built once per
    process: :func:`build_all_patterns` does it before a real-time loop)."""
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
        up[ROW_TRK_HI] = _candidates((C_TRK_HI_LO, C_TRK_HI_LD), followed)
        lo[ROW_TRK_LO] = _candidates((C_TRK_LO_LO, C_TRK_LO_LD), followed)
        up[ROW_V_HI] = _candidates((C_V_HI_LO, C_V_HI_LD), followed)
    lo[ROW_V_LO] = [C_V_LO_ZERO, *_candidates((C_V_LO_LO, C_V_LO_LD), followed)]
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
    out = (np.stack(gather(up, 2, pos_inf)), np.stack(gather(lo, 3, neg_inf)), used)
    for a in out:  # shared by every MPC: nobody may write into them
        a.flags.writeable = False
    return out


def build_all_patterns(P: int) -> int:
    """Every pattern's indices for horizon ``P`` now (64; ~0.3 ms each on first use)."""
    for key in PATTERNS:
        pattern_indices(P, *key)
    return len(PATTERNS)
