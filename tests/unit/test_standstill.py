"""Stopping behind a standing car: the ACC stops at the standstill distance, holds, never asks
to accelerate towards it, and follows the leader away again (product profile)."""

from __future__ import annotations

import math

from test_controller import camera, driver, host, obj

from lcacc_ecu.core.controller import Controller
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Inputs

P = Params()
E, D_SAFE, T = P.envelope, P.following.d_safe, P.timing.T


def _inputs(t: float, gap: float, v: float, v_lo: float, a_lo: float = 0.0) -> Inputs:
    return Inputs(t_s=t, host=host(v), camera=camera(index=0),
                  driver=driver(set_speed_mps=15.0, time_gap_s=1.5), lo=obj(gap, v_lo, a_lo))


def test_the_floor_brakes_for_the_stop_at_d_safe_by_hand() -> None:
    # 10 m/s (the ACC engages above 30 km/h), a car standing 40 m ahead: stopping at d_safe =
    # 5 m needs 100 / (2 x 35) = 1.43 m/s^2; the ACC brakes at least 1.3 x that once its jerk
    # limit lets it
    ctrl = Controller(P)
    outs = [ctrl.step(_inputs(T * k, 40.0, 10.0, 0.0)) for k in range(40)]
    assert outs[-1].mode.name == "ACC"
    assert all(o.a_des_mps2 <= 1e-9 for o in outs)  # never towards the standing car
    assert outs[-1].a_des_mps2 <= -E.takeover_brake_factor * 100.0 / 70.0 + 1e-6
    assert not any(o.takeover for o in outs)  # inside the ACC's authority: no emergency


def _drive(params: Params, gap: float, v: float, seconds: float,
           leader_starts_s: float = 1e9) -> list[tuple[float, float, float, float]]:
    """A closed loop with an ideal car (a = a_des after the MPC's own lag): (t, v, gap, a_des)."""
    ctrl, a, v_lo, rows = Controller(params), 0.0, 0.0, []
    lag = 1.0 - math.exp(-T / params.powertrain.T_g)
    for k in range(int(seconds / T)):
        t = k * T
        a_lo = 1.0 if t >= leader_starts_s else 0.0
        out = ctrl.step(_inputs(t, gap, v, v_lo, a_lo))
        a += lag * (out.a_des_mps2 - a)
        v = max(v + a * T, 0.0)
        a = a if v > 0.0 else min(a, 0.0)
        v_lo += a_lo * T
        gap += (v_lo - v) * T
        rows.append((t, v, gap, out.a_des_mps2))
    return rows


def test_it_comes_to_rest_at_the_standstill_distance_and_holds() -> None:
    rows = _drive(P, gap=40.0, v=10.0, seconds=20.0)
    rest = next(r for r in rows if r[1] < 0.01)
    assert rest[0] < 12.0
    assert D_SAFE - 0.5 <= rest[2] <= D_SAFE + 2.0
    held = [r for r in rows if r[0] > rest[0] + 1.0]
    assert held and all(r[1] < 0.01 for r in held)  # no creeping
    assert all(r[3] <= -E.standstill_hold_mps2 + 1e-9 for r in held)  # braked, not balanced
    assert all(r[3] <= 1e-9 for r in rows)  # never asked to accelerate towards it


def test_it_follows_the_leader_away() -> None:
    rows = _drive(P, gap=40.0, v=10.0, seconds=20.0, leader_starts_s=14.0)
    assert any(r[3] > 0.3 for r in rows if 14.0 < r[0] < 16.0)
    assert rows[-1][1] > 3.0 and rows[-1][2] > D_SAFE

