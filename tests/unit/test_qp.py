"""The two QP backends on small hand-solved problems, failures and reset."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lcacc_ecu.core.params import Params
from lcacc_ecu.core.qp import INF, DaqpBackend, OsqpBackend, make_backend

SOLVER = Params().solver
BACKENDS = ("osqp", "daqp")
TOL = {"osqp": 2e-4, "daqp": 1e-9}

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
