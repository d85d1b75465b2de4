"""The two QP backends on small hand-solved problems, failures and reset."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lcacc_ecu.core.params import Params
from lcacc_ecu.core.qp import INF, DaqpBackend, make_backend
from lcacc_ecu.core.qp_osqp import OsqpBackend, kkt_residual

SOLVER = Params().solver
BACKENDS = ("osqp", "daqp")
TOL = {"osqp": 1e-7, "daqp": 1e-9}  # OSQP: polished and KKT-certified

# min 1/2 (x1^2 + x2^2) - x1 - x2  s.t.  x1 <= 0.2 (bound), x1 + x2 <= 1 (row)
# KKT by hand: x1 = 0.2 at its bound, then x2 = 1 - 0.2 = 0.8 on the row (unconstrained 1).
H = np.eye(2)
F = np.array([-1.0, -1.0])
A = np.array([[1.0, 1.0]])
LOWER = np.array([-INF, -INF, -INF])
UPPER = np.array([0.2, INF, 1.0])


@pytest.mark.parametrize("name", BACKENDS)
def test_hand_solved_qp(name: str) -> None:
    be = make_backend(name, H, A, LOWER, UPPER, SOLVER)
    sol = be.solve(F, LOWER, UPPER)
    assert sol.ok and sol.x is not None
    np.testing.assert_allclose(sol.x, [0.2, 0.8], atol=TOL[name])
    assert sol.iterations >= 1


@pytest.mark.parametrize("name", BACKENDS)
def test_new_bounds_and_open_rows(name: str) -> None:
    be = make_backend(name, H, A, LOWER, UPPER, SOLVER)
    be.solve(F, LOWER, UPPER)
    # Row opened (INF), bound moved to x1 >= 1.5: x1 = 1.5, x2 = 1 (its unconstrained optimum).
    lower = np.array([1.5, -INF, -INF])
    upper = np.array([INF, INF, INF])
    sol = be.solve(F, lower, upper)
    assert sol.ok and sol.x is not None
    np.testing.assert_allclose(sol.x, [1.5, 1.0], atol=TOL[name])


@pytest.mark.parametrize("name", BACKENDS)
def test_hessian_update(name: str) -> None:
    be = make_backend(name, H, A, LOWER, UPPER, SOLVER)
    be.solve(F, LOWER, UPPER)
    # H = 4 I: unconstrained optimum 0.25 each; x1 <= 0.2 still binds, the row does not.
    sol = be.solve(F, LOWER, UPPER, H=4.0 * np.eye(2))
    assert sol.ok and sol.x is not None
    np.testing.assert_allclose(sol.x, [0.2, 0.25], atol=TOL[name])
    # Without H the new H stays in place.
    sol = be.solve(F, LOWER, UPPER)
    assert sol.x is not None
    np.testing.assert_allclose(sol.x, [0.2, 0.25], atol=TOL[name])


@pytest.mark.parametrize("name", BACKENDS)
def test_infeasible_returns_failure_without_raising(name: str) -> None:
    be = make_backend(name, H, A, LOWER, UPPER, SOLVER)
    lower = np.array([2.0, 2.0, -INF])  # x1, x2 >= 2 but x1 + x2 <= 1
    upper = np.array([INF, INF, 1.0])
    sol = be.solve(F, lower, upper)
    assert not sol.ok
    assert sol.x is None
    assert "infeasible" in sol.status.lower()


@pytest.mark.parametrize("name", BACKENDS)
def test_crossed_bounds_are_rejected(name: str) -> None:
    be = make_backend(name, H, A, LOWER, UPPER, SOLVER)
    sol = be.solve(F, np.array([2.0, -INF, -INF]), UPPER)  # x1 in [2, 0.2]
    assert not sol.ok
    assert "lower > upper" in sol.status


@pytest.mark.parametrize("name", BACKENDS)
def test_reset_is_a_fresh_backend(name: str) -> None:
    be = make_backend(name, H, A, LOWER, UPPER, SOLVER)
    first = be.solve(F, LOWER, UPPER)
    be.solve(F * 3.0, LOWER, UPPER, H=2.0 * np.eye(2))
    be.reset()
    again = be.solve(F, LOWER, UPPER)
    assert first.x is not None and again.x is not None
    assert np.array_equal(first.x, again.x)
    assert first.iterations == again.iterations


def test_osqp_iteration_cap_is_a_failure() -> None:
    solver = dataclasses.replace(SOLVER, max_iter=1)
    be = OsqpBackend(H, A, LOWER, UPPER, solver)
    sol = be.solve(F, LOWER, UPPER)
    assert not sol.ok
    assert "max" in sol.status.lower()


def test_daqp_bad_data_is_a_failure_not_an_exception() -> None:
    be = DaqpBackend(H, A, LOWER, UPPER, SOLVER)
    sol = be.solve(np.array([1.0, 2.0, 3.0]), LOWER, UPPER)  # wrong length of f
    assert not sol.ok
    assert "bad shapes" in sol.status


def test_unknown_backend() -> None:
    with pytest.raises(ValueError, match="unknown QP backend"):
        make_backend("quadprog", H, A, LOWER, UPPER, SOLVER)


# --- the KKT certificate of OSQP solutions -------------------------------------------------
A_FULL = np.vstack([np.eye(2), A])


def test_kkt_residual_zero_at_the_hand_solved_optimum() -> None:
    # Hx + f = (-0.8, -0.2) = -A_full' y with y = (0.6 on x1 <= 0.2, 0, 0.2 on the row).
    y = np.array([0.6, 0.0, 0.2])
    assert kkt_residual(H, F, A_FULL, LOWER, UPPER, np.array([0.2, 0.8]), y) == pytest.approx(
        0.0, abs=1e-15)


def test_kkt_residual_hand_values() -> None:
    y = np.array([0.6, 0.0, 0.2])
    # Infeasible x = (0.3, 0.8): x1 0.1 over its bound, row 0.1 over, dual (0.1, 0).
    assert kkt_residual(H, F, A_FULL, LOWER, UPPER, np.array([0.3, 0.8]), y) == pytest.approx(0.1)
    # x = (0.1, 0.9), y = (0.8, 0, 0.1): stationary and feasible, but the bound x1 <= 0.2
    # carries 0.8 at a gap of 0.1 -> complementarity 0.08 (a wrong active set).
    assert kkt_residual(H, F, A_FULL, LOWER, UPPER, np.array([0.1, 0.9]),
                        np.array([0.8, 0.0, 0.1])) == pytest.approx(0.08)
    # Wrong sign on the active bound: dual residual |-0.8 - 0.6 + 0.2| = 1.2.
    assert kkt_residual(H, F, A_FULL, LOWER, UPPER, np.array([0.2, 0.8]),
                        np.array([-0.6, 0.0, 0.2])) == pytest.approx(1.2)


def random_qp(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A strictly convex 6-variable QP with 8 rows, feasible at 0 (H, f, A, lower, upper)."""
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(6, 6))
    Hr = M @ M.T + 0.5 * np.eye(6)
    Ar = rng.normal(size=(8, 6))
    lower = np.concatenate([np.full(6, -1.0), np.full(8, -INF)])
    upper = np.concatenate([np.full(6, 1.0), rng.uniform(0.1, 1.0, size=8)])
    return Hr, rng.normal(size=6) * 5.0, Ar, lower, upper


def test_osqp_uncertified_solution_is_a_failure_within_the_budget() -> None:
    Hr, fr, Ar, lower, upper = random_qp(5)
    exact = DaqpBackend(Hr, Ar, lower, upper, SOLVER).solve(fr, lower, upper)
    good = OsqpBackend(Hr, Ar, lower, upper, SOLVER).solve(fr, lower, upper)
    assert exact.ok and good.ok and exact.x is not None and good.x is not None
    np.testing.assert_allclose(good.x, exact.x, atol=1e-8)
    # A certificate that a floating-point residual cannot meet: OSQP reports solved on every
    # rung, none is accepted, the shared iteration budget holds, and no x is handed out.
    solver = dataclasses.replace(SOLVER, certificate_tol=1e-300, max_iter=500)
    be = OsqpBackend(Hr, Ar, lower, upper, solver)
    sol = be.solve(fr, lower, upper)
    assert not sol.ok and sol.x is None
    assert "no certified solution" in sol.status and "not certified" in sol.status
    assert 1 <= sol.iterations <= 500


def test_osqp_next_step_starts_from_the_coarse_rung() -> None:
    """After a step that needed refinement, the settings go back: a refined step followed
    by a fresh problem gives the same answer and iterations as a backend that never refined."""
    Hr, fr, Ar, lower, upper = random_qp(6)
    tight = dataclasses.replace(SOLVER, eps_abs=1e-9, eps_rel=0.0)
    a = OsqpBackend(Hr, Ar, lower, upper, SOLVER)
    b = OsqpBackend(Hr, Ar, lower, upper, SOLVER)
    a.solve(fr, lower, upper)
    b.solve(fr, lower, upper)
    a._refined = True  # as left by a refined step: the rung-0 settings must be restored
    a._prob.update_settings(eps_abs=tight.eps_abs, eps_rel=tight.eps_rel)
    ra, rb = a.solve(2.0 * fr, lower, upper), b.solve(2.0 * fr, lower, upper)
    assert ra.ok and rb.ok and ra.x is not None and rb.x is not None
    assert ra.iterations == rb.iterations
    assert np.array_equal(ra.x, rb.x)
