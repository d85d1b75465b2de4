"""Mode transitions as a table of cases: (start state, cycle conditions) -> expected state."""

from dataclasses import replace
from typing import Any

import pytest

from lcacc_ecu.core.modes import ModeConditions, ModeState, next_state
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Mode, TurnSignal

P = Params()
L, R, NO = TurnSignal.LEFT, TurnSignal.RIGHT, TurnSignal.OFF

BASE = ModeConditions(
    host_ok=True, driver_ok=True, camera_ok=True, activated=True, brake_pedal=False,
    speed_mps=25.0, turn_signal=NO, lane_index=1, lat_offset_m=0.0, lo_in_range=True,
    ld_in_range=True, lo_invalid=False, ld_invalid=False, lc_safe=True,
)

OFF = ModeState()
CANCELLED = ModeState(cancelled=True)
ACC = ModeState(mode=Mode.ACC)
CC = ModeState(mode=Mode.CC)
FAULT = ModeState(mode=Mode.FAULT)
LC = ModeState(mode=Mode.LCACC, direction=1, origin_lane=1)  # left change from lane 1
LC_CROSSED = replace(LC, crossed=True)
HOLD = ModeState(mode=Mode.ACC, signal_hold=True)
HELD = ModeState(mode=Mode.ACC, hold=P.modes.hold_cycles)  # lost inputs held to the limit
FAULT_GOOD = ModeState(mode=Mode.FAULT, good=P.modes.fault_recover_cycles - 1)

# id, start, changes to BASE, expected fields of the next state
CASES: list[tuple[str, ModeState, dict[str, Any], dict[str, Any]]] = [
    ("engage with leader", OFF, {}, {"mode": Mode.ACC}),
    ("engage without leader", OFF, {"lo_in_range": False}, {"mode": Mode.CC}),
    ("no engage below min speed", OFF, {"speed_mps": 5.0}, {"mode": Mode.OFF}),
    ("no engage with bad host", OFF, {"host_ok": False}, {"mode": Mode.OFF}),
    ("no engage with bad driver inputs", OFF, {"driver_ok": False}, {"mode": Mode.OFF}),
    ("no engage with faulty Lo", OFF, {"lo_invalid": True}, {"mode": Mode.OFF}),
    ("no engage while cancelled", CANCELLED, {}, {"mode": Mode.OFF, "cancelled": True}),
    ("main switch off re-arms", CANCELLED, {"activated": False},
     {"mode": Mode.OFF, "cancelled": False}),
    ("brake pedal cancels", ACC, {"brake_pedal": True}, {"mode": Mode.OFF, "cancelled": True}),
    ("main switch off", ACC, {"activated": False}, {"mode": Mode.OFF, "cancelled": False}),
    ("leader lost -> CC", ACC, {"lo_in_range": False}, {"mode": Mode.CC}),
    ("leader found -> ACC", CC, {}, {"mode": Mode.ACC}),
    ("engaged below min speed stays", ACC, {"speed_mps": 2.0}, {"mode": Mode.ACC}),
    ("intent safe -> LCACC", ACC, {"turn_signal": L},
     {"mode": Mode.LCACC, "direction": 1, "origin_lane": 1, "crossed": False, "warning": False}),
    ("intent right safe -> LCACC", ACC, {"turn_signal": R, "lane_index": 2},
     {"mode": Mode.LCACC, "direction": -1, "origin_lane": 2}),
    ("intent unsafe -> warning, keep ACC", ACC, {"turn_signal": L, "lc_safe": False},
     {"mode": Mode.ACC, "direction": 0, "warning": True}),
    ("unsafe, no Lo -> warning in CC", CC, {"turn_signal": L, "lc_safe": False,
                                            "lo_in_range": False},
     {"mode": Mode.CC, "warning": True}),
    ("re-assessed: safe now -> LCACC", replace(ACC, warning=True), {"turn_signal": L},
     {"mode": Mode.LCACC, "warning": False}),
    ("intent but camera bad -> no manoeuvre", ACC, {"turn_signal": L, "camera_ok": False},
     {"mode": Mode.ACC, "direction": 0, "warning": False}),
    ("cancel before the line", LC, {"lat_offset_m": 1.0}, {"mode": Mode.ACC, "direction": 0}),
    ("reversed signal cancels", LC, {"turn_signal": R, "lat_offset_m": 1.0},
     {"mode": Mode.ACC, "direction": 0}),
    ("cancel without Lo -> CC", LC, {"lo_in_range": False}, {"mode": Mode.CC, "direction": 0}),
    ("signal off after crossing continues", LC, {"lane_index": 2, "lat_offset_m": -1.0},
     {"mode": Mode.LCACC, "crossed": True, "direction": 1}),
    ("crossing flagged", LC, {"turn_signal": L, "lane_index": 2, "lat_offset_m": -1.7},
     {"mode": Mode.LCACC, "crossed": True}),
    ("completion -> ACC on new leader, signal held", LC_CROSSED,
     {"turn_signal": L, "lane_index": 2, "lat_offset_m": 0.1},
     {"mode": Mode.ACC, "direction": 0, "crossed": False, "signal_hold": True}),
    ("completion without leader -> CC", LC_CROSSED,
     {"lane_index": 2, "lat_offset_m": -0.2, "lo_in_range": False},
     {"mode": Mode.CC, "direction": 0, "signal_hold": False}),
    ("lingering signal ignored", HOLD, {"turn_signal": L},
     {"mode": Mode.ACC, "direction": 0, "signal_hold": True}),
    ("signal released re-arms intent", HOLD, {}, {"mode": Mode.ACC, "signal_hold": False}),
    ("back in origin lane after crossing -> aborted", LC_CROSSED,
     {"turn_signal": L, "lane_index": 1, "lat_offset_m": 0.5},
     {"mode": Mode.ACC, "direction": 0, "signal_hold": True}),
    ("Ld beyond range, Lo ahead before line: LCACC", LC,
     {"turn_signal": L, "ld_in_range": False, "lat_offset_m": 1.0}, {"mode": Mode.LCACC}),
    ("Ld beyond range after crossing -> CC", LC_CROSSED,
     {"ld_in_range": False, "lane_index": 2, "lat_offset_m": -1.0},
     {"mode": Mode.CC, "direction": 1, "crossed": True}),
    ("Ld and Lo beyond range -> CC", LC,
     {"turn_signal": L, "ld_in_range": False, "lo_in_range": False},
     {"mode": Mode.CC, "direction": 1}),
    ("unsafe again mid-manoeuvre warns", LC, {"turn_signal": L, "lc_safe": False,
                                               "lat_offset_m": 0.5},
     {"mode": Mode.LCACC, "warning": True}),
    # not begun (H within commit_offset_m of its lane centre): the paper's unsafe request,
    # following Lo with the warning on; re-assessed next cycle (signal not held)
    ("unsafe before H moved -> warning, ACC on Lo", LC, {"turn_signal": L, "lc_safe": False},
     {"mode": Mode.ACC, "direction": 0, "warning": True, "signal_hold": False}),
    ("unsafe 0.29 m towards the line -> ACC on Lo", LC,
     {"turn_signal": L, "lc_safe": False, "lat_offset_m": 0.29},
     {"mode": Mode.ACC, "direction": 0, "warning": True}),
    ("unsafe, drifted away from the line -> ACC on Lo", LC,
     {"turn_signal": L, "lc_safe": False, "lat_offset_m": -0.5},
     {"mode": Mode.ACC, "direction": 0, "warning": True}),
    # Policy of docs/faults.md (changed from "FAULT"): the manoeuvre's assistance ends.
    ("camera lost in manoeuvre -> ACC on Lo", LC, {"turn_signal": L, "camera_ok": False},
     {"mode": Mode.ACC, "direction": 0, "signal_hold": True}),
    ("Ld track lost in manoeuvre -> ACC on Lo", LC, {"turn_signal": L, "ld_invalid": True},
     {"mode": Mode.ACC, "direction": 0, "signal_hold": True}),
    ("Ld track invalid outside manoeuvre is fine", ACC, {"ld_invalid": True},
     {"mode": Mode.ACC}),
    ("camera lost outside manoeuvre is fine", ACC, {"camera_ok": False}, {"mode": Mode.ACC}),
    # Policy of docs/faults.md (changed): host/driver loss is held hold_cycles, then FAULT.
    ("host invalid -> held", ACC, {"host_ok": False}, {"mode": Mode.ACC, "hold": 1}),
    ("driver inputs invalid -> held", CC, {"driver_ok": False}, {"mode": Mode.CC, "hold": 1}),
    ("host invalid beyond the hold -> FAULT", HELD, {"host_ok": False}, {"mode": Mode.FAULT}),
    ("driver invalid beyond the hold -> FAULT", HELD, {"driver_ok": False},
     {"mode": Mode.FAULT}),
    ("inputs back within the hold -> resume", HELD, {}, {"mode": Mode.ACC, "hold": 0}),
    ("Lo track lost -> CC capped at the current speed", ACC, {"lo_invalid": True,
                                                              "lo_in_range": False},
     {"mode": Mode.CC, "cap_mps": 25.0}),
    ("cap kept at the speed Lo was lost", replace(CC, cap_mps=25.0),
     {"lo_invalid": True, "lo_in_range": False, "speed_mps": 20.0}, {"cap_mps": 25.0}),
    ("Lo lost while closing -> capped at the coasted Lo's speed", ACC,
     {"lo_invalid": True, "lo_in_range": False, "lo_coast_mps": 22.0},
     {"mode": Mode.CC, "cap_mps": 22.0}),
    ("a coasted Lo that brakes lowers the cap", replace(CC, cap_mps=22.0),
     {"lo_invalid": True, "lo_in_range": False, "lo_coast_mps": 19.5}, {"cap_mps": 19.5}),
    ("the cap never rises with the coasted Lo", replace(CC, cap_mps=19.5),
     {"lo_invalid": True, "lo_in_range": False, "lo_coast_mps": 24.0}, {"cap_mps": 19.5}),
    ("Lo valid again -> ACC, cap released", replace(CC, cap_mps=25.0), {},
     {"mode": Mode.ACC, "cap_mps": float("inf")}),
    ("FAULT latched while counting good cycles", FAULT, {}, {"mode": Mode.FAULT, "good": 1}),
    ("FAULT recovers after enough good cycles", FAULT_GOOD, {},
     {"mode": Mode.ACC, "recoveries": 1, "good": 0}),
    ("FAULT recovery needs the speed", FAULT_GOOD, {"speed_mps": 5.0},
     {"mode": Mode.FAULT, "good": 0}),
    ("FAULT recovery ignores a lingering signal", FAULT_GOOD, {"turn_signal": L},
     {"mode": Mode.ACC, "direction": 0, "signal_hold": True}),
    ("FAULT latches after the last recovery",
     replace(FAULT_GOOD, recoveries=P.modes.fault_max_recoveries), {},
     {"mode": Mode.FAULT, "good": 0}),
    ("bad input resets the good count", FAULT_GOOD, {"host_ok": False},
     {"mode": Mode.FAULT, "good": 0}),
    ("FAULT left by main switch", FAULT, {"activated": False}, {"mode": Mode.OFF}),
    ("FAULT left by brake pedal", FAULT, {"brake_pedal": True},
     {"mode": Mode.OFF, "cancelled": True}),
    ("FAULT with driver inputs invalid stays", FAULT, {"driver_ok": False, "activated": False},
     {"mode": Mode.FAULT}),
]


@pytest.mark.parametrize(("start", "changes", "expected"),
                         [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_transition(start: ModeState, changes: dict[str, Any], expected: dict[str, Any]) -> None:
    got = next_state(start, BASE._replace(**changes), P)
    assert {k: getattr(got, k) for k in expected} == expected


def test_full_lane_change_sequence() -> None:
    """ACC -> unsafe warning -> safe LCACC -> crossing -> completion -> ACC; signal released."""
    s = ModeState(mode=Mode.ACC)
    trace = []
    steps = [
        {"turn_signal": L, "lc_safe": False},
        {"turn_signal": L},
        {"turn_signal": L, "lat_offset_m": 1.2},
        {"turn_signal": L, "lane_index": 2, "lat_offset_m": -1.6},
        {"lane_index": 2, "lat_offset_m": -0.8},  # driver released the signal after the line
        {"lane_index": 2, "lat_offset_m": -0.2},
        {"lane_index": 2, "lat_offset_m": 0.0},
    ]
    for changes in steps:
        s = next_state(s, BASE._replace(**changes), P)
        trace.append((s.mode, s.warning, s.crossed))
    assert trace == [
        (Mode.ACC, True, False),
        (Mode.LCACC, False, False),
        (Mode.LCACC, False, False),
        (Mode.LCACC, False, True),
        (Mode.LCACC, False, True),
        (Mode.ACC, False, False),
        (Mode.ACC, False, False),
    ]


def test_a_resumption_after_the_ecus_own_restart_engages_at_any_speed() -> None:
    """Issue 25 defect 5: after a bus disturbance the node restarts the controller with
    ``resume``; below min_speed_mps (30 km/h) it re-engages, where a driver's activation
    does not. The driver's brake or main switch still leaves it OFF."""
    slow = BASE._replace(speed_mps=0.0)
    assert next_state(ModeState(), slow, P).mode == Mode.OFF
    assert next_state(ModeState(resume=True), slow, P).mode == Mode.ACC
    braked = slow._replace(brake_pedal=True)
    assert next_state(ModeState(resume=True), braked, P) == OFF  # the resumption is dropped
    off = slow._replace(activated=False)
    assert next_state(ModeState(resume=True), off, P) == OFF
