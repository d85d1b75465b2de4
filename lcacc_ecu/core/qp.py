"""Two QP backends behind one small interface, set up once and warm-started every step.

Problem form shared by both backends::

    minimise   1/2 z' H z + f' z
    subject to lower[:n] <= z <= upper[:n]            (simple bounds on the n variables)
               lower[n:] <= A z <= upper[n:]          (m general rows, A constant)

``lower``/``upper`` therefore hold ``n + m`` entries (DAQP's own convention). A bound at or
beyond :data:`INF` means "no bound"; both solvers treat 1e30 as infinity. ``A`` never changes
after set-up; ``H`` changes only when the caller passes it (the MPC does so only when the
car-following weights change), so each step updates ``f`` and the bounds only.

A backend never raises from :meth:`QpBackend.solve`: an exception inside the solver, a status
other than solved, or a non-finite solution all come back as ``ok=False``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import daqp
import numpy as np

from lcacc_ecu.core.params import Solver

INF = 1e30  # OSQP_INFTY and DAQP's INF are both 1e30


@dataclass(frozen=True, slots=True)
class QpSolution:
    """Outcome of one solve: ``x`` is None unless ``ok``."""

    x: np.ndarray | None
    ok: bool
    status: str
    iterations: int


class QpBackend(Protocol):
    """What the MPC needs from a solver: solve with new vectors (and H when it changed)."""

    name: str

    def solve(
        self, f: np.ndarray, lower: np.ndarray, upper: np.ndarray, H: np.ndarray | None = None
    ) -> QpSolution:
        """Solve with the new linear cost and bounds; ``H`` only when it changed."""
        ...

    def reset(self) -> None:
        """Return to the freshly set-up state (no warm start, construction-time H)."""
        ...


BackendFactory = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Solver], QpBackend]


def failed(status: str) -> QpSolution:
    return QpSolution(x=None, ok=False, status=status, iterations=0)


def check_data(f: np.ndarray, lower: np.ndarray, upper: np.ndarray, n: int, m: int) -> str:
    """Why the step data cannot be handed to a solver ("" when it can): solvers reject or
    misread wrong shapes and crossed bounds, sometimes silently."""
    if f.shape != (n,) or lower.shape != (n + m,) or upper.shape != (n + m,):
        return f"bad shapes f {f.shape}, lower {lower.shape}, upper {upper.shape}"
    if (lower > upper).any():  # the ndarray method skips numpy's Python-level wrapper
        return "invalid bounds: lower > upper"
    return ""


_DAQP_EXIT = {1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling",
              -3: "unbounded", -4: "iteration limit"}


class DaqpBackend:
    """DAQP through its own ``daqp.Model``: exact dual active set, working set kept as warm
    start between solves (``update`` without ``sense``)."""

    name = "daqp"

    def __init__(
        self, H: np.ndarray, A: np.ndarray, lower: np.ndarray, upper: np.ndarray,
        solver: Solver,
    ) -> None:
        self._H0 = np.ascontiguousarray(H, dtype=float).copy()
        self._A = np.ascontiguousarray(A, dtype=float).copy()
        self._lower0 = np.asarray(lower, dtype=float).copy()
        self._upper0 = np.asarray(upper, dtype=float).copy()
        self._iter_limit = solver.max_iter
        self._model = self._setup()

    def _setup(self) -> daqp.Model:
        model = daqp.Model()
        model.settings = {"iter_limit": self._iter_limit}
        n = self._H0.shape[0]
        flag = model.setup(self._H0, np.zeros(n), self._A, self._upper0, self._lower0)
        flag = flag[0] if isinstance(flag, tuple) else flag
        if flag < 0:
            raise ValueError(f"daqp setup failed with exit flag {flag}")
        return model

    def solve(
        self, f: np.ndarray, lower: np.ndarray, upper: np.ndarray, H: np.ndarray | None = None
    ) -> QpSolution:
        problem = check_data(f, lower, upper, *self._A.shape[::-1])
        if problem:
            return failed(f"daqp: {problem}")
        try:
            if H is None:
                code = self._model.update(f=f, bupper=upper, blower=lower)
            else:
                code = self._model.update(H=np.ascontiguousarray(H), f=f, bupper=upper,
                                          blower=lower)
            if code < 0:
                return failed(f"daqp error: update rejected the data (code {code})")
            x, _fval, flag, info = self._model.solve()
        except Exception as exc:  # solver trouble must never reach the control loop
            return failed(f"daqp error: {exc}")
        iterations = int(info.get("iterations", 0))
        status = _DAQP_EXIT.get(int(flag), f"exit flag {flag}")
        if flag != 1:  # 2 (soft optimal) cannot happen: we use no DAQP soft constraints
            return QpSolution(x=None, ok=False, status=status, iterations=iterations)
        if not math.isfinite(x.sum()):  # one reduction; NaN and +-inf propagate into the sum
            return QpSolution(x=None, ok=False, status="daqp: non-finite solution",
                              iterations=iterations)
        return QpSolution(x=x, ok=True, status=status, iterations=iterations)

    def reset(self) -> None:
        self._model = self._setup()


def _osqp(H: np.ndarray, A: np.ndarray, lower: np.ndarray, upper: np.ndarray, solver: Solver
          ) -> QpBackend:
    """OSQP, imported when first asked for: osqp, scipy.sparse and the jinja2 of OSQP's code
    generator are ~30 ms of every ECU's start-up, for the comparison solver only."""
    from lcacc_ecu.core.qp_osqp import OsqpBackend

    return OsqpBackend(H, A, lower, upper, solver)


_BACKENDS: dict[str, BackendFactory] = {"osqp": _osqp, "daqp": DaqpBackend}


def make_backend(
    name: str, H: np.ndarray, A: np.ndarray, lower: np.ndarray, upper: np.ndarray,
    solver: Solver,
) -> QpBackend:
    """The backend called ``name`` ("osqp" or "daqp"), set up on the given problem."""
    try:
        factory = _BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown QP backend {name!r} (known: {', '.join(_BACKENDS)})") from None
    return factory(H, A, lower, upper, solver)
