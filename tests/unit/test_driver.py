"""Driver model: triggers, obedience to the warning, steering, signal off, settings, inject."""

from __future__ import annotations

import pytest

from hil.plant.driver import Driver, DriverEvent, DriverSpec, LaneChangePlan, Phase
from hil.plant.lateral import LateralMotion
from lcacc_ecu.can.contract import InjectCommand
from lcacc_ecu.core.types import TurnSignal

DT = 0.05
W = 3.5


def make(plan: LaneChangePlan, events: tuple[DriverEvent, ...] = (), lanes: int = 2) -> Driver:
    return Driver(DriverSpec(events=events, lane_change=plan), LateralMotion(0.0), W, lanes, 0.3)


def run(d: Driver, t_end: float, warning=lambda t: False, lo=lambda t: 0.0, t0: float = 0.0):
    """Step the driver; return {phase: first time seen} and the signal-on times."""
    seen: dict[Phase, float] = {}
    t = t0
    while t < t_end - 1e-9:
        d.decide(t, warning(t), lo(t))
        seen.setdefault(d.phase, round(t, 3))
        t = round(t + DT, 10)
        d.observe(t)
        seen.setdefault(d.phase, round(t, 3))
    return seen


def test_timed_lane_change_signals_steers_crosses_and_switches_off() -> None:
    d = make(LaneChangePlan(trigger="time", at_s=2.0, steer_delay_s=1.0, duration_s=4.0))
    seen = run(d, 12.0)
    assert seen[Phase.INTENT] == 2.0
    assert seen[Phase.STEERING] == 3.0
    assert seen[Phase.CROSSED] == 5.0  # half-way through the symmetric 4 s profile
    assert Phase.DONE in seen and seen[Phase.DONE] < 7.0 + 1e-9
    assert d.turn_signal is TurnSignal.OFF and d.maneuver is None
    assert d.camera(12.0) == (1, pytest.approx(0.0))


def test_signal_comes_a_reaction_time_after_lo_starts_decelerating() -> None:
    d = make(LaneChangePlan(trigger="lo_decelerating", accel_threshold_mps2=-0.5,
                            reaction_s=1.2, steer_delay_s=1.0))
    seen = run(d, 8.0, lo=lambda t: -1.0 if t >= 3.0 else -0.2)
    assert seen[Phase.INTENT] == pytest.approx(4.2)
    assert d.maneuver is None or d.maneuver.origin == 0


def test_wait_holds_until_the_warning_clears_then_steers_after_the_delay() -> None:
    d = make(LaneChangePlan(trigger="time", at_s=1.0, steer_delay_s=1.0, obedience="wait"))
    seen = run(d, 10.0, warning=lambda t: 1.1 <= t < 4.0)
    assert seen[Phase.STEERING] == pytest.approx(5.0)  # cleared at 4.0, + 1.0 s


def test_wait_gives_up_when_the_warning_lasts() -> None:
    d = make(LaneChangePlan(trigger="time", at_s=1.0, obedience="wait", give_up_s=3.0))
    seen = run(d, 10.0, warning=lambda t: t >= 1.1)
    assert seen[Phase.ABORTED] == pytest.approx(4.0)
    assert Phase.STEERING not in seen and d.turn_signal is TurnSignal.OFF


def test_abort_switches_the_signal_off_at_the_warning() -> None:
    d = make(LaneChangePlan(trigger="time", at_s=1.0, obedience="abort"))
    seen = run(d, 6.0, warning=lambda t: t >= 1.5)
    assert seen[Phase.ABORTED] == pytest.approx(1.5)
    assert d.lateral.state(6.0).y_m == 0.0


def test_ignore_steers_regardless_of_the_warning() -> None:
    d = make(LaneChangePlan(trigger="time", at_s=1.0, steer_delay_s=0.5, obedience="ignore"))
    seen = run(d, 10.0, warning=lambda t: True)
    assert seen[Phase.STEERING] == pytest.approx(1.5) and Phase.DONE in seen


def test_cancel_before_the_line_steers_back_to_the_origin_centre() -> None:
    d = make(LaneChangePlan(trigger="time", at_s=0.0, steer_delay_s=0.0, duration_s=5.0,
                            cancel_at_s=1.5))
    seen = run(d, 10.0)
    assert seen[Phase.ABORTED] == pytest.approx(1.5) and Phase.CROSSED not in seen
    assert d.lateral.state(1.5).y_m > 0.3  # had moved towards the line
    assert d.lateral.state(10.0).y_m == 0.0 and d.turn_signal is TurnSignal.OFF


def test_no_lane_on_that_side_means_no_manoeuvre() -> None:
    d = make(LaneChangePlan(trigger="time", at_s=0.0, direction=-1))
    run(d, 2.0)
    assert d.phase is Phase.NONE and d.turn_signal is TurnSignal.OFF


def test_scripted_settings_and_pedal_release() -> None:
    events = (DriverEvent(1.0, InjectCommand.SET_SPEED, 25.0),
              DriverEvent(2.0, InjectCommand.PEDAL_BRAKE, 0.4, 1.0),
              DriverEvent(3.0, InjectCommand.STYLE, 1.5),
              DriverEvent(3.0, InjectCommand.ACC_MAIN, 0.0))
    d = make(LaneChangePlan(), events)
    run(d, 2.5)
    assert d.set_speed_mps == pytest.approx(25.0)
    assert d.brake_pedal == 0.4 and d.inputs().brake_pedal
    run(d, 3.5, t0=2.5)
    assert d.brake_pedal == 0.0 and d.style == 1.5 and not d.inputs().acc_main


def test_inject_overrides_settings_and_starts_or_cancels_a_manoeuvre() -> None:
    d = make(LaneChangePlan(steer_delay_s=0.5))
    d.inject(InjectCommand.SET_SPEED, 20.0, 0.0)
    d.inject(InjectCommand.TIME_GAP, 2.0, 0.0)
    d.inject(InjectCommand.PEDAL_GAS, 0.3, 0.0)
    inputs = d.inputs()
    assert inputs.set_speed_mps == pytest.approx(20.0) and inputs.time_gap_s == 2.0
    assert inputs.gas_pedal
    d.inject(InjectCommand.RELEASE_PEDALS, 0.0, 0.0)
    assert not d.inputs().gas_pedal
    d.inject(InjectCommand.TURN_SIGNAL, 1, 0.0)
    assert d.turn_signal is TurnSignal.LEFT and d.phase is Phase.INTENT
    d.inject(InjectCommand.TURN_SIGNAL, 0, 0.1)
    assert d.phase is Phase.ABORTED and d.turn_signal is TurnSignal.OFF
    with pytest.raises(ValueError, match="fault is not a driver setting"):
        d.inject(InjectCommand.FAULT, 1.0, 0.0)
    with pytest.raises(ValueError, match="turn_signal"):
        d.inject(InjectCommand.TURN_SIGNAL, 7, 0.0)
