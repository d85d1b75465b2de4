"""MPC: discretisation, condensing, predictions, QP assembly, both backends, fallback."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from scipy.linalg import expm

from lcacc_ecu.core.hostmodel import condense, discretise, predict_vehicles
from lcacc_ecu.core.mpc import Mpc, MpcRequest, VehiclePrediction, clip_plan
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.qp import QpSolution, make_backend
from lcacc_ecu.core.qpmaps import N_SLACK

# The equations on the paper's uniform grid (P steps of T) and eq. 7's prediction; the product's
# coarse tail and decaying accelerations have their own tests below (test_tail_*).
P0 = Params().replace(timing=dataclasses.replace(Params().timing, tail_steps=0, accel_tau_s=0.0))
T, NP = P0.timing.T, P0.timing.P
DU = P0.comfort.j_max * T
A_MIN, A_MAX = P0.comfort.a_min, P0.comfort.a_max


def params(backend: str = "daqp", **solver: object) -> Params:
    return P0.replace(solver=dataclasses.replace(P0.solver, backend=backend, **solver))


def request(**kw: object) -> MpcRequest:
    base: dict[str, object] = {
        "v_h": 25.0, "a_h": 0.0, "u_prev": 0.0, "v_set": 30.0, "time_gap_s": 1.5,
        "lo": None, "ld": None, "ro": None, "rd": None,
        "lambda_lo": 0.0, "lambda_ld": 0.0, "safety": True,
    }
    base.update(kw)
    return MpcRequest(**base)  # type: ignore[arg-type]


# --- model -------------------------------------------------------------------------------
def test_discretisation_matches_expm_and_hand_values() -> None:
    K_g, T_g = 1.3, 0.45
    Ad, Bd = discretise(K_g, T_g, T)
    Ac = np.array([[0, 1, 0], [0, 0, 1], [0, 0, -1 / T_g]])
    np.testing.assert_allclose(Ad, expm(Ac * T), rtol=1e-12, atol=1e-15)
    e = math.exp(-T / T_g)
    assert Ad[2, 2] == pytest.approx(e, rel=1e-12)
    assert Ad[0, 1] == pytest.approx(T, rel=1e-12)
    assert Ad[1, 2] == pytest.approx(T_g * (1 - e), rel=1e-12)
    assert Bd[2] == pytest.approx(K_g * (1 - e), rel=1e-12)
    assert Bd[1] == pytest.approx(K_g * (T - T_g * (1 - e)), rel=1e-10)


def test_closed_form_discretisation_on_both_sides_of_the_series_switch() -> None:
    """The lag's integrals are summed as series below T / T_g = 1 and closed above; both
    agree with the matrix exponential there and pin hand values: T_g = 0.5 s, T = 0.05 s
    (x = 0.1): phi2 = 0.1 - 1 + e^-0.1 = 0.00483742, phi3 = 0.005 - 0.1 + 1 - e^-0.1 =
    0.00016258, so Bd = [0.25 phi3, 0.5 phi2, 1 - e^-0.1] = [4.06455e-5, 2.41871e-3,
    0.0951626]."""
    Ad, Bd = discretise(1.0, 0.5, 0.05)
    np.testing.assert_allclose(Bd, [4.064549e-5, 2.418709e-3, 0.09516258], rtol=2e-6)
    assert Ad[0, 2] == pytest.approx(0.25 * 0.004837418, rel=1e-6)
    for T_g, dt in ((0.45, 0.45 * 0.999999), (0.45, 0.45), (0.45, 0.45 * 1.000001),
                    (0.45, 1.5), (0.45, 1e-4)):
        A = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, -1 / T_g, 1.3 / T_g], [0, 0, 0, 0]])
        E = expm(A * dt)
        Ad, Bd = discretise(1.3, T_g, dt)
        # 1e-12: at 1.5 s scipy's expm itself is 1.2e-13 off e^-x (math.exp is exact there)
        np.testing.assert_allclose(Ad, E[:3, :3], rtol=1e-12, atol=1e-17)
        np.testing.assert_allclose(Bd, E[:3, 3], rtol=1e-12, atol=1e-17)


def test_condensed_prediction_equals_step_by_step() -> None:
    rng = np.random.default_rng(3)
    Ad, Bd = discretise(1.0, 0.45, T)
    Phi, Gamma = condense(Ad, Bd, NP)
    for _ in range(20):
        x0 = rng.normal(size=3) * [5, 10, 1]
        U = rng.uniform(-5, 2, size=NP)
        x, states = x0.copy(), []
        for u in U:
            x = Ad @ x + Bd * u
            states.append(x)
        np.testing.assert_allclose(Phi @ x0 + Gamma @ U, np.concatenate(states), atol=1e-10)


def test_vehicle_prediction_constant_accel_and_stop() -> None:
    t = np.array([0.5, 1.0, 1.5])
    s, v = predict_vehicles(np.array([10.0, -20.0]), np.array([10.0, 20.0]),
                            np.array([-10.0, 2.0]), t)
    # Braking at 10 m/s^2 from 10 m/s stops at t = 1 s after 5 m; it never reverses.
    np.testing.assert_allclose(s[0], [10 + 5 - 1.25, 15.0, 15.0])
    np.testing.assert_allclose(v[0], [5.0, 0.0, 0.0])
    # Accelerating rear vehicle: s = -20 + 20 t + t^2.
    np.testing.assert_allclose(s[1], [-20 + 10 + 0.25, 1.0, -20 + 30 + 2.25])
    np.testing.assert_allclose(v[1], [21.0, 22.0, 23.0])


def test_clip_plan_bounds_and_jerk() -> None:
    out = clip_plan([3.0, 3.0, -6.0, -6.0], u_prev=1.9, a_min=-5.0, a_max=2.0, du_max=0.25)
    assert out == pytest.approx([2.0, 2.0, 1.75, 1.5])


# --- QP assembly ---------------------------------------------------------------------------
def test_cost_matches_hand_expansion() -> None:
    """1/2 U'HU + f'U equals the stage costs of eq. 9/12 evaluated on the prediction."""
    mpc = Mpc(params())
    req = request(v_h=20.0, a_h=0.3, lo=VehiclePrediction(40.0, 18.0, -0.5),
                  ld=VehiclePrediction(55.0, 22.0, 0.2), lambda_lo=0.6, lambda_ld=0.3)
    qp = mpc.problem(req)
    U = np.linspace(-1.0, 0.5, NP)
    x0 = np.array([0.0, 20.0, 0.3])
    s = mpc.Phi_s @ x0 + mpc.G_s @ U
    v = mpc.Phi_v @ x0 + mpc.G_v @ U
    t = T * np.arange(1, NP + 1)
    s_lo, v_lo = 40 + 18 * t - 0.25 * t**2, 18 - 0.5 * t
    s_ld, v_ld = 55 + 22 * t + 0.1 * t**2, 22 + 0.2 * t
    d_des = max(1.5 * (20.0 + T * 0.3), P0.following.d_safe)  # ISO time gap; gaps far above cap
    tr = P0.tracking
    cost = (0.6 * (tr.w_dd * (s_lo - s - d_des) ** 2 + tr.w_dv * (v - v_lo) ** 2)
            + 0.3 * (tr.w_dd * (s_ld - s - d_des) ** 2 + tr.w_dv * (v - v_ld) ** 2)
            + 0.1 * tr.w_dv * (v - 30.0) ** 2).sum() + tr.w_a * (U**2).sum()
    z = np.concatenate([U, np.zeros(N_SLACK)])
    quad = 0.5 * z @ qp.H @ z + qp.f @ z
    z0 = np.zeros_like(z)
    const = cost - (quad - (0.5 * z0 @ qp.H @ z0 + qp.f @ z0))
    # The difference must be the same constant for another U (the cost's U-free part).
    U2 = -U
    s2, v2 = mpc.Phi_s @ x0 + mpc.G_s @ U2, mpc.Phi_v @ x0 + mpc.G_v @ U2
    cost2 = (0.6 * (tr.w_dd * (s_lo - s2 - d_des) ** 2 + tr.w_dv * (v2 - v_lo) ** 2)
             + 0.3 * (tr.w_dd * (s_ld - s2 - d_des) ** 2 + tr.w_dv * (v2 - v_ld) ** 2)
             + 0.1 * tr.w_dv * (v2 - 30.0) ** 2).sum() + tr.w_a * (U2**2).sum()
    z2 = np.concatenate([U2, np.zeros(N_SLACK)])
    assert cost2 - (0.5 * z2 @ qp.H @ z2 + qp.f @ z2) == pytest.approx(const, rel=1e-9)


def test_absent_vehicles_open_their_rows() -> None:
    mpc = Mpc(params())
    qp = mpc.problem(request(lo=VehiclePrediction(40.0, 25.0, 0.0), lambda_lo=1.0))
    m_state = 13 * NP  # every state row family except jerk
    lo_rows, hi_rows = qp.lower[mpc.n:mpc.n + m_state], qp.upper[mpc.n:mpc.n + m_state]
    finite = (np.abs(lo_rows) < 1e20) | (np.abs(hi_rows) < 1e20)
    # Lo: THW + TTC (2 families), set speed (1), tracking hi/lo (2), speed hi/lo (2).
    assert finite.sum() == 7 * NP
    qp_off = mpc.problem(request(lo=VehiclePrediction(40.0, 25.0, 0.0), lambda_lo=1.0,
                                 safety=False, tracking_limits=False))
    lo_rows, hi_rows = qp_off.lower[mpc.n:mpc.n + m_state], qp_off.upper[mpc.n:mpc.n + m_state]
    # Left: set speed and v >= 0.
    assert ((np.abs(lo_rows) < 1e20) | (np.abs(hi_rows) < 1e20)).sum() == 2 * NP


def random_feasible(rng: np.random.Generator) -> MpcRequest:
    """A request for which U = 0 (hold speed) meets every constraint without slack."""
    tr, sf = P0.tracking, P0.safety
    v_h = float(rng.uniform(10.0, 30.0))
    d_des = max(1.5 * v_h, P0.following.d_safe)  # eq. 6 as ISO's time gap; gaps here are >= it
    lo_gap_min = max(sf.thw_lo * v_h, d_des + tr.dd_min) + 2.0
    gap = float(rng.uniform(lo_gap_min, d_des + tr.dd_max - 2.0))
    lo = VehiclePrediction(gap, v_h + float(rng.uniform(0.0, 2.0)), 0.0)
    ld = None
    lam_ld = 0.0
    if rng.random() < 0.5:
        ld_gap = float(rng.uniform(max(sf.thw_ld * v_h, d_des + tr.dd_min) + 2.0,
                                   d_des + tr.dd_max - 2.0))
        ld = VehiclePrediction(ld_gap, v_h + float(rng.uniform(0.0, 2.0)), 0.0)
        lam_ld = float(rng.uniform(0.0, 1.0))
    rear = []
    for thw in (sf.thw_ro, sf.thw_rd):
        v_r = v_h - float(rng.uniform(0.0, 2.0))
        rear.append(VehiclePrediction(thw * v_r + float(rng.uniform(2.0, 20.0)), v_r, 0.0)
                    if rng.random() < 0.7 else None)
    return request(v_h=v_h, u_prev=float(rng.uniform(-0.2, 0.2)),
                   v_set=v_h + float(rng.uniform(0.5, 5.0)), lo=lo, ld=ld, ro=rear[0],
                   rd=rear[1], lambda_lo=float(rng.uniform(0.0, 1.0)), lambda_ld=lam_ld)


def rows_of(qp: object, z: np.ndarray) -> np.ndarray:
    return np.concatenate([z, qp.A @ z])  # type: ignore[attr-defined]


@pytest.fixture(scope="module")
def feasible_set() -> list[MpcRequest]:
    rng = np.random.default_rng(2024)
    mpc = Mpc(params())
    out = []
    while len(out) < 300:
        req = random_feasible(rng)
        qp = mpc.problem(req)
        z0 = np.zeros(mpc.n)
        r = rows_of(qp, z0)
        assert np.all(r >= qp.lower - 1e-9) and np.all(r <= qp.upper + 1e-9)
        out.append(req)
    return out


def test_backends_agree_and_constraints_hold(feasible_set: list[MpcRequest]) -> None:
    """OSQP and DAQP on 300 random slack-free-feasible problems: first inputs within 1e-6
    m/s^2, plans within 1e-5, every row within 1e-6 of its bounds, slacks ~0 (OSQP's answers
    are polished and KKT-certified; measured: 4e-15, 4e-7, 4e-16)."""
    mpc = Mpc(params())
    worst_u0 = worst_plan = 0.0
    for req in feasible_set:
        qp = mpc.problem(req)
        sols = {}
        for name in ("daqp", "osqp"):
            be = make_backend(name, qp.H, qp.A, qp.lower, qp.upper, P0.solver)
            sol = be.solve(qp.f, qp.lower, qp.upper)
            assert sol.ok, (name, sol.status)
            assert sol.x is not None
            r = rows_of(qp, sol.x)
            tol = 1e-7 if name == "daqp" else 1e-6
            assert np.all(r >= qp.lower - tol) and np.all(r <= qp.upper + tol), name
            assert np.all(sol.x[NP:] <= tol), (name, sol.x[NP:])  # no slack needed
            sols[name] = sol.x
        worst_u0 = max(worst_u0, abs(sols["daqp"][0] - sols["osqp"][0]))
        worst_plan = max(worst_plan, float(np.abs(sols["daqp"][:NP] - sols["osqp"][:NP]).max()))
    assert worst_u0 <= 1e-6
    assert worst_plan <= 1e-5


@pytest.mark.parametrize("backend", ["osqp", "daqp"])
def test_results_respect_input_bounds_and_jerk(backend: str) -> None:
    rng = np.random.default_rng(11)
    mpc = Mpc(params(backend))
    u_prev = 0.0
    for _ in range(60):
        req = request(v_h=float(rng.uniform(0, 35)), a_h=float(rng.uniform(-3, 2)),
                      u_prev=u_prev,
                      lo=VehiclePrediction(float(rng.uniform(2, 120)), float(rng.uniform(0, 35)),
                                           float(rng.uniform(-4, 2))),
                      rd=VehiclePrediction(float(rng.uniform(2, 60)), float(rng.uniform(0, 35)),
                                           0.0),
                      lambda_lo=float(rng.uniform(0, 1)))
        res = mpc.solve(req)
        plan = np.array(res.plan)
        assert len(plan) == NP and res.a_des == plan[0]
        assert np.all(plan >= A_MIN) and np.all(plan <= A_MAX)
        assert np.all(np.abs(np.diff(np.concatenate([[u_prev], plan]))) <= DU + 1e-12)
        u_prev = res.a_des


# --- behaviour -------------------------------------------------------------------------------
def closed_loop(mpc: Mpc, make_req, steps: int) -> list[tuple[float, float, float]]:
    """Lag plant of eq. 3 driven by the MPC; returns (v, a_des, gap) per step."""
    pt = P0.powertrain
    v, a, u, x_h = 20.0, 0.0, 0.0, 0.0
    out = []
    for k in range(steps):
        res = mpc.solve(make_req(k, v, a, u, x_h))
        u = res.a_des
        a += (pt.K_g * u - a) * T / pt.T_g
        v = max(v + a * T, 0.0)
        x_h += v * T
        out.append((v, u, x_h))
    return out


@pytest.mark.parametrize(("lam", "gap0"), [(0.0, 400.0), (1.0, 110.0)])
def test_far_leader_and_higher_set_speed_reaches_set_speed(lam: float, gap0: float) -> None:
    """CC past a far leader (weight 0), and following one at the edge of the ACC range that
    drives faster than the set speed: the set speed wins either way."""
    mpc = Mpc(params())

    def req(k: int, v: float, a: float, u: float, x_h: float) -> MpcRequest:
        gap = gap0 + 30.0 * k * T - x_h  # leader at 30 m/s, far ahead
        return request(v_h=v, a_h=a, u_prev=u, v_set=27.0, lo=VehiclePrediction(gap, 30.0, 0.0),
                       lambda_lo=lam, tracking_limits=False)

    out = closed_loop(mpc, req, 600)
    assert out[40][1] > 1.0  # accelerating firmly early on
    margin = P0.safety.set_speed_margin_acc_mps if lam else 0.0  # CC settles on v_set itself
    assert out[-1][0] == pytest.approx(27.0 + margin, abs=0.1)
    assert max(v for v, _, _ in out) < 27.0 + 0.5  # the soft set-speed bound holds


def test_closing_fast_on_slow_leader_brakes() -> None:
    mpc = Mpc(params())
    res = mpc.solve(request(v_h=30.0, lo=VehiclePrediction(45.0, 15.0, 0.0), lambda_lo=1.0))
    assert res.ok
    assert res.a_des == pytest.approx(-DU, abs=1e-9)  # as hard as the jerk limit allows
    assert all(b < a for a, b in zip(res.plan, res.plan[1:], strict=False))  # ramping down


@pytest.mark.parametrize("profile", ["product", "paper"])
def test_braking_leader_is_not_hit(profile: str) -> None:
    """Leader brakes at 3 m/s^2 from 100 km/h to a stop: the host stops behind it (each
    shipped calibration's MPC alone: its horizon, prediction and weights)."""
    from lcacc_ecu.config import load_profile

    mpc = Mpc(load_profile(profile))
    v0 = 100 / 3.6
    state = {"x_l": 1.5 * v0 + 5.0, "v_l": v0}

    def req(k: int, v: float, a: float, u: float, x_h: float) -> MpcRequest:
        a_l = -3.0 if k >= 20 and state["v_l"] > 0 else 0.0
        if k > 0:
            state["v_l"] = max(state["v_l"] + a_l * T, 0.0)
            state["x_l"] += state["v_l"] * T
        gap = state["x_l"] - x_h
        assert gap > 0.0
        return request(v_h=v, a_h=a, u_prev=u, lo=VehiclePrediction(gap, state["v_l"], a_l),
                       lambda_lo=1.0)

    mpc_v0 = request(v_h=v0)
    assert mpc_v0.v_h == v0
    pt = P0.powertrain
    v, a, u, x_h = v0, 0.0, 0.0, 0.0
    gaps = []
    for k in range(500):
        r = req(k, v, a, u, x_h)
        gaps.append(r.lo.gap_m)  # type: ignore[union-attr]
        u = mpc.solve(r).a_des
        a += (pt.K_g * u - a) * T / pt.T_g
        v = max(v + a * T, 0.0)
        x_h += v * T
    assert v < 0.5  # stopped or creeping up to the standstill distance
    assert min(gaps) > 3.0


# --- weights, determinism, failures -------------------------------------------------------
class Spy:
    """Backend double recording whether H was handed over; delegates to DAQP."""

    name = "spy"

    def __init__(self, H, A, lower, upper, solver) -> None:  # type: ignore[no-untyped-def]
        self.inner = make_backend("daqp", H, A, lower, upper, solver)
        self.h_given: list[bool] = []

    def solve(self, f, lower, upper, H=None) -> QpSolution:  # type: ignore[no-untyped-def]
        self.h_given.append(H is not None)
        return self.inner.solve(f, lower, upper, H)

    def reset(self) -> None:
        self.inner.reset()


def test_hessian_rebuilt_exactly_when_weights_change() -> None:
    spies: list[Spy] = []

    def factory(*args):  # type: ignore[no-untyped-def]
        spies.append(Spy(*args))
        return spies[-1]

    mpc = Mpc(params(), backend_factory=factory)
    lo = VehiclePrediction(40.0, 25.0, 0.0)
    ld = VehiclePrediction(60.0, 25.0, 0.0)
    seq = [
        request(lo=lo, lambda_lo=1.0),
        request(lo=lo, lambda_lo=1.0, v_h=24.0),  # same weights, other data
        request(lo=lo, ld=ld, lambda_lo=0.7, lambda_ld=0.3),
        request(lo=lo, ld=ld, lambda_lo=0.7, lambda_ld=0.3),
        request(lo=lo, lambda_lo=0.7, lambda_ld=0.3),  # Ld absent: effective weight 0
        request(lo=lo, lambda_lo=0.7, lambda_ld=0.9),  # still absent: no change
        request(lo=lo, ld=ld, lambda_lo=0.7, lambda_ld=0.3 + 1e-15),  # any change counts
    ]
    for r in seq:
        assert mpc.solve(r).ok
    assert spies[0].h_given == [True, False, True, False, True, False, True]
    mpc.reset()
    mpc.solve(seq[0])
    assert spies[0].h_given[-1] is True  # after reset H is handed over again


@pytest.mark.parametrize("backend", ["osqp", "daqp"])
def test_deterministic_and_reset_replays(backend: str, feasible_set: list[MpcRequest]) -> None:
    seq = feasible_set[:40]
    a, b = Mpc(params(backend)), Mpc(params(backend))
    ra = [a.solve(r) for r in seq]
    rb = [b.solve(r) for r in seq]
    a.reset()
    rc = [a.solve(r) for r in seq]
    for x, y, z in zip(ra, rb, rc, strict=True):
        assert x.plan == y.plan == z.plan
        assert (x.status, x.iterations) == (y.status, y.iterations) == (z.status, z.iterations)


class Broken:
    """Backend double: raises, or returns a failure, from the n-th solve on."""

    name = "broken"

    def __init__(self, after: int, mode: str) -> None:
        self.after, self.mode, self.calls = after, mode, 0
        self.inner = None

    def __call__(self, H, A, lower, upper, solver):  # type: ignore[no-untyped-def]
        self.inner = make_backend("daqp", H, A, lower, upper, solver)
        return self

    def solve(self, f, lower, upper, H=None) -> QpSolution:  # type: ignore[no-untyped-def]
        self.calls += 1
        if self.calls > self.after:
            if self.mode == "raise":
                raise RuntimeError("boom")
            return QpSolution(x=None, ok=False, status="max iter reached", iterations=7)
        return self.inner.solve(f, lower, upper, H)  # type: ignore[union-attr]

    def reset(self) -> None:
        self.calls = 0


@pytest.mark.parametrize("mode", ["raise", "fail"])
def test_fallback_shifts_previous_plan(mode: str) -> None:
    mpc = Mpc(params(), backend_factory=Broken(1, mode))
    req = request(v_h=30.0, lo=VehiclePrediction(45.0, 15.0, 0.0), lambda_lo=1.0)
    good = mpc.solve(req)
    assert good.ok and not good.fallback
    bad = mpc.solve(dataclasses.replace(req, u_prev=good.a_des))
    assert bad.fallback and not bad.ok
    assert ("boom" in bad.status) if mode == "raise" else (bad.status == "max iter reached")
    expected = clip_plan([*good.plan[1:], good.plan[-1]], good.a_des, A_MIN, A_MAX, DU)
    assert bad.plan == pytest.approx(tuple(expected), abs=0.0)
    assert bad.a_des == good.plan[1]  # already within the jerk limit of the applied input
    again = mpc.solve(dataclasses.replace(req, u_prev=bad.a_des))  # keeps shifting
    assert again.plan[:-1] == bad.plan[1:]


def test_fallback_without_plan_holds_previous_input() -> None:
    mpc = Mpc(params(), backend_factory=Broken(0, "fail"))
    res = mpc.solve(request(u_prev=-7.0))  # out of bounds: clipped to a_min first
    assert res.fallback
    assert res.plan == (A_MIN,) * NP


def test_osqp_iteration_cap_falls_back() -> None:
    mpc = Mpc(params("osqp", max_iter=1))
    res = mpc.solve(request(v_h=30.0, lo=VehiclePrediction(45.0, 15.0, 0.0), lambda_lo=1.0,
                            u_prev=0.5))
    assert res.fallback and not res.ok
    assert res.plan == (0.5,) * NP


def test_non_finite_request_falls_back() -> None:
    mpc = Mpc(params())
    res = mpc.solve(request(v_h=float("nan"), u_prev=0.1))
    assert res.fallback and res.status.startswith("invalid request")
    assert res.a_des == 0.1
    with pytest.raises(ValueError):
        mpc.problem(request(lo=VehiclePrediction(float("inf"), 1.0, 0.0)))


# --- benchmark plumbing (no timing asserted) ------------------------------------------------
@pytest.mark.parametrize("target", ["controller", "mpc"])
def test_bench_result_shape(target: str) -> None:
    from lcacc_ecu.bench import run_bench

    res = run_bench("daqp", steps=40, seed=1, target=target)
    assert res["solver"] == "daqp" and res["steps"] == 40
    for key in ("step_us", "solver_us"):
        assert set(res[key]) == {"median", "p99", "max"}
        assert 0.0 < res[key]["median"] <= res[key]["p99"] <= res[key]["max"]
    assert 0.0 < res["solver_share"] < 1.0
    assert res["fallbacks"] == 0
    assert res["min_lead_gap_m"] > 5.0


def test_bench_main_json(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from lcacc_ecu.bench import main

    assert main(["--solver", "daqp", "--steps", "20", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["steps"] == 20 and data["target"] == "Controller.step"


def test_step_breakdown_times_each_phase_and_puts_every_part_back() -> None:
    """The breakdown times the phases that ran (both plans' assembly and backend calls, each
    nested part inside its parent) and leaves the controller unpatched."""
    from lcacc_ecu.bench import STEP_PARTS, step_breakdown
    from lcacc_ecu.core import controller, mpc

    originals = (controller.Controller._smoothed, controller.arbitrate, mpc.clip_plan)
    res = step_breakdown("daqp", steps=40, seed=1)
    parts = res["parts_us"]
    assert "QP backend call, every plan (DAQP)" in parts
    assert "QP backend call, every plan (OSQP)" not in parts  # never ran: left out
    # nested parts run inside their parent, disjoint ones inside the step (same clock)
    assembly = parts["QP assembly (f and bounds), every plan"]
    assert parts["  of which the approach bounds"] <= assembly
    assert sum(us for label, us in parts.items() if not label.startswith(" ")) \
        <= res["step_mean_us"]
    assert list(parts) == [p[-1] for p in STEP_PARTS if p[-1] in parts]  # in STEP_PARTS' order
    assert (controller.Controller._smoothed, controller.arbitrate, mpc.clip_plan) == originals


# --- the precomputed step maps against a direct construction --------------------------------
# C901 off for the reference alone: it transcribes the module docstring family by family in one
# place on purpose: split up, its line-by-line match with the docstring would be lost
def reference_qp(  # noqa: C901
        mpc: Mpc, req: MpcRequest) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """f, lower, upper written out family by family from the module docstring, with explicit
    vehicle trajectories: the slow, obvious construction the step maps must reproduce."""
    sf, tr = P0.safety, P0.tracking
    v_h = max(req.v_h, 0.0)
    x0 = np.array([0.0, v_h, req.a_h])
    s_free, v_free = mpc.Phi_s @ x0, mpc.Phi_v @ x0
    tg = P0.powertrain.T_g  # the set speed bounds the settled speed v + T_g a
    settled_free = v_free + tg * (mpc.Phi_a @ x0)
    t = T * np.arange(1, NP + 1)
    traj = []
    for sign, veh in zip((1, 1, -1, -1), (req.lo, req.ld, req.ro, req.rd), strict=True):
        if veh is None:
            traj.append(None)
            continue
        s, v = predict_vehicles(np.array([sign * veh.gap_m]), np.array([max(veh.speed_mps, 0)]),
                                np.array([veh.accel_mps2]), t)
        traj.append((s[0], v[0]))
    lam = [min(max(x, 0.0), 1.0) if traj[k] is not None else 0.0
           for k, x in enumerate((req.lambda_lo, req.lambda_ld))]
    lam_cc = max(0.0, 1.0 - sum(lam))
    # eq. 6 as ISO's time gap, the followed leaders' shortfall capped (tracking.max_close_error_m)
    # in the rows; in the cost the cap grows along the horizon at tracking.close_rate_mps
    d_full = d_des = d_ref = max(req.time_gap_s * (v_h + T * req.a_h), P0.following.d_safe)
    followed = [veh.gap_m for veh, lm in zip((req.lo, req.ld), lam, strict=True) if lm > 0.0]
    if followed:
        # far behind: the excess seen is min(e, sqrt(2 b e) / k) (tracking.closing_decel_mps2)
        excess = min(followed) - d_des
        if tr.closing_decel_mps2 > 0.0 and excess > 0.0:
            seen = math.sqrt(2.0 * tr.closing_decel_mps2 * excess) / mpc._closing_k
            d_des = max(d_des, min(followed) - seen)
        d_ref = np.minimum(d_des, min(followed) + tr.max_close_error_m + tr.close_rate_mps * t)
        d_des = min(d_des, min(followed) + tr.max_close_error_m)
    def nominal_room(gap: float, v_k: float) -> np.ndarray:
        """Room to d_safe along the nominal approach (one constant relative deceleration)."""
        room, c0 = gap - P0.following.d_safe, v_h - v_k
        te = np.minimum(t, 2.0 * room / c0) if c0 > 0.0 else np.zeros(NP)
        return np.maximum(room - c0 * te + c0 * c0 / (4.0 * room) * te * te, 0.0)

    def admission(gap: float, v_k: float, a_k: float, ttc: float) -> tuple[float, np.ndarray]:
        """A leader's TTC bound admits the closing speed that matches its speed at d_safe at
        safety.approach_decel_mps2, along the nominal approach: (now, per step) x TTC."""
        b, d_safe = sf.approach_decel_mps2, P0.following.d_safe
        if b <= 0.0:
            return 0.0, np.zeros(NP)
        fade, room = min(1.0, 1.0 + a_k / b), gap - d_safe
        if fade <= 0.0 or room <= 0.0:
            return 0.0, np.zeros(NP)
        now = fade * (math.sqrt(2.0 * b * room) - gap / ttc)
        if now <= 0.0:
            return 0.0, np.zeros(NP)
        room_i = nominal_room(gap, v_k)
        per_step = fade * (np.sqrt(2.0 * b * room_i) - (room_i + d_safe) / ttc)
        return ttc * now, ttc * np.maximum(per_step, 0.0)

    def standing_reference(gap: float, v_k: float, a_k: float) -> np.ndarray:
        """Towards a standing leader eq. 9's speed reference: the nominal approach's closing
        speed at tracking.closing_decel_mps2 (fading out by tracking.standing_mps)."""
        b = sf.approach_decel_mps2
        if b <= 0.0 or tr.closing_decel_mps2 <= 0.0 or gap <= P0.following.d_safe:
            return np.zeros(NP)
        braking, slow = min(1.0, 1.0 + a_k / b), 1.0 - v_k / tr.standing_mps
        if braking <= 0.0 or slow <= 0.0:
            return np.zeros(NP)
        fade = braking * slow
        return fade * np.sqrt(2.0 * tr.closing_decel_mps2 * nominal_room(gap, v_k))

    # Gradient of the stage costs at U = 0, term by term.
    g = np.zeros(NP)
    for k in (0, 1):
        if lam[k] > 0.0:
            s_l, v_l = traj[k]  # type: ignore[misc]
            g += 2 * lam[k] * (tr.w_dd * mpc.G_s.T @ (s_free - s_l + d_ref)
                               + tr.w_dv * mpc.G_v.T @ (v_free - v_l))
    for k in (0, 1):
        if lam[k] > 0.0:
            veh = veh_of(req, k)
            ref = standing_reference(veh.gap_m, max(veh.speed_mps, 0.0), veh.accel_mps2)
            g -= 2 * lam[k] * tr.w_dv * mpc.G_v.T @ ref
    # CC target: down to v_set at the recovery deceleration, from the current speed.
    v_ref = np.maximum(req.v_set, v_h - sf.recovery_decel_mps2 * t)
    g += 2 * lam_cc * tr.w_dv * mpc.G_v.T @ (v_free - v_ref)
    scale = [1, 1, sf.secondary_slack_factor, sf.secondary_slack_factor, 1,
             sf.secondary_slack_factor, sf.secondary_slack_factor]
    f = np.concatenate([g, sf.w_slack_lin * np.array(scale)])
    INF_ = 1e30
    lo_b = np.full((14, NP), -INF_)
    hi_b = np.full((14, NP), INF_)
    coefs = [(sf.thw_lo, sf.ttc_lo), (sf.thw_ld, sf.ttc_ld), (sf.thw_ro, sf.ttc_ro),
             (sf.thw_rd, sf.ttc_rd)]
    for k in range(4):
        if traj[k] is None or not req.safety:
            continue
        s_k, v_k = traj[k]  # type: ignore[misc]
        thw, ttc = coefs[k]
        if k < 2:  # s + THW v <= s_l ;  s + TTC v <= s_l + TTC v_l
            hi_b[2 * k] = s_k - (s_free + thw * v_free)
            hi_b[2 * k + 1] = s_k + ttc * v_k - (s_free + ttc * v_free)
        else:  # s >= s_r + THW v_r ;  s + TTC v >= s_r + TTC v_r
            lo_b[2 * k] = s_k + thw * v_k - s_free
            lo_b[2 * k + 1] = s_k + ttc * v_k - (s_free + ttc * v_free)
    hi_b[8] = req.v_set - settled_free
    u_prev = min(max(req.u_prev, A_MIN), A_MAX)
    u0_max = A_MAX
    # Constraint management, bound by bound: a bound violated now (t = 0) by e0 > 0 is relaxed
    # to min(e0, max(0, e0 - r t, e_rec)), e_rec its violation under u_prev -/+ j_rec T (k+1);
    # an upper one whose held u_prev misses e0 - r t also caps u_0 at u_prev - j_rec T.
    k1 = np.arange(1, NP + 1)
    margin = max(lam_cc * sf.set_speed_margin_mps, sf.set_speed_margin_acc_mps)

    # Without a takeover request (gentle_recovery) a leader's safety bound recovers along the
    # plan that moves to -recovery_brake at the recovery jerk and stays, and may grow along it;
    # the first input then tightens no further than -recovery_brake.
    gentle_req = req.gentle_recovery
    floor = -sf.recovery_brake_mps2
    j_rec = sf.recovery_jerk_mps3 * T

    def manage(Y: np.ndarray, upper: bool, e0: float, A_row: np.ndarray, r: float,
               threshold: float = 0.0, leader: bool = False) -> np.ndarray:
        nonlocal u0_max
        if e0 <= threshold:
            return Y
        sgn = 1.0 if upper else -1.0
        gentle = gentle_req and leader
        if gentle:
            U_c = u_prev + np.clip(floor - u_prev, -j_rec * k1, j_rec * k1)
        else:
            U_c = u_prev - sgn * j_rec * k1
        e_rec = sgn * (A_row @ U_c - Y)
        line = np.maximum(e0 - r * t, 0.0)
        e_hold = sgn * (A_row @ np.full(NP, u_prev) - Y)
        if upper and (e_hold > line + 1e-9).any():
            u0 = u_prev - j_rec
            if gentle_req:  # the comfortable plan's first step, towards -recovery_brake
                u0 = float(np.clip(floor, u_prev - j_rec, u_prev + j_rec))
            u0_max = max(min(u0, u0_max), A_MIN)
        allowed = np.maximum(line, e_rec)
        return Y + sgn * (allowed if gentle else np.minimum(allowed, e0))

    r_d, r_v = sf.recovery_rate_mps, sf.recovery_decel_mps2
    for k in range(4):
        if traj[k] is None or not req.safety:
            continue
        thw, ttc = coefs[k]
        gap, v_k = veh_of(req, k).gap_m, max(veh_of(req, k).speed_mps, 0.0)
        if k < 2:
            hi_b[2 * k] = manage(hi_b[2 * k], True, thw * v_h - gap, mpc.G_s + thw * mpc.G_v, r_d,
                                 leader=True)
            now, per_step = admission(gap, v_k, veh_of(req, k).accel_mps2, ttc)
            hi_b[2 * k + 1] = manage(hi_b[2 * k + 1] + per_step, True,
                                     ttc * (v_h - v_k) - gap - now, mpc.G_s + ttc * mpc.G_v,
                                     r_d, leader=True)
        else:
            lo_b[2 * k] = manage(lo_b[2 * k], False, thw * v_k - gap, mpc.G_s, r_d)
            lo_b[2 * k + 1] = manage(lo_b[2 * k + 1], False, ttc * (v_k - v_h) - gap,
                                     mpc.G_s + ttc * mpc.G_v, r_d)
    hi_b[8] = manage(hi_b[8], True, v_h + tg * req.a_h - req.v_set, mpc.G_v + tg * mpc.G_a,
                     r_v, margin)
    v_low = np.zeros(NP) - v_free  # v >= 0: never violated now
    for k in (0, 1):
        if lam[k] > 0.0 and req.tracking_limits:
            s_l, v_l = traj[k]  # type: ignore[misc]
            gap, v_k = veh_of(req, k).gap_m, max(veh_of(req, k).speed_mps, 0.0)
            hi = manage(s_l - d_des - tr.dd_min - s_free, True, d_des + tr.dd_min - gap,
                        mpc.G_s, r_d)
            lo = manage(s_l - d_des - tr.dd_max - s_free, False, gap - d_des - tr.dd_max,
                        mpc.G_s, r_d)
            # the closing-speed bound admits a kinematic approach (safety.approach_decel_mps2)
            admit = 0.0
            if sf.approach_decel_mps2 > 0.0 and gap > d_full:
                admit = max(0.0, math.sqrt(2.0 * sf.approach_decel_mps2 * (gap - d_full))
                            - tr.dv_max)
            vhi = manage(v_l + tr.dv_max + admit - v_free, True, v_h - v_k - tr.dv_max - admit,
                         mpc.G_v, r_v)
            vlo = manage(v_l + tr.dv_min - v_free, False, v_k + tr.dv_min - v_h, mpc.G_v, r_v)
            hi_b[9], lo_b[10] = np.minimum(hi_b[9], hi), np.maximum(lo_b[10], lo)
            hi_b[11], v_low = np.minimum(hi_b[11], vhi), np.maximum(v_low, vlo)
    lo_b[12] = v_low
    hi_b[8] += margin
    lo_b[13], hi_b[13] = -DU, DU
    lo_b[13, 0] += u_prev
    hi_b[13, 0] += u_prev
    var_lo = np.concatenate([np.full(NP, A_MIN), np.zeros(N_SLACK)])
    var_hi = np.concatenate([np.full(NP, A_MAX), np.full(N_SLACK, INF_)])
    var_hi[0] = u0_max
    return f, np.concatenate([var_lo, lo_b.ravel()]), np.concatenate([var_hi, hi_b.ravel()])


def veh_of(req: MpcRequest, k: int) -> VehiclePrediction:
    veh = (req.lo, req.ld, req.ro, req.rd)[k]
    assert veh is not None
    return veh


def req_gap(req: MpcRequest, k: int) -> float:
    return veh_of(req, k).gap_m


def random_request(rng: np.random.Generator) -> MpcRequest:
    """Any mix of vehicles, weights and switches; about a third of the vehicles brake hard
    enough to stop within the horizon (the explicit-trajectory path)."""

    def veh(ahead: bool) -> VehiclePrediction | None:
        if rng.random() < 0.3:
            return None
        v = float(rng.uniform(0.0, 30.0))
        a = float(rng.uniform(-4.0, 2.0))
        if rng.random() < 0.3:
            v, a = float(rng.uniform(0.0, 1.5)), float(rng.uniform(-8.0, -3.5))
        return VehiclePrediction(float(rng.uniform(0.0, 120.0 if ahead else 60.0)), v, a)

    return request(v_h=float(rng.uniform(-1.0, 35.0)), a_h=float(rng.uniform(-4, 2)),
                   u_prev=float(rng.uniform(-6, 3)), v_set=float(rng.uniform(5, 35)),
                   time_gap_s=float(rng.uniform(0.8, 2.5)), lo=veh(True), ld=veh(True),
                   ro=veh(False), rd=veh(False), lambda_lo=float(rng.uniform(-0.2, 1.2)),
                   lambda_ld=float(rng.choice([0.0, rng.uniform(0.0, 1.0)])),
                   safety=bool(rng.random() < 0.8), tracking_limits=bool(rng.random() < 0.8))


def test_step_maps_equal_direct_construction() -> None:
    mpc = Mpc(params())
    rng = np.random.default_rng(7)
    stopping = 0
    for _ in range(300):
        req = random_request(rng)
        stopping += any(v is not None and v.accel_mps2 < 0 and v.speed_mps < -v.accel_mps2 * 0.5
                        for v in (req.lo, req.ld, req.ro, req.rd))
        qp = mpc.problem(req)
        f, lower, upper = reference_qp(mpc, req)
        np.testing.assert_allclose(qp.f, f, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(qp.lower, lower, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(qp.upper, upper, rtol=1e-10, atol=1e-9)
    assert stopping > 50  # both paths exercised


def test_problem_returns_copies_not_step_buffers() -> None:
    mpc = Mpc(params())
    first = mpc.problem(request(lo=VehiclePrediction(40.0, 20.0, 0.0), lambda_lo=1.0))
    kept = (first.f.copy(), first.lower.copy(), first.upper.copy())
    mpc.problem(request(v_h=10.0, lo=VehiclePrediction(20.0, 5.0, -1.0), lambda_lo=0.5))
    mpc.solve(request(v_h=12.0))
    for a, b in zip((first.f, first.lower, first.upper), kept, strict=True):
        assert np.array_equal(a, b)


def test_bench_compare_replays_recorded_problems() -> None:
    from lcacc_ecu.bench import compare_backends, record_problems

    problems = record_problems(30, seed=2, target="mpc")
    assert len(problems) == 30
    # Recorded in closed-loop order: the host's state moves, so the data differ step to step.
    assert not np.array_equal(problems[0].f, problems[-1].f)
    res = compare_backends("daqp", steps=30, seed=2, target="mpc")
    assert res["failures"] == 0 and res["steps"] == 30
    assert res["u0_err"]["max"] == 0.0  # DAQP against itself: bit-identical replays
    res = compare_backends("osqp", steps=30, seed=2, target="controller")
    assert res["target"] == "Controller.step"
    assert res["failures"] == 0  # the first 1.5 s: no tailgater yet, every answer certified
    assert res["u0_err"]["max"] <= 1e-9 and res["u0_err_over_1e-3"] == 0


def test_bench_main_compare_json(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from lcacc_ecu.bench import main

    assert main(["--solver", "osqp", "--steps", "15", "--compare", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["solver"] == "osqp" and data["steps"] == 15
    assert set(data["u0_err"]) == {"median", "p99", "max"}


def test_osqp_refinement_is_deterministic_on_hard_steps() -> None:
    """The benchmark's first tailgater episode (steps ~300-325: rear slacks ~9 m, duals ~2e3)
    needs OSQP's refinement rungs; two replays give bit-identical answers and iterations, and
    every certified answer matches DAQP's first input within 1e-3 m/s^2."""
    from lcacc_ecu.bench import _replay, record_problems

    problems = record_problems(326)[296:]
    ref, _, _ = _replay("daqp", problems)
    xa, ia, _ = _replay("osqp", problems)
    xb, ib, _ = _replay("osqp", problems)
    assert ia == ib
    assert max(ia) > 25  # a refinement rung ran (the coarse rung stops at 25)
    for a, b, r in zip(xa, xb, ref, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            assert np.array_equal(a, b)
            assert abs(a[0] - r[0]) <= 1e-3


# --- constraint management (already-violated bounds) and the set-speed margin --------------
SF = P0.safety
N_Z = NP + N_SLACK  # first row entry in lower/upper
K1 = np.arange(1, NP + 1)
T_I = T * K1


def row_bounds(qp: object, family: int) -> tuple[np.ndarray, np.ndarray]:
    rows = slice(N_Z + family * NP, N_Z + (family + 1) * NP)
    return qp.lower[rows], qp.upper[rows]  # type: ignore[attr-defined]


def test_violated_leader_bound_recovers_at_the_recovery_rate() -> None:
    """Ld 20 m ahead at 23 m/s, H at 20 m/s: eq. 11 wants 1.39 x 20 = 27.8 m, violated by
    e0 = 7.8 m and already shrinking at 3 m/s (free response). The THW row s + 1.39 v <= s_ld
    (bound minus free response -7.8 + 3 t) is allowed a violation of e0 - r t = 7.8 - t, so
    its upper bound is 2 t: zero input meets it. The TTC row is not violated: its bound is
    eq. 11's plus the admission of a closing speed that matches Ld's speed at d_safe at
    safety.approach_decel_mps2 = 2, 8.24 sqrt(2 x 2 x 15) - 20 (opening: room stays 15 m)."""
    mpc = Mpc(params())
    qp = mpc.problem(request(v_h=20.0, ld=VehiclePrediction(20.0, 23.0, 0.0)))
    assert SF.recovery_rate_mps == 1.0 and SF.approach_decel_mps2 == 2.0
    np.testing.assert_allclose(row_bounds(qp, 2)[1], 2.0 * T_I, atol=1e-9)
    admitted = 8.24 * math.sqrt(60.0) - 20.0
    np.testing.assert_allclose(row_bounds(qp, 3)[1], 20.0 + 3.0 * T_I + 8.24 * 3.0 + admitted,
                               atol=1e-9)
    assert qp.upper[0] == A_MAX  # holding recovers faster than r: u_0 is free


def test_violated_set_speed_in_acc_needs_the_comfortable_plan_and_a_tighter_first_input() -> None:
    """ACC (lambda_lo = 1, margin 0.3), set speed lowered to 20 m/s at v_h = 25 m/s, a_h = 0:
    e0 = 5 m/s. Shrinking at a_rec (5 - t) is out of reach of the lagging powertrain, so the
    allowed violation is the recovery plan's: u_prev = 0 tightened at j_rec, U_c = -0.125 k,
    giving v_i <= v(U_c)_i, i.e. the row's bound G_v U_c. Holding u_prev = 0 would not
    recover, so u_0 <= -j_rec T = -0.125."""
    mpc = Mpc(params())
    qp = mpc.problem(request(v_set=20.0, lo=VehiclePrediction(100.0, 25.0, 0.0),
                             lambda_lo=1.0, tracking_limits=False))
    U_c = -SF.recovery_jerk_mps3 * T * K1
    assert U_c[0] == pytest.approx(-0.125)
    settled = mpc.G_v + P0.powertrain.T_g * mpc.G_a  # the row bounds v + T_g a
    np.testing.assert_allclose(row_bounds(qp, 8)[1], settled @ U_c + 0.3, atol=1e-9)
    assert qp.upper[0] == pytest.approx(-0.125)
    # The same in CC: the bound sits the larger margin above, u_0 tightens as well.
    qp = mpc.problem(request(v_set=20.0))
    np.testing.assert_allclose(row_bounds(qp, 8)[1], settled @ U_c + 0.5, atol=1e-9)
    assert qp.upper[0] == pytest.approx(-0.125)


def test_growing_violation_is_never_relaxed_beyond_its_current_value() -> None:
    """Closing at 5 m/s on a leader 20 m ahead (THW wants 1.41 x 25 = 35.25 m): the allowed
    violation is capped at e0, so the row's bound is at most the free response's -5 t: the
    violation must not grow, the slack is paid as before."""
    mpc = Mpc(params())
    qp = mpc.problem(request(v_h=25.0, lo=VehiclePrediction(20.0, 20.0, 0.0), lambda_lo=1.0,
                             gentle_recovery=False))  # strict: while a takeover request stands
    e0 = 1.41 * 25.0 - 20.0
    free = -e0 - 5.0 * T_I
    up = row_bounds(qp, 0)[1]
    assert np.all(up <= free + e0 + 1e-9)
    assert np.all(up >= free - 1e-9)  # relaxed, not tightened
    assert qp.upper[0] == pytest.approx(-0.125)


def test_gentle_recovery_lets_a_cut_in_violation_grow_along_the_comfortable_plan() -> None:
    """The same cut-in without a takeover request: the Lo THW row may follow the plan that
    brakes at the recovery jerk (0.125 per step) down to -1.5 m/s^2 (reached at step 12, so
    within the horizon it is the plain ramp), growing beyond e0; the first input still has to
    tighten from u_prev = 0, but from u_prev = -2 it may release towards -1.5 at that jerk."""
    mpc = Mpc(params())
    lo = VehiclePrediction(20.0, 20.0, 0.0)
    strict = row_bounds(mpc.problem(request(v_h=25.0, lo=lo, lambda_lo=1.0,
                                            gentle_recovery=False)), 0)[1]
    qp = mpc.problem(request(v_h=25.0, lo=lo, lambda_lo=1.0))
    up = row_bounds(qp, 0)[1]
    e0 = 1.41 * 25.0 - 20.0
    assert np.all(up >= strict - 1e-9) and up[-1] > strict[-1] + 0.1  # it may grow now
    # the allowed violation at step i is the ramp plan's: e_hold - 0.125 sum_k G_s,ik (k+1)...
    ramp = -0.125 * np.arange(1.0, NP + 1)
    e_ramp = (1.41 * 25.0 - 20.0 + 5.0 * T_I) + (mpc.G_s + 1.41 * mpc.G_v) @ ramp
    np.testing.assert_allclose(up, -e0 - 5.0 * T_I + e_ramp, atol=1e-9)
    assert qp.upper[0] == pytest.approx(-0.125)
    braking = mpc.problem(request(v_h=25.0, lo=lo, lambda_lo=1.0, u_prev=-2.0))
    assert braking.upper[0] == pytest.approx(-1.875)  # -2 released at 0.125 towards -1.5


def test_set_speed_bound_margin_is_largest_where_v_set_is_the_target() -> None:
    """CC: v_set + 0.5 (set_speed_margin_mps); following: v_set + 0.3 (set_speed_margin_acc_mps,
    which the scaled CC margin 0.6 x 0.5 does not exceed at lambda_lo = 0.4)."""
    mpc = Mpc(params())
    cc = row_bounds(mpc.problem(request(v_h=25.0, v_set=25.0)), 8)[1]
    np.testing.assert_allclose(cc, 0.5, atol=1e-12)  # v <= v_set + 0.5, free response 25
    lo = VehiclePrediction(60.0, 25.0, 0.0)
    acc = row_bounds(mpc.problem(request(v_h=25.0, v_set=25.0, lo=lo, lambda_lo=1.0)), 8)[1]
    np.testing.assert_allclose(acc, 0.3, atol=1e-12)
    half = row_bounds(mpc.problem(request(v_h=25.0, v_set=25.0, lo=lo, lambda_lo=0.4)), 8)[1]
    np.testing.assert_allclose(half, 0.3, atol=1e-12)


def lag_loop(mpc: Mpc, make_req, steps: int, v0: float, a0: float = 0.0, u0: float = 0.0,
             disturbance: np.ndarray | None = None) -> list[tuple[float, float, float]]:
    """The lag plant of eq. 3 from (v0, a0, u0) with an additive acceleration disturbance;
    (v, a_des, distance travelled) per step."""
    pt = P0.powertrain
    v, a, u, x = v0, a0, u0, 0.0
    out = []
    for k in range(steps):
        u = mpc.solve(make_req(k, v, a, u, x)).a_des
        a += (pt.K_g * u - a) * T / pt.T_g
        v = max(v + (a + (0.0 if disturbance is None else disturbance[k])) * T, 0.0)
        x += v * T
        out.append((v, u, x))
    return out


def test_engaging_lcacc_inside_lds_safe_distance_does_not_brake_at_a_min() -> None:
    """The S2 state when LCACC engages (from an HIL run): Lo braking at 1.5 m/s^2, Ld 20.7 m
    ahead (eq. 11 wants 28.3 m) but 3.3 m/s faster, rear traffic present. Before constraint
    management the MPC braked at a_min within 0.4 s; now it follows Lo's braking."""
    mpc = Mpc(params())

    def req(k: int, v: float, a: float, u: float, x: float) -> MpcRequest:
        t = k * T
        return request(
            v_h=v, a_h=a, u_prev=u, v_set=25.0,
            lo=VehiclePrediction(35.49 + 19.07 * t - 0.75 * t * t - x, 19.07 - 1.5 * t, -1.5),
            ld=VehiclePrediction(20.65 + 23.61 * t - x, 23.61, 0.0),
            ro=VehiclePrediction(69.06 - 19.21 * t + x, 19.21, 0.0),
            rd=VehiclePrediction(47.04 - 20.67 * t + x, 20.67, 0.0),
            lambda_lo=1.0, lambda_ld=0.0)

    out = lag_loop(mpc, req, 60, 20.34, -1.26, -1.47)
    assert min(u for _, u, _ in out) > -2.0  # measured -1.38; before: -5.0


def test_set_speed_drop_of_30_kmh_decelerates_comfortably() -> None:
    """CC, 100 -> 70 km/h: the target ramps down at recovery_decel (1 m/s^2) and the first
    input tightens at the recovery jerk while holding would not follow it. Before: -5 m/s^2."""
    mpc = Mpc(params())
    v_set = 70 / 3.6
    out = lag_loop(mpc, lambda k, v, a, u, x: request(v_h=v, a_h=a, u_prev=u, v_set=v_set),
                   400, 100 / 3.6)
    a_des = [u for _, u, _ in out]
    assert min(a_des) > -2.0  # measured -1.875 at the onset, then about -1
    mean_decel = (100 / 3.6 - out[159][0]) / (160 * T)
    assert 0.7 < mean_decel < 1.3  # about the recovery deceleration
    assert out[-1][0] == pytest.approx(v_set, abs=0.1)
    tail = [v for v, _, _ in out[200:]]  # the last 0.4 m/s are approached gently, from above
    assert min(tail) > v_set - 0.05  # no undershoot
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(tail))  # monotone


def test_cruise_at_set_speed_is_smooth() -> None:
    """CC at v_set with a small random acceleration disturbance (0.05 m/s^2 rms): a_des stays
    small. Before (bound at v_set, exact penalty): a limit cycle with |a_des| up to 0.5 and
    the speed pinned just below v_set."""
    mpc = Mpc(params())
    v_set = 100 / 3.6
    noise = np.random.default_rng(1).normal(0.0, 0.05, 400)
    out = lag_loop(mpc, lambda k, v, a, u, x: request(v_h=v, a_h=a, u_prev=u, v_set=v_set),
                   400, v_set, disturbance=noise)
    a_des = np.array([u for _, u, _ in out])
    assert np.abs(a_des).max() < 0.05  # measured 0.017
    assert max(abs(v - v_set) for v, _, _ in out) < 0.1
    # Without disturbance: no motion at all (no self-excited cycle).
    quiet = lag_loop(Mpc(params()), lambda k, v, a, u, x: request(v_h=v, a_h=a, u_prev=u,
                                                                   v_set=v_set), 200, v_set)
    assert max(abs(u) for _, u, _ in quiet) < 1e-6


def test_following_a_far_leader_at_the_set_speed_is_smooth() -> None:
    """ACC (lambda_lo = 1) behind a leader 60 m ahead at the set speed: the distance term pulls
    H forward, the set-speed bound holds it. Bounding the predicted speed v limit-cycled at
    +-1.3 m/s^2 in `lcacc run s1` (the lag moves v mostly after the 0.5 s horizon, so the MPC
    overshot); bounding the settled speed v + T_g a keeps a_des small under a 0.05 m/s^2 rms
    disturbance (measured max 0.23) and H on its set speed."""
    v_set = 80 / 3.6
    noise = np.random.default_rng(2).normal(0.0, 0.05, 400)

    def make(k: int, v: float, a: float, u: float, x: float) -> MpcRequest:
        gap = 60.0 + v_set * (k + 1) * T - x
        return request(v_h=v, a_h=a, u_prev=u, v_set=v_set, lambda_lo=1.0,
                       lo=VehiclePrediction(gap, v_set, 0.0))

    out = lag_loop(Mpc(params()), make, 400, v_set, disturbance=noise)
    a_des = np.array([u for _, u, _ in out])
    assert np.abs(a_des).max() < 1.3  # the rise to v_set + 0.3 (measured 1.18), once
    assert np.abs(a_des[40:]).max() < 0.4  # then no cycle (measured 0.3)
    assert max(v for v, _, _ in out) < v_set + 0.4


def test_the_first_input_requirement_never_exceeds_the_cycles_jerk_limit() -> None:
    """A set speed 30 km/h below the speed with ISO's high-speed jerk (2.375 m/s^3 x 0.05 =
    0.119 per step, below the recovery jerk's 0.125): u_0 is capped at u_prev - 0.119, not
    -0.125, which the jerk row would have made infeasible (the ECU held a_des at 0)."""
    mpc = Mpc(params())
    req = request(v_h=27.8, v_set=19.4, a_bounds=(-3.325, 1.9), jerk_mps3=2.375)
    qp = mpc.problem(req)
    assert qp.upper[0] == pytest.approx(-2.375 * T)
    res = mpc.solve(req)
    assert res.ok and not res.fallback and res.a_des == pytest.approx(-2.375 * T)


# --- the product's coarse tail (timing.tail_steps) and decaying accelerations --------------
PRODUCT = Params()


def test_tail_condensed_prediction_equals_step_by_step() -> None:
    from lcacc_ecu.core.hostmodel import horizon

    tm = PRODUCT.timing
    hz = horizon(1.0, 0.45, T, NP, tm.tail_steps, tm.tail_dt_s)
    assert NP + tm.tail_steps == hz.P
    assert hz.t[NP - 1] == pytest.approx(NP * T)
    assert hz.t[-1] == pytest.approx(NP * T + tm.tail_steps * tm.tail_dt_s)  # 3.5 s
    rng = np.random.default_rng(5)
    for _ in range(10):
        x0 = rng.normal(size=3) * [5, 10, 1]
        U = rng.uniform(-5, 2, size=hz.P)
        x, states = x0.copy(), []
        for u, dt in zip(U, hz.dt, strict=True):  # u_k held over its own step
            Ad, Bd = discretise(1.0, 0.45, float(dt))
            x = Ad @ x + Bd * u
            states.append(x)
        X = np.array(states)
        np.testing.assert_allclose(hz.Phi_s @ x0 + hz.G_s @ U, X[:, 0], atol=1e-9)
        np.testing.assert_allclose(hz.Phi_v @ x0 + hz.G_v @ U, X[:, 1], atol=1e-9)
        np.testing.assert_allclose(hz.Phi_a @ x0 + hz.G_a @ U, X[:, 2], atol=1e-9)
    # the jerk limit of each input: one period before the first P + 1, a tail step's after
    steps = hz.jerk_steps
    assert steps[:NP + 1].tolist() == [1.0] * (NP + 1)
    np.testing.assert_allclose(steps[NP + 1:], tm.tail_dt_s / T)


def test_closing_speed_per_m_is_the_tracking_terms_own_gain_ratio() -> None:
    # the product's weights: 0.205 m/s^2 per m of distance error, 0.828 per m/s of speed
    # error (tools/fit_horizon_gains.py): the term closes at 0.205 / 0.828 = 0.25 m/s per m
    assert Mpc(PRODUCT)._closing_k == pytest.approx(0.205 / 0.828, rel=0.01)


def test_decaying_acceleration_hand_values() -> None:
    from lcacc_ecu.core.hostmodel import accel_response, stop_time

    t = np.array([1.0, 2.0])
    g, h = accel_response(t, 0.0)  # eq. 7: t^2/2, t
    np.testing.assert_allclose(g, [0.5, 2.0])
    np.testing.assert_allclose(h, [1.0, 2.0])
    g, h = accel_response(t, 1.0)  # h = 1 - e^-t, g = t - h
    np.testing.assert_allclose(h, [1 - math.exp(-1), 1 - math.exp(-2)])
    np.testing.assert_allclose(g, [math.exp(-1), 1 + math.exp(-2)])
    # 1 m/s braking at 2 m/s^2 decaying with 1 s sheds 2 (1 - e^-t): stopped at ln 2
    assert stop_time(1.0, -2.0, 1.0) == pytest.approx(math.log(2.0))
    assert stop_time(3.0, -2.0, 1.0) == math.inf  # it can shed at most 2 m/s
    assert stop_time(1.0, -2.0, 0.0) == pytest.approx(0.5)
    s, v = predict_vehicles(np.array([10.0, 0.0]), np.array([1.0, 5.0]), np.array([-2.0, 1.0]),
                            t, 1.0)
    np.testing.assert_allclose(v[0], [0.0, 0.0], atol=1e-12)  # stopped, never reversing
    stop = math.log(2.0)
    assert s[0, 0] == pytest.approx(10.0 + stop - 2.0 * (stop - 0.5))
    np.testing.assert_allclose(v[1], 5.0 + h)
    np.testing.assert_allclose(s[1], 5.0 * t + g)


def test_tail_opens_the_drivers_ranges_and_the_rear_rows_keeps_the_leaders() -> None:
    from lcacc_ecu.core.qpmaps import (
        ROW_LO_THW,
        ROW_LO_TTC,
        ROW_RD_THW,
        ROW_TRK_HI,
        ROW_TRK_LO,
        ROW_V_HI,
    )

    mpc = Mpc(PRODUCT)
    P, n = mpc.P, mpc.n
    lead = VehiclePrediction(gap_m=40.0, speed_mps=24.0, accel_mps2=0.0)
    rear = VehiclePrediction(gap_m=30.0, speed_mps=26.0, accel_mps2=0.0)
    qp = mpc.problem(request(lo=lead, rd=rear, lambda_lo=1.0))
    up, lo = qp.upper[n:].reshape(-1, P), qp.lower[n:].reshape(-1, P)
    for fam in (ROW_LO_THW, ROW_LO_TTC):  # the leader's safety: the whole horizon
        assert np.all(np.abs(up[fam]) < 1e6)
    for fam, bound in ((ROW_TRK_HI, up), (ROW_V_HI, up), (ROW_TRK_LO, lo), (ROW_RD_THW, lo)):
        assert np.all(np.abs(bound[fam, :NP]) < 1e6)  # the paper's steps: bound
        assert np.all(np.abs(bound[fam, NP:]) >= 1e30)  # the tail: open


def test_tail_plans_the_stop_behind_a_stopped_car() -> None:
    """3.5 s ahead the product's plan has nearly stopped at about the standstill distance;
    the paper's 0.5 s plan ends still at nearly the speed it has now."""
    d_safe = PRODUCT.following.d_safe
    for v, gap in ((5.0, 15.0), (8.0, 20.0), (10.0, 25.0)):
        x0 = np.array([0.0, v, 0.0])
        req = request(v_h=v, v_set=20.0, lo=VehiclePrediction(gap, 0.0, 0.0), lambda_lo=1.0)
        long, short = Mpc(PRODUCT), Mpc(P0.replace(tracking=PRODUCT.tracking))
        U = np.array(long.solve(req).plan)
        assert (long.Phi_v @ x0 + long.G_v @ U)[-1] < 0.2 * v  # 0.71 / 5, 0.75 / 8, 1.3 / 10
        assert np.min(gap - (long.Phi_s @ x0 + long.G_s @ U)) > d_safe - 1.0  # 4.5 .. 4.9 m
        U = np.array(short.solve(req).plan)
        assert (short.Phi_v @ x0 + short.G_v @ U)[-1] > v - 0.5


def sharing_requests(rng: np.random.Generator) -> list[MpcRequest]:
    """Requests across the assembly's branches: far, close (violated bounds), braking and
    stopping leaders (the explicit prediction), rear vehicles, a narrowed authority with
    u_prev outside it, its own jerk limit."""
    out = []
    for _ in range(120):
        v_h = float(rng.uniform(0.0, 35.0))

        def vehicle(gap_hi: float) -> VehiclePrediction | None:
            if rng.random() < 0.3:
                return None
            return VehiclePrediction(float(rng.uniform(2.0, gap_hi)),
                                     float(rng.uniform(0.0, 35.0)),
                                     float(rng.choice([0.0, rng.uniform(-6.0, 2.0)])))

        narrowed = rng.random() < 0.3
        out.append(request(
            v_h=v_h, a_h=float(rng.uniform(-3.0, 1.5)), u_prev=float(rng.uniform(-4.0, 2.0)),
            v_set=float(rng.uniform(5.0, 35.0)), time_gap_s=float(rng.choice([1.0, 1.5, 2.2])),
            lo=vehicle(150.0), ld=vehicle(150.0), ro=vehicle(60.0), rd=vehicle(60.0),
            lambda_lo=float(rng.uniform(0.0, 1.0)), lambda_ld=float(rng.uniform(0.0, 1.0)),
            safety=bool(rng.random() < 0.9), tracking_limits=bool(rng.random() < 0.8),
            a_bounds=(-1.5, 1.0) if narrowed else None,
            jerk_mps3=float(rng.uniform(1.0, 5.0)) if rng.random() < 0.3 else None,
            gentle_recovery=bool(rng.random() < 0.7)))
    return out


@pytest.mark.parametrize("profile", ["product", "paper"])
def test_a_cruising_plan_sharing_the_following_plans_work_poses_the_very_same_qp(
        profile: str) -> None:
    """The cruising MPC of the ACC arbitration copies, from the following MPC that just
    assembled the same request with weights, what does not depend on them (input and jerk
    bounds, the prediction's candidate bounds, the approach's admissions): its QP and its
    solution are bit for bit those of an MPC that assembles the cruising request alone, on
    every branch; a request its source did not assemble last, or one with weights, is
    assembled alone."""
    from lcacc_ecu.config import load_profile
    from lcacc_ecu.core.controller import without_weights

    p = load_profile(profile)
    follow, cruise, alone = Mpc(p), Mpc(p), Mpc(p)
    cruise.share_from(follow)
    requests = sharing_requests(np.random.default_rng(7))
    shared = 0
    for k, req in enumerate(requests):
        follow.solve(req)
        shared += follow._share_req is req
        # every 5th: the cruising request of another cycle than the one just assembled;
        # every 7th: the request itself, weights and all (the tracking rows are its own)
        creq = without_weights(requests[k - 1] if k % 5 == 4 else req)
        creq = req if k % 7 == 6 else creq
        a, b = cruise.problem(creq), alone.problem(creq)
        for name in ("f", "lower", "upper"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), (k, name)
        assert cruise.solve(creq) == dataclasses.replace(alone.solve(creq), solve_time_us=0.0)
    assert shared > 80  # the linear prediction's share; stopping leaders are assembled alone
    other = p.replace(tracking=dataclasses.replace(p.tracking, w_dd=2.0 * p.tracking.w_dd))
    for source in (Mpc(other), cruise):
        with pytest.raises(ValueError, match="same parameters"):
            cruise.share_from(source)
