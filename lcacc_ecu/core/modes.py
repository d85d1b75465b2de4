"""Mode logic (paper section 1) as one pure transition function.

States: OFF, CC, ACC, LCACC and FAULT; a lane-change manoeuvre (direction, origin lane, crossed)
lives inside CC/LCACC. Evaluated in this order every cycle:

1. Driver (driver inputs valid): ``acc_main`` off or no set speed -> OFF (re-arms). Brake pedal
   -> OFF and *cancelled*: it stays OFF until ``acc_main`` is switched off once (a production
   ACC's cancel; there is no resume button in this project).
2. FAULT is latched: only the driver leaves it (rule 1).
3. OFF -> engaged when activated, not cancelled, host and driver inputs OK, no faulty Lo track
   and speed >= ``modes.min_speed_mps``. Once engaged the controller keeps control below that
   speed (releasing the brakes behind a stopping leader would be unsafe).
4. Engaged -> FAULT when an essential input is bad: host state or driver inputs invalid/stale/
   not finite, a present but invalid Lo track, and during a manoeuvre also the lane camera
   invalid/stale or a present but invalid Ld track. (Invalid rear tracks are not a FAULT; they
   only make a lane change not assessable, so the warning stays on.)
5. No manoeuvre: turn signal on -> if the lane change is safe (eq. 1-2, every present track
   valid) and the camera is OK, start the manoeuvre; if unsafe, warning on and keep following Lo,
   re-assessed every cycle while the signal stays on. A signal still on after a manoeuvre ended
   is ignored until it is switched off (no second lane change by a lingering signal).
6. In a manoeuvre: signal off (or reversed) before the line is crossed -> cancel; lane change
   complete (``lane.complete``) -> end; back in the origin lane after crossing -> end (aborted).
   Otherwise LCACC, or CC when Ld is beyond the ACC work range *and* Lo no longer needs
   following (line crossed, or no Lo in range) - the paper's "enough space in the destination
   lane -> CC", kept from ignoring an Lo that is still ahead in H's lane.
7. Following without a manoeuvre: ACC when Lo is in range (<= ``modes.acc_range_m``), else CC.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

from lcacc_ecu.core import lane
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Mode, TurnSignal


@dataclass(frozen=True)
class ModeState:
    """Everything the mode logic remembers between cycles."""

    mode: Mode = Mode.OFF
    direction: int = 0  # manoeuvre direction: +1 left, -1 right, 0 none
    origin_lane: int = 0  # camera lane index when the manoeuvre started
    crossed: bool = False  # the lane line has been crossed in this manoeuvre
    warning: bool = False  # lane change requested but unsafe
    cancelled: bool = False  # brake-pedal cancel: stays OFF until acc_main is switched off
    signal_hold: bool = False  # manoeuvre ended with the signal on: ignore it until released

    @property
    def manoeuvre(self) -> bool:
        return self.direction != 0


class ModeConditions(NamedTuple):
    """The facts about one cycle's inputs the mode logic needs (built by the controller).

    A NamedTuple rather than a frozen dataclass: equally immutable, 4x cheaper to build each
    cycle (a frozen dataclass of 14 fields costs ~5 us in CPython 3.11).
    """

    host_ok: bool  # host state valid, fresh, finite
    driver_ok: bool  # driver inputs valid and fresh
    camera_ok: bool  # lane camera valid, fresh, finite, width > 0
    activated: bool  # acc_main on and a set speed > 0
    brake_pedal: bool
    speed_mps: float
    turn_signal: TurnSignal
    lane_index: int
    lat_offset_m: float
    lo_in_range: bool  # Lo usable and within the ACC work range
    ld_in_range: bool  # Ld usable and within the ACC work range
    lo_invalid: bool  # Lo present but not valid
    ld_invalid: bool  # Ld present but not valid
    lc_safe: bool  # eq. 1-2 safe and every present track valid


_OFF = ModeState()


def signal_direction(signal: TurnSignal) -> int:
    """+1 for a left signal, -1 for right, 0 off."""
    return {TurnSignal.LEFT: 1, TurnSignal.RIGHT: -1}.get(signal, 0)


def _follow(s: ModeState, c: ModeConditions, signal_hold: bool) -> ModeState:
    mode = Mode.ACC if c.lo_in_range else Mode.CC
    return replace(s, mode=mode, direction=0, origin_lane=0, crossed=False, warning=False,
                   signal_hold=signal_hold)


def _in_manoeuvre(s: ModeState, c: ModeConditions, p: Params) -> ModeState:
    if not c.camera_ok or c.ld_invalid:
        return replace(s, mode=Mode.FAULT, warning=False)
    moved = s.direction * (c.lane_index - s.origin_lane)
    crossed = s.crossed or lane.crossed(c.lane_index, s.origin_lane, s.direction)
    signal_on = signal_direction(c.turn_signal) == s.direction
    if crossed and moved <= 0:  # came back to the origin lane after crossing: aborted
        return _follow(s, c, signal_hold=signal_on)
    if not crossed and not signal_on:  # cancel before the line
        return _follow(s, c, signal_hold=False)
    if lane.complete(c.lat_offset_m, c.lane_index, s.origin_lane, s.direction,
                     p.modes.lane_done_offset_m):
        return _follow(s, c, signal_hold=signal_on)
    keep_lo = not crossed and c.lo_in_range
    mode = Mode.LCACC if c.ld_in_range or keep_lo else Mode.CC
    return replace(s, mode=mode, crossed=crossed,
                   warning=signal_on and not crossed and not c.lc_safe)


def _engaged(s: ModeState, c: ModeConditions, p: Params) -> ModeState:
    if not c.host_ok or c.lo_invalid:
        return replace(_OFF, mode=Mode.FAULT)
    if s.manoeuvre:
        return _in_manoeuvre(s, c, p)
    wanted = signal_direction(c.turn_signal)
    if wanted == 0:
        return _follow(s, c, signal_hold=False)
    if s.signal_hold:
        return _follow(s, c, signal_hold=True)
    if c.lc_safe and c.camera_ok:
        started = replace(s, direction=wanted, origin_lane=c.lane_index, crossed=False)
        return _in_manoeuvre(started, c, p)
    return replace(_follow(s, c, signal_hold=False), warning=not c.lc_safe)


def next_state(state: ModeState, cond: ModeConditions, p: Params) -> ModeState:
    """One cycle of the mode logic (see the module docstring for the rules, in order)."""
    c = cond
    if c.driver_ok:
        if not c.activated:
            return _OFF
        if c.brake_pedal:
            return replace(_OFF, cancelled=state.cancelled or state.mode != Mode.OFF)
    if state.mode == Mode.FAULT:
        return state
    if state.mode == Mode.OFF:
        ready = (c.driver_ok and c.host_ok and not state.cancelled and not c.lo_invalid
                 and c.speed_mps >= p.modes.min_speed_mps)
        return _follow(_OFF, c, signal_hold=False) if ready else state
    if not c.driver_ok:
        return replace(_OFF, mode=Mode.FAULT)
    return _engaged(state, c, p)
