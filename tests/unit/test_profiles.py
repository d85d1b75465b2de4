"""Two calibrations of one ECU: the product (package defaults) and the paper's controller.

The product profile must be the package defaults exactly (a product change never moves the
paper's figures, and the profile mechanism must not move the product's); the paper profile
differs in the switches its file names and nowhere else, and each switch does what the paper
says.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from click.testing import CliRunner
from test_controller import camera, driver, host, obj

from hil.cli import main
from lcacc_ecu.config import PROFILE_DIR, load_params, load_profile
from lcacc_ecu.core.controller import Controller, hold_gap
from lcacc_ecu.core.params import PROFILES, ParamError, Params, describe
from lcacc_ecu.core.types import Inputs, Mode, Plan

PAPER_SWITCHES = {
    "profile": "paper",
    "following.gap_model": "eq6",
    "modes.plan_arbitration": False,
    "envelope.iso_limits": False,
    "envelope.rd_brake_bound": False,
    "safety.leader_thw_fraction": 1.0,
    "tracking.max_close_error_m": 1000.0,
    # eq. 9's weights on the paper's 10-step horizon, eq. 7's constant accelerations
    "tracking.w_dd": 6.0,
    "tracking.w_dv": 4.0,
    "timing.tail_steps": 0,
    "timing.accel_tau_s": 0.0,
    # eq. 11's TTC bound and eq. 9's distance term as written, also far behind a leader
    "safety.approach_decel_mps2": 0.0,
    "tracking.closing_decel_mps2": 0.0,
    # the object filter the paper's figures were reproduced with (the product's is lower)
    "tracks.speed_gain": 0.08,
    "tracks.accel_gain": 0.15,
    # the paper's inverse model: the engine's drag in every gear, no first-gear creep line
    "vehicle.creep_line": False,
}


def test_every_shipped_profile_loads_and_product_is_the_package_defaults() -> None:
    assert {p.stem for p in PROFILE_DIR.glob("*.toml")} == set(PROFILES)
    assert load_profile("product") == Params()
    assert Params().profile == "product"


def test_the_paper_profile_differs_exactly_in_its_switches() -> None:
    product = {name: value for name, value, _, _ in describe(Params())}
    paper = {name: value for name, value, _, _ in describe(load_profile("paper"))}
    assert {k: v for k, v in paper.items() if product[k] != v} == PAPER_SWITCHES


def test_eq6_as_written_against_the_iso_time_gap() -> None:
    product, paper = Params(), load_profile("paper")
    # tau 1.5 s at 20 m/s: ISO's time gap 30 m; eq. 6, tau v + d_safe: 30 + 5 = 35 m
    assert hold_gap(1.5, 20.0, product) == pytest.approx(30.0)
    assert hold_gap(1.5, 20.0, paper) == pytest.approx(35.0)
    # at 2 m/s the standstill distance governs the product (max(3, 5)); the paper adds it
    assert hold_gap(1.5, 2.0, product) == pytest.approx(5.0)
    assert hold_gap(1.5, 2.0, paper) == pytest.approx(8.0)


def _steps(params: Params, inputs: Inputs, n: int = 3):
    ctrl = Controller(params)
    return ctrl, [ctrl.step(dataclasses.replace(inputs, t_s=0.05 * k)) for k in range(n)]


def test_the_paper_has_one_dual_target_mpc_the_product_arbitrates() -> None:
    far = Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(set_speed_mps=25.0),
                 lo=obj(110.0, 30.0))  # a far, faster leader at the set speed
    _, product = _steps(Params(), far)
    _, paper = _steps(load_profile("paper"), far)
    assert product[-1].mode == paper[-1].mode == Mode.ACC
    assert product[-1].plan == Plan.CRUISING  # the set speed governs
    assert paper[-1].plan == Plan.FOLLOWING and paper[-1].weights_eff == (1.0, 0.0, 0.0)
    assert paper[-1].a_des_mps2 > product[-1].a_des_mps2 + 0.05  # closing the 110 m gap
    assert {o.profile for o in product} == {"product"}
    assert {o.profile for o in paper} == {"paper"}


def test_the_paper_has_neither_iso_envelope_nor_takeover_request() -> None:
    """A leader 25 m ahead at 60 km/h under a 100 km/h host needs more than ISO 15622's
    3.5 m/s^2: the product raises a takeover request and may brake to its hard limit; the
    paper's bounds are comfort.a_min..a_max and the jerk limit, and nobody is warned."""
    close = Inputs(t_s=0.0, host=host(100 / 3.6), camera=camera(), driver=driver(),
                   lo=obj(25.0, 60 / 3.6))
    ctrl, out = _steps(Params(), close, 4)
    assert out[-1].takeover
    pctrl, pout = _steps(load_profile("paper"), close, 4)
    assert not any(o.takeover for o in pout)
    c = pctrl.params.comfort
    req = pctrl.request(pctrl.state, dataclasses.replace(close, t_s=0.2), 0.0)
    assert req.a_bounds == (c.a_min, c.a_max) and req.jerk_mps3 == c.j_max
    assert ctrl.request(ctrl.state, dataclasses.replace(close, t_s=0.2), 0.0).a_bounds != \
        (c.a_min, c.a_max)


def test_a_parameter_file_overrides_a_profile_but_cannot_switch_it(tmp_path: Path) -> None:
    f = tmp_path / "p.toml"
    f.write_text('profile = "paper"\n[following]\ntau = 1.8\n')
    assert load_params(f, load_profile("paper")).following.tau == 1.8
    assert load_params(f, load_profile("paper")).following.gap_model == "eq6"
    with pytest.raises(ParamError, match="--profile paper"):
        load_params(f)  # on the product profile


def test_cli_profile_choice_is_checked() -> None:
    res = CliRunner().invoke(main, ["run", "s1", "--profile", "thesis"])
    assert res.exit_code == 2 and "'product', 'paper'" in res.output
