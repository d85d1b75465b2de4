"""The emergency-brake function judged against the truth (hil/judge/aeb.py): hand values."""

from __future__ import annotations

import pytest

from hil.judge.expectations import Expectation, evaluate
from hil.judge.registry import KINDS
from lcacc_ecu.core.envelope import required_decel
from lcacc_ecu.core.params import Params

P = Params()


def rows(n: int, dt: float = 0.05, **cols: object) -> list[dict]:
    """n automatic-mode rows every dt; each column a constant or a per-row list."""
    base: dict = {"v_host_mps": 20.0, "a_des_mps2": 0.0, "mode": "ACC", "lc_phase": "none",
                  "aeb_stage": 0.0, "gap_ld_m": float("nan"), "v_ld_mps": float("nan"), **cols}
    return [{"t_s": round(dt * i, 10),
             **{k: (v[i] if isinstance(v, list) else v) for k, v in base.items()}}
            for i in range(n)]


def parts(data: list[dict]) -> dict:
    return {r.name.split(".", 1)[1]: r for r in
            evaluate([Expectation("aeb", "aeb", KINDS["aeb"].defaults())], data, P)}


def test_no_emergency_braking_judges_that_none_was_false_and_leaves_overbraking_unjudged():
    r = parts(rows(40, v_host_mps=25.0, gap_lo_m=40.0, v_lo_mps=25.0, a_lo_mps2=0.0))
    assert r["unjustified"].passed and r["unjustified"].value == 0.0 and r["unjustified"].judged
    assert r["overbraking"].passed and r["overbraking"].value is None
    assert not r["overbraking"].judged


def test_braking_for_a_stopped_car_is_justified_and_within_the_need():
    # 25 m/s, a stopped car 40 m ahead: 625 / 76 = 8.2 m/s^2 (ISO limit 3.5), braking at 7
    stage = [0.0] * 10 + [3.0] * 30
    r = parts(rows(40, v_host_mps=25.0, gap_lo_m=40.0, v_lo_mps=0.0, a_lo_mps2=0.0,
                   aeb_stage=stage, a_des_mps2=-7.0))
    assert r["unjustified"].passed and r["unjustified"].value == 0.0
    assert r["overbraking"].value == pytest.approx(7.0 - (1.3 * 625.0 / 76.0 + 1.0), abs=1e-3)


def test_braking_the_acc_could_handle_is_unjustified_and_hard_braking_overbrakes():
    # same speed, the leader braking at 3 m/s^2 40 m ahead: 2.18 m/s^2 (< 0.8 x 3.5 = 2.8)
    need = required_decel(40.0, 25.0, 25.0, -3.0, 2.0)
    stage = [0.0] * 10 + [2.0] * 30
    r = parts(rows(40, v_host_mps=25.0, gap_lo_m=40.0, v_lo_mps=25.0, a_lo_mps2=-3.0,
                   aeb_stage=stage, a_des_mps2=-7.0))
    assert not r["unjustified"].passed and r["unjustified"].value == 1.0
    assert not r["overbraking"].passed
    assert r["overbraking"].value == pytest.approx(7.0 - (1.3 * need + 1.0), abs=1e-3)
