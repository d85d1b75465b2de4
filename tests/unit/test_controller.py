"""The composed controller: closed loop against a braking leader, modes, requests, determinism."""

import dataclasses
import math

import pytest

from lcacc_ecu.core.controller import Controller
from lcacc_ecu.core.inverse import forward_accel
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import (
    Degraded,
    DriverInputs,
    HostState,
    Inputs,
    LaneCamera,
    Mode,
    ObjectTrack,
    Outputs,
    Plan,
    Role,
    TurnSignal,
)

P = Params()
V0 = 100 / 3.6


def host(v: float, a: float = 0.0, *, valid: bool = True) -> HostState:
    return HostState(valid=valid, age_s=0.0, speed_mps=v, accel_mps2=a, gear=0)


def driver(**kw: object) -> DriverInputs:
    base = {"valid": True, "age_s": 0.0, "acc_main": True, "set_speed_mps": V0}
    base.update(kw)
    return DriverInputs(**base)  # type: ignore[arg-type]


def camera(offset: float = 0.0, index: int = 1) -> LaneCamera:
    return LaneCamera(valid=True, age_s=0.0, lat_offset_m=offset, lane_index=index)


def obj(gap: float, speed: float, accel: float = 0.0) -> ObjectTrack:
    return ObjectTrack(present=True, valid=True, age_s=0.0, gap_m=gap, speed_mps=speed,
                       accel_mps2=accel)


def run_braking_leader(params: Params, steps: int = 400) -> list[Outputs]:
    """Leader at 100 km/h brakes at 3 m/s^2 to a stop from t = 2 s; host starts at d_des.

    Plant: the inverse model's forward counterpart (same calibration) turns throttle/brake into
    an acceleration, realised through the first-order lag K_g/(T_g s + 1) (exact ZOH per step).
    """
    T, T_g, K_g = params.timing.T, params.powertrain.T_g, params.powertrain.K_g
    alpha = 1.0 - math.exp(-T / T_g)
    ctrl = Controller(params)
    v_h, a_h, v_l = V0, 0.0, V0
    gap = 1.5 * V0 + params.following.d_safe
    outs = []
    for k in range(steps):
        t = k * T
        a_l = -3.0 if t >= 2.0 and v_l > 0.0 else 0.0
        out = ctrl.step(Inputs(t_s=t, host=host(v_h, a_h), camera=camera(), driver=driver(),
                               lo=obj(gap, v_l, a_l)))
        outs.append(out)
        a_cmd = forward_accel(params.vehicle, out.throttle_deg, out.brake_pressure_pa, v_h, 0, 0)
        a_h += alpha * (K_g * a_cmd - a_h)
        if v_h <= 0.0 and a_h < 0.0:
            a_h = 0.0  # standstill: the brake holds, nothing pulls backwards
        v_h_new = max(v_h + a_h * T, 0.0)
        v_l_new = max(v_l + a_l * T, 0.0)
        gap += 0.5 * (v_l + v_l_new) * T - 0.5 * (v_h + v_h_new) * T
        v_h, v_l = v_h_new, v_l_new
        assert gap > 0.0, f"collision at t = {t:.2f} s"
    return outs


@pytest.fixture(scope="module")
def braking_run() -> list[Outputs]:
    return run_braking_leader(P)


def _within_authority(outs: list[Outputs]) -> None:
    """ISO 15622's envelope (comfort.a_min..a_max, comfort.j_max) while no takeover request
    stands; the hard limits (envelope.hard_*) while one does."""
    e = P.envelope
    prev, prev_tk = 0.0, False
    for o in outs:
        a, tk = o.a_des_mps2, o.takeover
        lo = -e.hard_decel_mps2 if tk else P.comfort.a_min
        assert lo - 1e-9 <= a <= P.comfort.a_max + 1e-9
        jerk = e.hard_jerk_mps3 if (tk or prev_tk) else P.comfort.j_max
        assert abs(a - prev) <= jerk * P.timing.T + 1e-9
        prev, prev_tk = a, tk


def test_braking_leader_no_collision_within_limits(braking_run: list[Outputs]) -> None:
    a = [o.a_des_mps2 for o in braking_run]
    assert all(o.mode == Mode.ACC for o in braking_run)
    _within_authority(braking_run)
    assert min(a) < -2.5  # it really had to brake hard
    assert all(not (o.throttle_deg > 0 and o.brake_pressure_pa > 0) for o in braking_run)
    assert all(o.valid and not o.solver_fallback for o in braking_run)


def test_acc_baseline_also_stops_behind_the_braking_leader() -> None:
    outs = run_braking_leader(P.replace(controller="acc"))  # asserts gap > 0 every step
    _within_authority(outs)


def test_closed_loop_deterministic(braking_run: list[Outputs]) -> None:
    again = run_braking_leader(P)
    strip = [dataclasses.replace(o, solver_time_us=0.0) for o in braking_run]
    assert strip == [dataclasses.replace(o, solver_time_us=0.0) for o in again]


def test_reset_replays_identically() -> None:
    ctrl = Controller(P)
    seq = [Inputs(t_s=0.05 * k, host=host(25.0), camera=camera(), driver=driver(),
                  lo=obj(30.0 - 0.1 * k, 24.0)) for k in range(30)]
    first = [dataclasses.replace(ctrl.step(i), solver_time_us=0.0) for i in seq]
    ctrl.reset()
    second = [dataclasses.replace(ctrl.step(i), solver_time_us=0.0) for i in seq]
    assert first == second


def test_memory_is_one_value_replaced_each_step_and_request_changes_nothing() -> None:
    ctrl = Controller(P)
    seq = [Inputs(t_s=0.05 * k, host=host(25.0), camera=camera(), driver=driver(),
                  lo=obj(30.0 - 0.1 * k, 24.0)) for k in range(10)]
    for i in seq:
        before = ctrl.memory
        ctrl.request(ctrl.state, i, 0.0)
        assert ctrl.memory is before  # the request is pure
        out = ctrl.step(i)
        assert ctrl.memory is not before and ctrl.state is ctrl.memory.state
        assert ctrl.memory.u_prev == out.a_des_mps2
    # a controller continued from that memory (its MPCs fresh) commands what a reset one
    # started from the same memory commands: the memory is all the controller carries
    saved, nxt = ctrl.memory, dataclasses.replace(seq[-1], t_s=0.5)
    ctrl.reset()
    ctrl.memory = saved
    other = Controller(P)
    other.memory = saved
    assert dataclasses.replace(ctrl.step(nxt), solver_time_us=0.0) == \
        dataclasses.replace(other.step(nxt), solver_time_us=0.0)


def test_solver_time_comes_from_the_injected_timer() -> None:
    ticks = iter(range(0, 10**9, 1000))
    i = Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(), lo=obj(30.0, 24.0))
    timed = Controller(P, timer=lambda: next(ticks))
    untimed = Controller(P)
    for k in range(3):
        j = dataclasses.replace(i, t_s=0.05 * k)
        a, b = timed.step(j), untimed.step(j)
    assert a.mode == Mode.ACC and a.solver_time_us > 0.0  # 1000 ns per timer call
    assert b.solver_time_us == 0.0
    assert dataclasses.replace(a, solver_time_us=0.0) == b


def test_mpc_acceleration_state_is_the_lag_model() -> None:
    ctrl = Controller(P)
    alpha = 1.0 - math.exp(-P.timing.T / P.powertrain.T_g)
    a_meas = 0.4
    inp = Inputs(t_s=0.0, host=host(25.0, a_meas), camera=camera(), driver=driver(),
                 lo=obj(20.0, 20.0))
    outs = [ctrl.step(inp) for _ in range(6)]
    a_model = a_meas  # engaged on the first cycle, starting from the measurement
    assert ctrl.request(ctrl.state, inp, 0.0).a_h != a_meas
    for o in outs:
        a_model += alpha * (P.powertrain.K_g * o.a_des_mps2 - a_model)
    assert ctrl.request(ctrl.state, inp, 0.0).a_h == pytest.approx(a_model, abs=1e-12)


def test_off_commands_nothing() -> None:
    ctrl = Controller(P)
    out = ctrl.step(Inputs(t_s=0.0, host=host(25.0, 0.5), camera=camera(),
                           driver=driver(acc_main=False), lo=obj(10.0, 10.0)))
    assert out.mode == Mode.OFF
    assert (out.a_des_mps2, out.throttle_deg, out.brake_pressure_pa) == (0.0, 0.0, 0.0)
    assert (out.lambda_lo, out.lambda_ld) == (0.0, 0.0)


def test_fault_ramps_brake_within_jerk_limit_and_latches() -> None:
    """Policy (docs/faults.md): a lost host is held ``hold_cycles`` (coasting, valid False),
    then FAULT ramps the brake; one good cycle does not end FAULT, the main switch does."""
    ctrl = Controller(P)
    ok = Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(), lo=obj(60.0, 25.0))
    for _ in range(5):
        assert ctrl.step(ok).mode == Mode.ACC
    bad = dataclasses.replace(ok, host=host(25.0, valid=False))
    du = P.comfort.j_max * P.timing.T
    a_prev = ctrl.step(ok).a_des_mps2
    outs = [ctrl.step(bad) for _ in range(40)]
    n = P.modes.hold_cycles
    assert all(o.mode == Mode.ACC and o.degraded & Degraded.HOLD for o in outs[:n])
    assert all(o.mode == Mode.FAULT and not o.valid for o in outs[n:])
    assert all(not o.valid and o.degraded & Degraded.HOST for o in outs)
    a = [o.a_des_mps2 for o in outs]
    assert max(abs(y - x) for x, y in zip([a_prev, *a[:-1]], a, strict=True)) <= du + 1e-9
    assert a[-1] == pytest.approx(P.modes.fault_decel_mps2)
    assert all(o.throttle_deg == 0.0 for o in outs)
    assert outs[-1].brake_pressure_pa > 0.0
    back = ctrl.step(ok)  # inputs good again: FAULT stays until fault_recover_cycles
    assert back.mode == Mode.FAULT and back.valid
    off = ctrl.step(dataclasses.replace(ok, driver=driver(acc_main=False)))
    assert off.mode == Mode.OFF and off.brake_pressure_pa == 0.0


def test_stale_host_is_held_then_a_fault() -> None:
    ctrl = Controller(P)
    ok = Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(), lo=obj(60.0, 25.0))
    ctrl.step(ok)
    stale = dataclasses.replace(ok, host=dataclasses.replace(ok.host, age_s=1.0))
    modes = [ctrl.step(stale).mode for _ in range(P.modes.hold_cycles + 1)]
    assert modes == [Mode.ACC] * P.modes.hold_cycles + [Mode.FAULT]


def surround(v: float = 25.0) -> dict[str, ObjectTrack]:
    return {"lo": obj(40.0, v - 2.0), "ld": obj(60.0, v), "ro": obj(40.0, v), "rd": obj(45.0, v)}


def test_acc_mode_ignores_other_lanes() -> None:
    ctrl = Controller(P)
    inp = Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(), **surround())
    ctrl.step(inp)
    req = ctrl.request(ctrl.state, inp, 0.0)
    assert ctrl.state.mode == Mode.ACC
    assert req.ld is None and req.ro is None and req.rd is None
    assert req.lo is not None and req.lo.gap_m == 40.0
    assert (req.lambda_lo, req.lambda_ld, req.safety) == (1.0, 0.0, True)


def test_lcacc_passes_all_four_with_fuzzy_weights() -> None:
    ctrl = Controller(P)
    base = Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(), **surround())
    ctrl.step(base)
    inp = dataclasses.replace(base, driver=driver(turn_signal=TurnSignal.LEFT))
    out = ctrl.step(inp)
    assert out.mode == Mode.LCACC and not out.warning
    assert out.lambda_lo == pytest.approx(1.0) and out.lambda_ld == pytest.approx(0.0)
    req = ctrl.request(ctrl.state, inp, 0.6)
    assert None not in (req.lo, req.ld, req.ro, req.rd)
    assert 0.0 < req.lambda_lo < 0.5 < req.lambda_ld < 1.0


def test_acc_baseline_switches_weights_and_drops_safety() -> None:
    params = P.replace(controller="acc")
    ctrl = Controller(params)
    base = Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(), **surround())
    ctrl.step(base)
    ctrl.step(dataclasses.replace(base, driver=driver(turn_signal=TurnSignal.LEFT)))
    assert ctrl.state.mode == Mode.LCACC
    before = ctrl.request(ctrl.state, base, 0.3)
    after = ctrl.request(ctrl.state, base, 0.7)
    assert (before.lambda_lo, before.lambda_ld, before.safety) == (1.0, 0.0, False)
    assert (after.lambda_lo, after.lambda_ld) == (0.0, 1.0)


def test_lane_change_weights_follow_progress_to_completion() -> None:
    ctrl = Controller(P)
    sig = driver(turn_signal=TurnSignal.LEFT)
    ctrl.step(Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(), **surround()))
    path = [(0.0, 1), (0.9, 1), (1.6, 1), (-1.6, 2), (-0.9, 2), (-0.35, 2), (-0.1, 2)]
    outs = [ctrl.step(Inputs(t_s=0.05 * (k + 1), host=host(25.0), camera=camera(off, idx),
                             driver=sig, **surround()))
            for k, (off, idx) in enumerate(path)]
    modes = [o.mode for o in outs]
    assert modes == [Mode.LCACC] * 6 + [Mode.ACC]
    prog = [o.lane_progress for o in outs[:6]]
    assert prog == pytest.approx([0.0, 0.9 / 3.5, 1.6 / 3.5, 1.9 / 3.5, 2.6 / 3.5, 3.15 / 3.5])
    lam_lo = [o.lambda_lo for o in outs[:6]]
    assert lam_lo[0] == pytest.approx(1.0) and outs[0].lambda_ld == pytest.approx(0.0)
    # once the line is crossed the weight system neglects Lo and gives its weight to Ld
    assert lam_lo[3:] == [0.0, 0.0, 0.0] and min(lam_lo[:3]) > 0.0
    assert [o.lambda_ld for o in outs[3:6]] == pytest.approx([1.0, 1.0, 1.0])
    assert all(o.weights_eff[0] == 0.0 for o in outs[3:6])
    assert (outs[6].lambda_lo, outs[6].lambda_ld) == (1.0, 0.0)  # ACC on the (new) Lo


def test_camera_lost_mid_manoeuvre_ends_assistance_and_reports_invalid() -> None:
    ctrl = Controller(P)
    sig = driver(turn_signal=TurnSignal.LEFT)
    ctrl.step(Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(), **surround()))
    assert ctrl.step(Inputs(t_s=0.05, host=host(25.0), camera=camera(0.5), driver=sig,
                            **surround())).mode == Mode.LCACC
    out = ctrl.step(Inputs(t_s=0.1, host=host(25.0), camera=LaneCamera(), driver=sig,
                           **surround()))
    # Policy (docs/faults.md, changed from FAULT): back to ACC on Lo, reported invalid
    assert out.mode == Mode.ACC and not out.valid and out.degraded == Degraded.CAMERA
    assert ctrl.state.signal_hold and not ctrl.state.manoeuvre


def test_unsafe_intent_warns_with_the_offending_vehicle() -> None:
    ctrl = Controller(P)
    tracks = surround() | {"rd": obj(8.0, 28.0)}
    inp = Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(), **tracks)
    ctrl.step(inp)
    out = ctrl.step(dataclasses.replace(inp, driver=driver(turn_signal=TurnSignal.LEFT)))
    assert out.mode == Mode.ACC and out.warning
    assert out.warning_mask == 1 << Role.RD
    assert out.mss_margin_m[Role.RD] < 0.0 < out.mss_margin_m[Role.LD]


def test_gas_pedal_suppresses_braking() -> None:
    ctrl = Controller(P)
    close = Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(),
                   lo=obj(15.0, 18.0))
    outs = [ctrl.step(close) for _ in range(20)]
    assert outs[-1].brake_pressure_pa > 0.0
    pressed = ctrl.step(dataclasses.replace(close, driver=driver(gas_pedal=True)))
    assert pressed.brake_pressure_pa == 0.0 and pressed.mode == Mode.ACC


@pytest.mark.parametrize(("crossed", "lo_constrains"), [(False, True), (True, False)])
def test_lo_stops_constraining_once_the_line_is_crossed_ro_until_the_change_ends(
        crossed: bool, lo_constrains: bool) -> None:
    from lcacc_ecu.core.modes import ModeState

    ctrl = Controller(P)
    state = ModeState(mode=Mode.LCACC, direction=1, origin_lane=0, crossed=crossed)
    inp = Inputs(t_s=0.0, host=host(20.0), camera=camera(-1.0, 1 if crossed else 0),
                 driver=driver(turn_signal=TurnSignal.LEFT), lo=obj(25.0, 15.0),
                 ld=obj(30.0, 23.0), ro=obj(20.0, 20.0), rd=obj(35.0, 21.0))
    req = ctrl.request(state, inp, 0.6 if crossed else 0.4)
    assert (req.lo is not None) is lo_constrains
    assert req.ro is not None  # H may still return in front of Ro until the change is complete
    assert req.ld is not None and req.rd is not None  # the destination lane always counts
    assert (req.lambda_lo == 0.0) is crossed


def test_effective_weights_are_those_of_the_applied_plan() -> None:
    ctrl = Controller(P)
    far = Inputs(t_s=0.0, host=host(25.0), camera=camera(), driver=driver(set_speed_mps=25.0),
                 lo=obj(110.0, 30.0))  # a far, faster Lo at the set speed: cruising wins
    out = [ctrl.step(dataclasses.replace(far, t_s=0.05 * k)) for k in range(3)][-1]
    assert out.mode == Mode.ACC and (out.lambda_lo, out.lambda_ld) == (1.0, 0.0)
    assert out.plan == Plan.CRUISING and out.weights_eff == (0.0, 0.0, 1.0)
    ctrl = Controller(P)
    close = dataclasses.replace(far, lo=obj(20.0, 22.0))  # close and slower: following wins
    out = [ctrl.step(dataclasses.replace(close, t_s=0.05 * k)) for k in range(3)][-1]
    assert out.plan == Plan.FOLLOWING and out.weights_eff == (1.0, 0.0, 0.0)


def test_inner_acceleration_loop_removes_a_persistent_shortfall() -> None:
    """A car that does not decelerate as commanded (idle creep against a light brake, in
    `lead_emergency_brake` it crept into the stopped leader): with the measured acceleration
    stuck at 0 the loop's correction grows at accel_ki until its clamp, and the brake with it;
    without the loop (accel_ki = 0) the command stays where the calibration puts it."""
    inp = Inputs(t_s=0.0, host=host(12.0, 0.0), camera=camera(), driver=driver(),
                 lo=obj(20.0, 5.0))  # closing on a slow car, measured accel stuck at 0

    def brakes(params: Params) -> list[float]:
        ctrl = Controller(params)
        return [ctrl.step(inp).brake_pressure_pa for _ in range(80)]

    with_loop = brakes(P)
    no_loop = brakes(P.replace(powertrain=dataclasses.replace(P.powertrain, accel_ki=0.0)))
    assert with_loop[-1] > no_loop[-1] * 1.3
    ctrl = Controller(P)
    for _ in range(400):
        ctrl.step(inp)
    assert ctrl.memory.a_corr == pytest.approx(-P.powertrain.accel_corr_max)  # clamped, no windup


def test_inner_loop_does_not_wind_up_against_a_fully_open_throttle() -> None:
    """At 108 km/h the engine cannot give the 1.9 m/s^2 asked for: the throttle is at its stop
    and the shortfall is no calibration error. Integrating it anyway wound the correction up to
    its clamp and kept the throttle open after a_des fell (a follow behind a 119 km/h leader
    overshot the 120.8 km/h set speed by 2.3 km/h); it stops growing once the throttle is full."""
    absent = ObjectTrack(present=False, valid=True)
    inp = Inputs(t_s=0.0, host=host(30.0, 0.0), camera=camera(),
                 driver=driver(set_speed_mps=40.0), lo=absent, ld=absent, ro=absent, rd=absent)
    ctrl = Controller(P)
    corr = []
    for k in range(200):
        out = ctrl.step(dataclasses.replace(inp, t_s=0.05 * k))
        corr.append(ctrl.memory.a_corr)
    assert out.throttle_deg == P.vehicle.throttle_max_deg and out.a_des_mps2 > 1.5
    assert corr[-1] == corr[40] < 0.1 * P.powertrain.accel_corr_max  # held, not wound up


def test_every_selectable_time_gap_is_built_before_a_real_time_loop() -> None:
    """Issue 26: the MPC pair of a time gap was built on its first use, inside the loop (a
    286 ms stall at the start of an --rt run; a driver's time-gap button pays ~50 ms). Built
    up front, no selection makes another: 0.5 clamps to 0.8, 1.04 rounds to 1.0, 3.0 to 2.2."""
    ctrl = Controller(P)
    assert ctrl.prepare_for_real_time() == 15  # 0.8 .. 2.2 s by 0.1 s
    pairs = {tau: ctrl.mpc_pair(tau) for tau in (0.8, 1.0, 1.9, 2.2)}
    for k, gap in enumerate((0.5, 1.04, 1.87, 3.0) * 5):
        ctrl.step(Inputs(t_s=k * P.timing.T, host=host(25.0),
                         driver=driver(time_gap_s=gap, set_speed_mps=25.0),
                         camera=camera(), lo=obj(40.0, 25.0)))
    assert ctrl.prepare_for_real_time() == 15
    assert all(ctrl.mpc_pair(tau) is pair for tau, pair in pairs.items())


def test_warming_up_for_real_time_changes_no_decision_and_leaves_nothing_to_build() -> None:
    """The warm-up solves a steady request on every MPC and forgets its plan: the cycles that
    follow decide the same as a controller built lazily, and no gather pattern is made on
    first use any more (a time-gap change cost 1.1-1.4 ms extra in the loop before)."""
    from lcacc_ecu.core.qpmaps import PATTERNS, pattern_indices

    warm, lazy = Controller(P), Controller(P)
    warm.prepare_for_real_time()
    assert pattern_indices.cache_info().currsize >= len(PATTERNS)
    for k, gap in enumerate([1.5] * 30 + [2.0] * 30):
        inputs = Inputs(t_s=k * P.timing.T, host=host(25.0), camera=camera(),
                        driver=driver(time_gap_s=gap, set_speed_mps=30.0),
                        lo=obj(40.0 - 0.1 * k, 24.0))
        a, b = warm.step(inputs), lazy.step(inputs)
        assert (a.mode, a.plan, a.warning) == (b.mode, b.plan, b.warning)
        assert a.a_des_mps2 == pytest.approx(b.a_des_mps2, abs=1e-6)


def test_work_range_in_the_state_lets_a_far_opening_leader_go_with_hysteresis() -> None:
    """``modes.work_range = "state"``: at 20 m/s and tau 1.5 s eq. 6 holds 1.5 * 20 + 5 =
    35 m; the desired range's upper limit is dd_max / S_DE = 15 m, so beyond 50 m a leader
    pulling away leaves enough space (CC). Followed in LCACC last cycle it must pull away by
    more than the 0.5 m/s hysteresis; let go, it is taken up again as soon as H is not slower.
    A leader the ACC follows is kept whatever its state, within acc_range_m."""
    from lcacc_ecu.core.controller import in_range

    state = P.replace(modes=dataclasses.replace(P.modes, work_range="state"),
                      following=dataclasses.replace(P.following, gap_model="eq6"))
    v, tau, lc, cc, acc = 20.0, 1.5, Mode.LCACC, Mode.CC, Mode.ACC
    assert in_range(obj(50.0, 25.0), state, v, tau, lc)  # at the limit, not beyond
    assert not in_range(obj(50.5, 25.0), state, v, tau, lc)  # 0.5 m beyond, 5 m/s
    assert in_range(obj(60.0, 20.4), state, v, tau, lc)  # opening 0.4 < 0.5 m/s
    assert not in_range(obj(60.0, 20.4), state, v, tau, cc)  # let go: stays so
    assert in_range(obj(60.0, 20.0), state, v, tau, cc)  # H not slower: follow
    assert in_range(obj(50.5, 10.0), state, v, tau, cc)  # closing: follow
    assert in_range(obj(100.0, 30.0), state, v, tau, acc)  # followed in ACC: kept
    assert not in_range(obj(121.0, 20.0), state, v, tau, acc)  # beyond acc_range_m
    assert not in_range(obj(121.0, 20.0), state, v, tau, lc)
    # the product's range is the distance alone: the same far, opening leader is followed
    assert in_range(obj(60.0, 30.0), P, v, tau, lc)
    assert in_range(obj(60.0, 30.0), P, v, tau, cc)
