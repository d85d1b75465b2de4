"""Closed-loop controller benchmark: per-step time (median, p99, max) and the solver's share.

The scenario is a pure-Python two-lane world, chosen so that the QP's constraints are often
active: the host follows a leader whose speed keeps changing, and every 20 s it changes lane
(weights ramp from Lo to Ld over 4 s) with leaders and rear vehicles present in both lanes, the
rear ones closing to below their safe distance. On completion the roles swap (Ld becomes Lo,
Rd becomes Ro) and the next change goes back. The plant is the lag model of eq. 3, integrated
outside the timed region; only the controller call is timed (``time.perf_counter_ns``).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np

from lcacc_ecu.core.controller import Controller, effective_time_gap
from lcacc_ecu.core.mpc import Mpc, MpcRequest, MpcResult, QpProblem, VehiclePrediction
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.qp import make_backend
from lcacc_ecu.core.types import (
    DriverInputs,
    HostState,
    Inputs,
    Lane,
    LaneCamera,
    ObjectTrack,
    TurnSignal,
)
from lcacc_ecu.stats import percentiles

LANE_CHANGE_PERIOD_S = 20.0
LANE_CHANGE_DURATION_S = 4.0
SIGNAL_LEAD_S = 1.0  # turn signal on this long before the host starts to move sideways
LANE_WIDTH_M = 3.5
V_SET_MPS = 27.0


@dataclass
class _Car:
    """A vehicle at absolute position ``x``. Leaders follow a speed profile
    v(t) = base + amp sin(2 pi t / period + phase); rear vehicles chase the host."""

    x: float
    v: float
    a: float
    base: float
    amp: float
    period: float
    phase: float

    def script(self, t: float) -> None:
        """Speed and acceleration of the scripted profile at time ``t``."""
        w = 2.0 * math.pi / self.period
        self.v = self.base + self.amp * math.sin(w * t + self.phase)
        self.a = self.amp * w * math.cos(w * t + self.phase)

    def chase(self, gap: float, v_host: float) -> None:
        """A close rear driver: aims at 1.2 s + 4 m behind the host (below the 1.78 s safe
        THW of Table II, so the rear constraints are active, but above the MSS of eq. 1, so
        lane changes are judged safe and LCACC runs)."""
        self.a = min(max(0.25 * (gap - (1.2 * self.v + 4.0)) + 0.6 * (v_host - self.v), -4.0),
                     1.5)


@dataclass(frozen=True, slots=True)
class WorldView:
    """What the controller is told in one step (SI units, gaps bumper to bumper)."""

    t: float
    v_h: float
    a_h: float
    lo: VehiclePrediction
    ld: VehiclePrediction
    ro: VehiclePrediction
    rd: VehiclePrediction
    phase: float  # lane-change progress 0..1 (0 = not changing)
    lambda_lo: float
    lambda_ld: float


class World:
    """Host on the lag model, two scripted leaders, two tailgating rear vehicles, periodic lane
    changes. A vehicle that drifts out of the interesting range is replaced by a new one at a
    typical distance (a new car appearing), so constraints stay active all run long."""

    LEAD_RANGE_M = (6.0, 110.0)
    REAR_RANGE_M = (4.0, 70.0)

    def __init__(self, params: Params, seed: int = 0) -> None:
        self._rng = np.random.default_rng(seed)
        self.T = params.timing.T
        self.T_g, self.K_g = params.powertrain.T_g, params.powertrain.K_g
        self.t = 0.0
        self.x_h, self.v_h, self.a_h = 0.0, 22.0, 0.0
        self.own_lead = self._leader(38.0)
        self.other_lead = self._leader(55.0)
        self.own_rear = _Car(-32.0, 22.0, 0.0, 0, 0, 1.0, 0)
        self.other_rear = _Car(-28.0, 23.0, 0.0, 0, 0, 1.0, 0)
        self.min_lead_gap_m = math.inf
        self.respawns = 0

    def _leader(self, gap: float) -> _Car:
        r = self._rng
        car = _Car(self.x_h + gap, 0.0, 0.0, base=float(r.uniform(19.0, 24.0)),
                   amp=float(r.uniform(1.5, 3.5)), period=float(r.uniform(12.0, 25.0)),
                   phase=float(r.uniform(0.0, 2.0 * math.pi)))
        car.script(self.t)
        return car

    def lane_change(self) -> tuple[int, int, TurnSignal]:
        """(origin lane index, direction, turn signal) of the current period: the host
        alternates between lane 0 and lane 1."""
        origin = int(self.t // LANE_CHANGE_PERIOD_S) % 2
        direction = 1 if origin == 0 else -1
        tau = self.t % LANE_CHANGE_PERIOD_S
        start = LANE_CHANGE_PERIOD_S - LANE_CHANGE_DURATION_S
        signal = TurnSignal.OFF
        if tau >= start - SIGNAL_LEAD_S:
            signal = TurnSignal.LEFT if direction > 0 else TurnSignal.RIGHT
        return origin, direction, signal

    def camera(self) -> tuple[float, int]:
        """(lateral offset from the current lane centre, lane index) of the host."""
        origin, direction, _ = self.lane_change()
        y = (origin + direction * self.phase()) * LANE_WIDTH_M
        index = math.floor(y / LANE_WIDTH_M + 0.5)
        return y - index * LANE_WIDTH_M, index

    def phase(self) -> float:
        """Lane-change progress in the current period (0 outside a change)."""
        tau = self.t % LANE_CHANGE_PERIOD_S - (LANE_CHANGE_PERIOD_S - LANE_CHANGE_DURATION_S)
        return min(max(tau / LANE_CHANGE_DURATION_S, 0.0), 1.0) if tau > 0 else 0.0

    def view(self) -> WorldView:
        x = self.x_h

        def pred(car: _Car, ahead: bool) -> VehiclePrediction:
            gap = car.x - x if ahead else x - car.x
            return VehiclePrediction(max(gap, 0.0), car.v, car.a)

        ph = self.phase()
        lam_ld = 0.0 if ph <= 0.0 else min(1.0, 1.5 * ph)
        lam_lo = 1.0 if ph <= 0.0 else max(0.0, 1.0 - 1.5 * ph)
        return WorldView(self.t, self.v_h, self.a_h, pred(self.own_lead, True),
                         pred(self.other_lead, True), pred(self.own_rear, False),
                         pred(self.other_rear, False), ph, lam_lo, lam_ld)

    def advance(self, a_des: float) -> None:
        """Integrate one sample (host lag model of eq. 3), swap roles when a lane change
        completes, replace vehicles that left their range."""
        T = self.T
        before = self.phase()
        for rear in (self.own_rear, self.other_rear):
            rear.chase(self.x_h - rear.x, self.v_h)
        self.a_h += (self.K_g * a_des - self.a_h) * T / self.T_g
        self.v_h = max(self.v_h + self.a_h * T, 0.0)
        self.x_h += self.v_h * T
        for car in (self.own_lead, self.other_lead, self.own_rear, self.other_rear):
            car.v = max(car.v + car.a * T, 0.0)
            car.x += car.v * T
        self.t += T
        for lead in (self.own_lead, self.other_lead):
            lead.script(self.t)
        if before > 0.0 and self.phase() == 0.0:  # lane change completed: roles swap
            self.own_lead, self.other_lead = self.other_lead, self.own_lead
            self.own_rear, self.other_rear = self.other_rear, self.own_rear
        self.min_lead_gap_m = min(self.min_lead_gap_m, self.own_lead.x - self.x_h)
        lo, hi = self.LEAD_RANGE_M
        if not lo <= self.other_lead.x - self.x_h <= hi:
            self.other_lead = self._leader(float(self._rng.uniform(20.0, 60.0)))
            self.respawns += 1
        if not lo <= self.own_lead.x - self.x_h <= hi:
            self.own_lead = self._leader(float(self._rng.uniform(30.0, 60.0)))
            self.respawns += 1
        lo, hi = self.REAR_RANGE_M
        for name in ("own_rear", "other_rear"):
            rear = getattr(self, name)
            if not lo <= self.x_h - rear.x <= hi:
                gap = float(self._rng.uniform(15.0, 40.0))
                setattr(self, name, _Car(self.x_h - gap, self.v_h, 0.0, 0, 0, 1.0, 0))
                self.respawns += 1


def _gear(v: float, params: Params) -> tuple[int, float]:
    """Highest gear keeping the engine at >= 1500 rpm, and its engine speed."""
    veh = params.vehicle
    wheel_rpm = v / veh.wheel_radius_m * 60.0 / (2.0 * math.pi)
    gear, rpm = 1, wheel_rpm * veh.final_drive * veh.gear_ratios[0]
    for i, ratio in enumerate(veh.gear_ratios):
        r = wheel_rpm * veh.final_drive * ratio
        if r >= 1500.0:
            gear, rpm = i + 1, r
    return gear, max(rpm, veh.engine_rpm[0])


def controller_inputs(world: World, view: WorldView, params: Params) -> Inputs:
    """The world as the ECU sees it after decoding and supervision (all valid and fresh)."""
    origin, direction, signal = world.lane_change()
    offset, index = world.camera()
    # Tracks are labelled relative to the host's current lane.
    other = Lane.LEFT if direction > 0 else Lane.RIGHT
    crossed = index != origin
    own_lane, dest_lane = (other, Lane.OWN) if crossed else (Lane.OWN, other)
    gear, rpm = _gear(view.v_h, params)

    def track(p: VehiclePrediction, lane: Lane, object_id: int) -> ObjectTrack:
        return ObjectTrack(present=True, valid=True, age_s=0.0, gap_m=p.gap_m,
                           rel_speed_mps=p.speed_mps - view.v_h, speed_mps=p.speed_mps,
                           accel_mps2=p.accel_mps2, lane=lane, object_id=object_id)

    return Inputs(
        t_s=view.t,
        host=HostState(valid=True, age_s=0.0, speed_mps=view.v_h, accel_mps2=view.a_h,
                       engine_speed_rpm=rpm, gear=gear),
        camera=LaneCamera(valid=True, age_s=0.0, lat_offset_m=offset,
                          lane_width_m=LANE_WIDTH_M, lane_index=index),
        driver=DriverInputs(valid=True, age_s=0.0, turn_signal=signal, acc_main=True,
                            set_speed_mps=V_SET_MPS, time_gap_s=1.5),
        lo=track(view.lo, own_lane, 1), ld=track(view.ld, dest_lane, 2),
        ro=track(view.ro, own_lane, 3), rd=track(view.rd, dest_lane, 4),
    )


def mpc_request(view: WorldView, v_set: float = V_SET_MPS, time_gap_s: float = 1.5) -> MpcRequest:
    """The MPC request of the LCACC controller for this view (both leaders, safety on)."""
    return MpcRequest(v_h=view.v_h, a_h=view.a_h, u_prev=0.0, v_set=v_set, time_gap_s=time_gap_s,
                      lo=view.lo, ld=view.ld, ro=view.ro, rd=view.rd,
                      lambda_lo=view.lambda_lo, lambda_ld=view.lambda_ld, safety=True)


def _stats(samples_ns: Sequence[int]) -> dict[str, float | None]:
    return percentiles(np.asarray(samples_ns, dtype=float) / 1000.0)


Stepper = Callable[[World, WorldView, float], tuple[float, float, bool]]


def _mpc_stepper(params: Params) -> Stepper:
    """Step over :class:`Mpc` alone: returns (a_des, solver time in us)."""
    mpc = Mpc(params, timer=time.perf_counter_ns)

    def step(world: World, view: WorldView, u_prev: float) -> tuple[float, float, bool]:
        res = mpc.solve(replace(mpc_request(view), u_prev=u_prev))
        return res.a_des, res.solve_time_us, res.fallback

    return step


def _controller_stepper(params: Params) -> Stepper:
    """Step over the whole :class:`Controller` cycle (modes, warning, weights, MPC, inverse
    model); the Inputs are built before the timed call."""
    ctrl = Controller(params, timer=time.perf_counter_ns)

    def step(world: World, view: WorldView, u_prev: float) -> tuple[float, float, bool]:
        inputs = controller_inputs(world, view, params)
        t0 = time.perf_counter_ns()
        out = ctrl.step(inputs)
        step.elapsed_ns = time.perf_counter_ns() - t0  # type: ignore[attr-defined]
        return out.a_des_mps2, out.solver_time_us, out.solver_fallback

    return step


_STEPPERS = {"controller": _controller_stepper, "mpc": _mpc_stepper}


def run_bench(solver: str = "osqp", steps: int = 2000, seed: int = 0, *,
              target: str = "controller") -> dict:
    """Run ``steps`` closed-loop steps and return the timing summary (microseconds).

    ``target`` "controller" times ``Controller.step`` on ``Inputs``; "mpc" times ``Mpc.solve``.
    """
    if steps < 1:
        raise ValueError("steps must be >= 1")
    if target not in _STEPPERS:
        raise ValueError(f"target must be one of {sorted(_STEPPERS)}")
    params = Params()
    params = params.replace(solver=replace(params.solver, backend=solver))
    world = World(params, seed)
    step = _STEPPERS[target](params)
    step_ns: list[int] = []
    solver_us: list[float] = []
    u = 0.0
    fallbacks = 0
    for _ in range(steps):
        view = world.view()
        t0 = time.perf_counter_ns()
        u, s_us, fell_back = step(world, view, u)
        fallbacks += fell_back
        elapsed = getattr(step, "elapsed_ns", None)
        step_ns.append(elapsed if elapsed is not None else time.perf_counter_ns() - t0)
        solver_us.append(s_us)
        world.advance(u)
    solver_ns = [int(s * 1000.0) for s in solver_us]
    return {
        "solver": solver,
        "steps": steps,
        "target": "Controller.step" if target == "controller" else "Mpc.solve",
        "step_us": _stats(step_ns),
        "step_mean_us": sum(step_ns) / steps / 1000.0,
        "solver_us": _stats(solver_ns),
        "solver_share": float(sum(solver_us) * 1000.0 / max(sum(step_ns), 1)),
        "fallbacks": fallbacks,
        "min_lead_gap_m": world.min_lead_gap_m,
        "respawns": world.respawns,
    }


#: (module, class or None, attribute, label): the phases of Controller.step that
#: :func:`step_breakdown` times. "of which" parts are inside the part above them; the plan
#: assembly, the backend call and the clipping run once per plan (twice a cycle while the ACC
#: arbitration solves both).
STEP_PARTS: tuple[tuple[str, str | None, str, str], ...] = (
    ("lcacc_ecu.core.controller", "Controller", "_smoothed",
     "object tracks and host speed (alpha-beta filters)"),
    ("lcacc_ecu.core.controller", None, "assess_lane_change", "lane-change warning (eq. 1-2)"),
    ("lcacc_ecu.core.controller", None, "mode_conditions", "mode conditions"),
    ("lcacc_ecu.core.controller", None, "next_state", "mode logic"),
    ("lcacc_ecu.core.controller", "Controller", "_request", "MPC request"),
    ("lcacc_ecu.core.controller", "Controller", "_lambdas", "  of which the fuzzy weights"),
    ("lcacc_ecu.core.controller", "Controller", "_authority",
     "  of which the authority (ISO 15622, AEB)"),
    ("lcacc_ecu.core.mpc", "Mpc", "_assemble", "QP assembly (f and bounds), every plan"),
    ("lcacc_ecu.core.mpc", "Mpc", "_approach", "  of which the approach bounds"),
    ("lcacc_ecu.core.mpc", "Mpc", "_manage", "  of which constraint management"),
    ("lcacc_ecu.core.qp", "DaqpBackend", "solve", "QP backend call, every plan (DAQP)"),
    ("lcacc_ecu.core.qp_osqp", "OsqpBackend", "solve", "QP backend call, every plan (OSQP)"),
    ("lcacc_ecu.core.mpc", None, "clip_plan", "plan clipping, every plan"),
    ("lcacc_ecu.core.controller", None, "arbitrate", "plan arbitration"),
    ("lcacc_ecu.core.controller", "Controller", "_kinematic_floor", "kinematic floor"),
    ("lcacc_ecu.core.inverse", "InverseModel", "actuate", "inverse longitudinal model"),
)


@contextmanager
def timed_parts(parts: Sequence[tuple[str, str | None, str, str]]) -> Iterator[dict[str, float]]:
    """Wrap each (module, class or None, attribute, label) with a wall-clock accumulator while
    the block runs and yield the seconds spent per label: where a loop's time goes, at a
    fraction of cProfile's per-call cost (~0.3 us a wrapped call). A part is looked up where
    its callers find it (a function imported into a module is patched in that module)."""
    spent: dict[str, float] = {}
    restore = []

    def wrap(original: Callable, label: str) -> Callable:
        @functools.wraps(original)
        def timed(*args: object, **kwargs: object) -> object:
            t = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - t
        return timed

    try:
        for module, owner, attr, label in parts:
            target = importlib.import_module(module)
            target = getattr(target, owner) if owner else target
            original = getattr(target, attr)
            restore.append((target, attr, original))
            setattr(target, attr, wrap(original, label))
        yield spent
    finally:
        for target, attr, original in reversed(restore):
            setattr(target, attr, original)


def step_breakdown(solver: str = "daqp", steps: int = 2000, seed: int = 0) -> dict:
    """:func:`run_bench`'s closed loop with each of :data:`STEP_PARTS` timed: the wrapped
    step's mean and each part's mean per step (microseconds; parts that never ran are left
    out)."""
    with timed_parts(STEP_PARTS) as spent:
        res = run_bench(solver, steps, seed)
    order = [label for *_, label in STEP_PARTS]
    return {"solver": solver, "steps": steps, "step_mean_us": res["step_mean_us"],
            "parts_us": {k: 1e6 * spent[k] / steps for k in order if k in spent}}


def format_breakdown(result: dict) -> str:
    """Human-readable :func:`step_breakdown`."""
    mean = result["step_mean_us"]
    lines = [f"Controller.step by part, solver {result['solver']}, {result['steps']} steps: "
             f"mean {mean:.1f} us with the timers"]
    for label, us in result["parts_us"].items():
        lines.append(f"  {label:<52}{us:8.1f} us {100.0 * us / mean:4.0f} %")
    return "\n".join(lines)


def _recording(mpc: Mpc, sink: list[QpProblem]) -> None:
    """Make ``mpc`` append the QP of every request it solves to ``sink`` (instance patch)."""
    solve = mpc.solve

    def recorded(req: MpcRequest) -> MpcResult:
        sink.append(mpc.problem(req))
        return solve(req)

    mpc.solve = recorded  # type: ignore[method-assign]


def record_problems(steps: int = 2000, seed: int = 0, *, target: str = "controller"
                    ) -> list[QpProblem]:
    """The QPs the benchmark's closed loop poses, in order (driven by DAQP, the exact one)."""
    params = Params()
    params = params.replace(solver=replace(params.solver, backend="daqp"))
    world = World(params, seed)
    sink: list[QpProblem] = []
    if target == "controller":
        ctrl = Controller(params)
        # test equipment may look inside: the following MPC of the default gap
        tau = effective_time_gap(params.following.tau, params)
        _recording(ctrl.mpc_pair(tau)[0], sink)
    else:
        mpc = Mpc(params)
        _recording(mpc, sink)
    u = 0.0
    for _ in range(steps):
        view = world.view()
        if target == "controller":
            u = ctrl.step(controller_inputs(world, view, params)).a_des_mps2
        else:
            u = mpc.solve(replace(mpc_request(view), u_prev=u)).a_des
        world.advance(u)
    return sink


def _replay(name: str, problems: Sequence[QpProblem]) -> tuple[list, list[int], list[int]]:
    """Solve ``problems`` in order on one warm-started backend, H handed over only when it
    changed (as :class:`Mpc` does): solutions (None on failure), iterations, times in ns."""
    first = problems[0]
    solver = replace(Params().solver, backend=name)
    be = make_backend(name, first.H, first.A, first.lower, first.upper, solver)
    xs, its, ns = [], [], []
    last_H = None
    for qp in problems:
        H = None if last_H is not None and np.array_equal(qp.H, last_H) else qp.H
        last_H = qp.H
        t0 = time.perf_counter_ns()
        sol = be.solve(qp.f, qp.lower, qp.upper, H)
        ns.append(time.perf_counter_ns() - t0)
        xs.append(sol.x if sol.ok else None)
        its.append(sol.iterations)
        if not sol.ok:
            last_H = None  # as Mpc: hand H over again after a failure
    return xs, its, ns


def compare_backends(solver: str = "osqp", steps: int = 2000, seed: int = 0, *,
                     target: str = "controller") -> dict:
    """Replay the benchmark's recorded QPs through ``solver`` and DAQP (exact): failures and
    the first input's error against DAQP, iterations and backend time (microseconds)."""
    problems = record_problems(steps, seed, target=target)
    ref, _, _ = _replay("daqp", problems)
    xs, its, ns = _replay(solver, problems)
    errs = [abs(float(x[0]) - float(r[0])) for x, r in zip(xs, ref, strict=True)
            if x is not None and r is not None]
    e = np.asarray(errs if errs else [0.0])
    return {
        "solver": solver,
        "steps": len(problems),
        "target": "Controller.step" if target == "controller" else "Mpc.solve",
        "failures": sum(x is None for x in xs),
        "u0_err": percentiles(e),
        "u0_err_over_1e-3": int((e > 1e-3).sum()),
        "iterations": {"median": float(np.median(its)), "max": int(max(its))},
        "solve_us": _stats(ns),
    }


def format_table(result: dict) -> str:
    """Human-readable summary of one :func:`run_bench` result."""
    lines = [f"controller benchmark: {result['target']}, solver {result['solver']}, "
             f"{result['steps']} closed-loop steps",
             f"{'':12}{'median':>10}{'p99':>10}{'max':>10}   (us)"]
    for key, label in (("step_us", "step"), ("solver_us", "solver")):
        s = result[key]
        lines.append(f"{label:12}{s['median']:10.1f}{s['p99']:10.1f}{s['max']:10.1f}")
    lines.append(f"solver share of step time: {100.0 * result['solver_share']:.0f} %; "
                 f"fallbacks (solver failed): {result['fallbacks']}")
    return "\n".join(lines)


def format_compare(result: dict) -> str:
    """Human-readable summary of one :func:`compare_backends` result."""
    e, t = result["u0_err"], result["solve_us"]
    return "\n".join([
        f"replay of {result['steps']} recorded QPs ({result['target']}): {result['solver']} "
        "against DAQP (exact)",
        f"failures: {result['failures']}; first-input error median {e['median']:.1e}, "
        f"p99 {e['p99']:.1e}, max {e['max']:.1e} m/s^2 ({result['u0_err_over_1e-3']} over 1e-3)",
        f"iterations median {result['iterations']['median']:.0f}, max "
        f"{result['iterations']['max']}; backend time median {t['median']:.1f}, "
        f"p99 {t['p99']:.1f}, max {t['max']:.1f} us",
    ])


def main(argv: Sequence[str] | None = None) -> int:
    """``lcacc bench [--solver osqp|daqp] [--steps N] [--seed S] [--target T] [--json]
    [--compare | --breakdown]``."""
    ap = argparse.ArgumentParser(prog="lcacc bench", description=__doc__.splitlines()[0])
    ap.add_argument("--solver", choices=("osqp", "daqp"), default="daqp")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--target", choices=sorted(_STEPPERS), default="controller",
                    help="time the whole controller cycle (default) or the MPC alone")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--compare", action="store_true",
                    help="replay the recorded QPs through the solver and DAQP: failures and "
                    "first-input error against DAQP")
    ap.add_argument("--breakdown", action="store_true",
                    help="time the phases of Controller.step (mean per step)")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error("--steps must be >= 1")
    if args.breakdown:
        parts = step_breakdown(args.solver, args.steps, args.seed)
        print(json.dumps(parts) if args.json else format_breakdown(parts))
        return 0
    if args.compare:
        result = compare_backends(args.solver, args.steps, args.seed, target=args.target)
        print(json.dumps(result) if args.json else format_compare(result))
        return 0
    result = run_bench(args.solver, args.steps, args.seed, target=args.target)
    print(json.dumps(result) if args.json else format_table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
