"""The OSQP backend (ADMM, for comparison with DAQP), apart so that only a run that uses it
imports osqp and scipy.sparse (:func:`lcacc_ecu.core.qp.make_backend` imports this module)."""

from __future__ import annotations

import math

import numpy as np
import osqp
from scipy import sparse

from lcacc_ecu.core.params import Solver
from lcacc_ecu.core.qp import QpSolution, check_data, failed

# OSQP termination-check interval (OSQP's default, set explicitly because it matters): checking
# every iteration stops the coarse solve after a median 1 iteration on the controller benchmark
# (backend 104 -> 62 us) but leaves a poorer ADMM iterate to warm-start the next step, and on
# the harder MPC-only benchmark (rear traffic always constrained) polishing then fails more
# often: median 246 -> 821 us. 25 is robust on both.
OSQP_CHECK = 25


def kkt_residual(
    H: np.ndarray, f: np.ndarray, A_full: np.ndarray, lower: np.ndarray, upper: np.ndarray,
    x: np.ndarray, y: np.ndarray,
) -> float:
    """Largest KKT residual of (x, y) for ``lower <= A_full x <= upper`` (OSQP's sign
    convention: y > 0 on an active upper bound, y < 0 on an active lower bound).

    The max of: bound violation, ``|Hx + f + A_full' y|``, and complementarity
    ``|y_i| * min(gap_i, 1)`` on the side y_i points to (a multiplier on an open or distant
    bound counts in full). Zero exactly at an optimum; it certifies a polished solution, whose
    active-set guess may be wrong on degenerate steps."""
    z = A_full @ x
    primal = max(float((lower - z).max()), float((z - upper).max()), 0.0)
    dual = float(np.abs(H @ x + f + A_full.T @ y).max())
    y_up = np.maximum(y, 0.0)
    y_lo = np.maximum(-y, 0.0)
    comp = max(float((np.minimum(upper - z, 1.0) * y_up).max()),
               float((np.minimum(z - lower, 1.0) * y_lo).max()))
    return max(primal, dual, comp)


class OsqpBackend:
    """OSQP 1.x: set up once, warm-started; q/l/u each step, P values only when H changes.

    Each step: a coarse ADMM solve (``solver.eps_abs/eps_rel``) with polishing, whose result
    is accepted only if it passes :func:`kkt_residual` at ``solver.certificate_tol``; else ADMM
    continues from where it stopped at each tolerance of ``solver.refine_eps`` (eps_rel 0),
    polishing and checking again, within ``solver.max_iter`` iterations in all. No certified
    solution -> failure. Why: the MPC's slack weights make the duals 1e3-2e4, so plain ADMM
    needs thousands of iterations for a 1e-3 m/s^2 first input, while a polished solution on
    the right active set is exact; on degenerate steps polishing picks a wrong active set and
    still reports success, hence the certificate. OSQP's duality-gap check is off: the
    certificate is the stronger test.

    P is stored as the upper triangle of H on the fixed pattern ``H != 0`` at set-up (plus the
    diagonal), so a later H must keep that pattern; values outside it are ignored.
    """

    name = "osqp"

    def __init__(
        self, H: np.ndarray, A: np.ndarray, lower: np.ndarray, upper: np.ndarray,
        solver: Solver,
    ) -> None:
        n = H.shape[0]
        pattern = np.triu((H != 0.0) | np.eye(n, dtype=bool))
        # CSC order of the upper-triangular pattern: column-major (col, row) traversal.
        cols, rows = np.nonzero(pattern.T)
        self._p_rows, self._p_cols = rows, cols
        self._p_shape = (n, n)
        self._A_dense = np.vstack([np.eye(n), np.asarray(A, dtype=float)])
        self._a_full = sparse.csc_matrix(self._A_dense)
        self._max_iter = solver.max_iter
        self._tol = solver.certificate_tol
        self._rungs = ((solver.eps_abs, solver.eps_rel),
                       *((eps, 0.0) for eps in solver.refine_eps))
        self._settings = {
            "eps_abs": solver.eps_abs,
            "eps_rel": solver.eps_rel,
            "max_iter": solver.max_iter,
            "warm_starting": True,
            "polishing": True,
            "check_dualgap": False,
            "check_termination": OSQP_CHECK,
            "verbose": False,
        }
        self._dims = (n, A.shape[0])
        self._H0 = H.copy()
        self._f0 = np.zeros(n)
        self._lower0 = np.asarray(lower, dtype=float).copy()
        self._upper0 = np.asarray(upper, dtype=float).copy()
        self._prob, self._H = self._setup()
        self._refined = False  # settings left at a refinement rung

    def _explicit_p(self, H: np.ndarray) -> sparse.csc_matrix:
        """Upper triangle of H as CSC with every pattern entry stored, zeros included, so the
        pattern and the order of ``Px`` stay fixed for later value updates."""
        n = self._p_shape[0]
        indptr = np.searchsorted(self._p_cols, np.arange(n + 1))
        data = H[self._p_rows, self._p_cols]
        return sparse.csc_matrix((data, self._p_rows.copy(), indptr), shape=self._p_shape)

    def _setup(self) -> tuple[osqp.OSQP, np.ndarray]:
        prob = osqp.OSQP()
        prob.setup(self._explicit_p(self._H0), self._f0, self._a_full, self._lower0,
                   self._upper0, **self._settings)
        return prob, self._H0

    def solve(
        self, f: np.ndarray, lower: np.ndarray, upper: np.ndarray, H: np.ndarray | None = None
    ) -> QpSolution:
        problem = check_data(f, lower, upper, *self._dims)
        if problem:
            return failed(f"osqp: {problem}")
        try:
            return self._solve(f, lower, upper, H)
        except Exception as exc:  # solver trouble must never reach the control loop
            return failed(f"osqp error: {exc}")

    def _solve(
        self, f: np.ndarray, lower: np.ndarray, upper: np.ndarray, H: np.ndarray | None
    ) -> QpSolution:
        prob = self._prob
        if H is not None:
            prob.update(Px=H[self._p_rows, self._p_cols])
            self._H = np.array(H, dtype=float)
        if self._refined:  # back to the coarse first rung
            prob.update_settings(eps_abs=self._rungs[0][0], eps_rel=self._rungs[0][1],
                                 max_iter=self._max_iter)
            self._refined = False
        prob.update(q=f, l=lower, u=upper)
        used, status = 0, ""
        for k, (eps_abs, eps_rel) in enumerate(self._rungs):
            if k:
                prob.update_settings(eps_abs=eps_abs, eps_rel=eps_rel,
                                     max_iter=self._max_iter - used)
                self._refined = True
            res = prob.solve(raise_error=False)
            info = res.info
            used += int(info.iter)
            status = str(info.status)
            if info.status_val == osqp.SolverStatus.OSQP_SOLVED:
                x = np.array(res.x, dtype=float)
                if math.isfinite(x.sum()) and kkt_residual(
                        self._H, f, self._A_dense, lower, upper, x, res.y) <= self._tol:
                    return QpSolution(x=x, ok=True, status=status, iterations=used)
                status = "solved but not certified"
            if used >= self._max_iter:
                break
        return QpSolution(x=None, ok=False, iterations=used,
                          status=f"osqp: no certified solution in {used} iterations ({status})")

    def reset(self) -> None:
        self._prob, self._H = self._setup()
        self._refined = False
