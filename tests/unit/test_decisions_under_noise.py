"""Discrete decisions that rounding cannot flip (issue: green on every CPU).

The ECU's inputs arrive bit-exact from the DBC on every machine, but its QP data go through
BLAS, whose kernels round differently per CPU (OpenBLAS picks them at run time): the MPC's
plans differ by ~1e-13 m/s^2 between an Intel and an AMD core. Any discrete output computed
from such floats with a bare comparison is then machine-dependent. This test records the
inputs the controller saw in real runs (in-process lock-step, so every frame went through the
DBC), replays them through a fresh controller, and through one whose QP solutions and inputs
are perturbed by 1e-12 relative - far more than the CPUs differ - and requires every discrete
output of every cycle to be the same.
"""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Callable
from typing import Any

import pytest

from hil.rig.inproc import run_inproc
from hil.rig.launcher import RunConfig
from hil.scenario.schema import load_scenario
from lcacc_ecu.can.codec import decode
from lcacc_ecu.can.contract import Contract
from lcacc_ecu.core.controller import Controller, arbitrate
from lcacc_ecu.core.mpc import Mpc, MpcResult
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Inputs, Outputs, Plan

#: Runs that cover the decisions: the ACC arbitration and the lane-change weights (s1, s2),
#: the MSS warning and a refused change, an abort, a takeover request, a cut-in, and a lost
#: leader coasted while braking (fault_lo_lost_braking: modes rule 5), stop and go.
SCENARIOS = ("s1", "s2", "unsafe_lane_change", "aborted_lane_change", "lead_emergency_brake",
             "cut_in", "fault_lo_lost_braking", "stop_and_go", "fault_lo_lost_long")
#: Runs whose inputs sit exactly on a threshold of the inputs alone (signal_while_closing: H
#: 18.00 m/s, Lo 17.00, against the MSS hold gap's 1.0 m/s closing): decided the same on every
#: machine, since the inputs are the DBC's bits, but not under perturbed inputs. Here only the
#: MPC's plans - the part that goes through BLAS - are perturbed.
PLAN_NOISE_ONLY = ("signal_while_closing",)
RELATIVE = 1e-12
CONTRACT = Contract()


def discrete(out: Outputs) -> tuple[Any, ...]:
    """Everything the ECU decides rather than computes, and its command as the bus carries
    it: quantised to the DBC's steps (codec.untied), a_des, throttle and brake are
    decisions too."""
    return (out.mode, out.plan, out.warning, out.warning_mask, out.takeover, out.degraded,
            out.valid, out.coop, out.solver_ok, out.solver_fallback, out.time_gap_s,
            command_steps(out))


def command_steps(out: Outputs) -> tuple[object, ...]:
    """THROTTLE_ANGLE, BRAKE_PRESSURE and A_DES as ECU_CMD carries them."""
    _, sent = decode(CONTRACT.encode_outputs(out, step=0)[-1])
    return sent["THROTTLE_ANGLE"], sent["BRAKE_PRESSURE"], sent["A_DES"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Inputs]]:
    """The inputs the controller stepped on in each scenario's in-process run, from the
    master's first sync on (the node resets the controller there)."""
    runs: dict[str, list[Inputs]] = {}
    step, reset = Controller.step, Controller.reset
    seen: list[Inputs] = []

    def spy_step(self: Controller, inputs: Inputs) -> Outputs:
        seen.append(inputs)
        return step(self, inputs)

    def spy_reset(self: Controller) -> None:
        seen.clear()
        reset(self)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Controller, "step", spy_step)
        mp.setattr(Controller, "reset", spy_reset)
        for name in SCENARIOS + PLAN_NOISE_ONLY:
            seen.clear()
            out = tmp_path_factory.mktemp(name)
            result = run_inproc(RunConfig(load_scenario(name), name, out_dir=out / "run"))
            assert result.summary["completed"], result.summary["error"]
            runs[name] = list(seen)
    return runs


def _jitter(rng: random.Random) -> float:
    return 1.0 + rng.choice((-1.0, 1.0)) * RELATIVE * rng.uniform(0.5, 1.0)


def perturbed(value: Any, rng: random.Random) -> Any:
    """``value`` with every float field (recursively through dataclasses) scaled by
    1 +- ~1e-12; times, booleans and integers untouched."""
    if isinstance(value, float):
        return value * _jitter(rng)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        changes = {f.name: perturbed(getattr(value, f.name), rng)
                   for f in dataclasses.fields(value) if f.name != "t_s"}
        return dataclasses.replace(value, **changes)
    return value


class NoisyController(Controller):
    """A controller whose MPCs' plans come out scaled by 1 +- ~1e-12 (another CPU's BLAS)."""

    def __init__(self, params: Params, rng: random.Random) -> None:
        self._rng = rng
        super().__init__(params)

    def mpc_pair(self, tau_s: float) -> tuple[Mpc, Mpc]:
        pair = self._mpcs.get(tau_s)
        if pair is None:
            pair = super().mpc_pair(tau_s)
            for mpc in pair:
                mpc.solve = self._noisy(mpc.solve)  # type: ignore[method-assign]
        return pair

    def _noisy(self, solve: Callable[[Any], MpcResult]) -> Callable[[Any], MpcResult]:
        def noisy_solve(req: Any) -> MpcResult:
            res = solve(req)
            plan = tuple(u * _jitter(self._rng) for u in res.plan)
            return dataclasses.replace(res, a_des=plan[0], plan=plan)
        return noisy_solve


def decisions(ctrl: Controller, inputs: list[Inputs],
              transform: Callable[[Inputs], Inputs] = lambda i: i) -> list[tuple[Any, ...]]:
    return [discrete(ctrl.step(transform(i))) for i in inputs]


def assert_same(exact: list[tuple[Any, ...]], noisy: list[tuple[Any, ...]],
                inputs: list[Inputs], run: str, how: str) -> None:
    """Every cycle decided alike; else name the first one that was not."""
    first = next((k for k, (a, b) in enumerate(zip(exact, noisy, strict=True)) if a != b), None)
    assert first is None, (
        f"{run}: cycle {first} (t = {inputs[first].t_s:.2f} s) decided {noisy[first]} {how}, "
        f"{exact[first]} without")


@pytest.mark.parametrize("name", SCENARIOS)
def test_discrete_outputs_do_not_hinge_on_rounding(recorded, name: str) -> None:
    inputs = recorded[name]
    assert len(inputs) > 100, "the run gave the controller too few cycles to judge"
    exact = decisions(Controller(Params()), inputs)
    # the recorded run is itself a replay target: the same decisions again, bit for bit
    assert decisions(Controller(Params()), inputs) == exact
    for seed in range(2):
        rng = random.Random(f"{name}-{seed}")
        noisy = decisions(NoisyController(Params(), rng), inputs, lambda i, r=rng: perturbed(i, r))
        assert_same(exact, noisy, inputs, f"{name}, seed {seed}", "under 1e-12 noise")
    plans = {d[1] for d in exact}
    if name in ("s1", "s2"):  # the arbitration was exercised, both ways
        assert {Plan.FOLLOWING, Plan.CRUISING} <= plans


@pytest.mark.parametrize("name", PLAN_NOISE_ONLY)
def test_the_command_does_not_hinge_on_the_last_bits_of_the_plans(recorded, name: str) -> None:
    """A command the MPC drove onto the ISO lower bound is not "left beyond it" by the
    emergency function (controller.BEYOND_AUTHORITY_MPS2): the release keeps the ACC's jerk."""
    inputs = recorded[name]
    exact = decisions(Controller(Params()), inputs)
    for seed in range(2):
        noisy = decisions(NoisyController(Params(), random.Random(f"{name}-{seed}")), inputs)
        assert_same(exact, noisy, inputs, f"{name}, seed {seed}",
                    "with the plans perturbed by 1e-12")


def test_arbitration_ties_are_decided_by_the_horizon_then_by_the_last_plan() -> None:
    tie = 1e-3
    ramp = (0.1, 0.2, 0.3)
    assert arbitrate((0.5, 0.5, 0.5), (0.1, 0.1, 0.1), Plan.FOLLOWING, tie) == Plan.CRUISING
    assert arbitrate((0.1, 0.1, 0.1), (0.5, 0.5, 0.5), Plan.CRUISING, tie) == Plan.FOLLOWING
    # first inputs on the same jerk ramp, 1e-13 apart either way: the horizon decides
    for eps in (1e-13, -1e-13):
        lower_later = (0.1 + eps, 0.2, 0.2)
        assert arbitrate(lower_later, ramp, Plan.CRUISING, tie) == Plan.FOLLOWING
        assert arbitrate(ramp, lower_later, Plan.FOLLOWING, tie) == Plan.CRUISING
        # alike over the whole horizon: the last plan stays; engaging, the follower governs
        same = tuple(u + eps for u in ramp)
        for previous in (Plan.FOLLOWING, Plan.CRUISING):
            assert arbitrate(same, ramp, previous, tie) == previous
            assert arbitrate(ramp, same, previous, tie) == previous
        assert arbitrate(same, ramp, Plan.NONE, tie) == Plan.FOLLOWING
    # just beyond the tie band the smaller first input wins whatever came before
    assert arbitrate((0.1 + 1.01 * tie, 0, 0), (0.1, 1, 1), Plan.FOLLOWING, tie) == Plan.CRUISING

