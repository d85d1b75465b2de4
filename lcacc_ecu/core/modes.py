"""Mode logic (paper section 1) with the degradation policy, as one pure transition function.

States: OFF, CC, ACC, LCACC and FAULT; a lane-change manoeuvre (direction, origin lane, crossed)
lives inside CC/LCACC. The written policy, with its reasons, is docs/faults.md. Evaluated in
this order every cycle:

1. Driver (driver inputs valid): ``acc_main`` off or no set speed -> OFF (re-arms). Brake pedal
   -> OFF and *cancelled*: it stays OFF until ``acc_main`` is switched off once (a production
   ACC's cancel; there is no resume button in this project).
2. OFF -> engaged when activated, not cancelled, host and driver inputs OK, the Lo track valid
   and speed >= ``modes.min_speed_mps``. Once engaged the controller keeps control below that
   speed (releasing the brakes behind a stopping leader would be unsafe). The speed condition
   is waived for a *resumption* (``ModeState.resume``): the ECU restarted its controller itself
   (the end of a bus disturbance, node.py) while the driver had it engaged, so nobody but the
   driver leaves it OFF - at a standstill OFF would release the brakes.
3. FAULT: left by the driver (rule 1), or recovered automatically when host and driver inputs
   have been OK for ``modes.fault_recover_cycles`` cycles in a row, the driver still has the
   system switched on, the speed is >= ``modes.min_speed_mps`` and fewer than
   ``modes.fault_max_recoveries`` recoveries happened since the driver last switched it on;
   otherwise latched.
4. Engaged, host state or driver inputs lost (invalid, stale or not finite): for up to
   ``modes.hold_cycles`` cycles the state is *held* (the controller coasts/holds its braking,
   see controller.py); one cycle more -> FAULT. A transient whole-bus stall thereby costs no
   FAULT, a lasting loss does.
5. Lo track lost (its frames invalid or missing, whether or not it reported a vehicle): CC
   with the set speed capped at the speed when Lo was lost (``ModeState.cap_mps``), lowered
   to the coasted Lo's predicted speed while the controller predicts it (tracks.py: a Lo lost
   while braking is assumed to go on braking, so the cap never lets H drive faster than the
   leader it lost), released when Lo is valid again.
6. No manoeuvre: turn signal on -> if the lane change is safe (eq. 1-2, every track valid) and
   the camera is OK, start the manoeuvre; if unsafe (or a track is lost), warning on and keep
   following Lo, re-assessed every cycle while the signal stays on. A signal still on after a
   manoeuvre ended is ignored until it is switched off (no second lane change by a lingering
   signal).
7. In a manoeuvre: the lane camera or the Ld track lost -> manoeuvre assistance ends: back to
   following (ACC on Lo, or CC), the signal is held off as in rule 6. Signal off (or reversed)
   before the line is crossed -> cancel; unsafe (eq. 1-2, or a track lost) before H has moved
   ``modes.commit_offset_m`` towards the line -> not assisted: following Lo with the warning on,
   as rule 6's unsafe request (re-assessed every cycle while the signal stays on); lane change
   complete (``lane.complete``) -> end; back in the origin lane after crossing -> end
   (aborted). Otherwise LCACC, or CC when Ld is beyond
   the ACC work range *and* Lo no longer needs following (line crossed, or no Lo in range) -
   the paper's "enough space in the destination lane -> CC", kept from ignoring an Lo that is
   still ahead in H's lane.
8. Following without a manoeuvre: ACC when Lo is in range (<= ``modes.acc_range_m``), else CC.

:func:`degraded_flags` reports, as :class:`~lcacc_ecu.core.types.Degraded` bits, which inputs
are lost while the system is engaged (or in FAULT) and whether it is holding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

from lcacc_ecu.core import lane
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Degraded, Mode, TurnSignal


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
    hold: int = 0  # cycles in a row with host/driver inputs lost while engaged (rule 4)
    good: int = 0  # in FAULT: cycles in a row with host and driver inputs OK (rule 3)
    recoveries: int = 0  # automatic FAULT recoveries since the driver switched the system on
    cap_mps: float = math.inf  # set-speed cap while the Lo track is lost (rule 5)
    resume: bool = False  # OFF after the ECU's own restart, engaged before: rule 2 at any speed

    @property
    def manoeuvre(self) -> bool:
        return self.direction != 0

    @property
    def holding(self) -> bool:
        """Engaged, but host/driver inputs are (transiently) lost: the command is held."""
        return self.hold > 0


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
    lo_invalid: bool  # Lo track lost: not valid (present or not)
    ld_invalid: bool  # Ld track lost: not valid (present or not)
    lc_safe: bool  # eq. 1-2 safe and every track valid
    rear_lost: bool = False  # Ro or Rd track not valid
    lo_coast_mps: float = math.inf  # the lost Lo's predicted speed (tracks.py), inf: none


_OFF = ModeState()


def signal_direction(signal: TurnSignal) -> int:
    """+1 for a left signal, -1 for right, 0 off."""
    return {TurnSignal.LEFT: 1, TurnSignal.RIGHT: -1}.get(signal, 0)


def _cap(s: ModeState, c: ModeConditions) -> float:
    """Rule 5: the speed cap while Lo is lost (taken once, when it is lost)."""
    if not c.lo_invalid:
        return math.inf
    return min(s.cap_mps if math.isfinite(s.cap_mps) else c.speed_mps, c.lo_coast_mps)


def _follow(s: ModeState, c: ModeConditions, signal_hold: bool) -> ModeState:
    mode = Mode.ACC if c.lo_in_range else Mode.CC
    return replace(s, mode=mode, direction=0, origin_lane=0, crossed=False, warning=False,
                   signal_hold=signal_hold, cap_mps=_cap(s, c))


def _in_manoeuvre(s: ModeState, c: ModeConditions, p: Params) -> ModeState:
    signal_on = signal_direction(c.turn_signal) == s.direction
    if not c.camera_ok or c.ld_invalid:  # rule 7: manoeuvre assistance ends
        return _follow(s, c, signal_hold=signal_on)
    moved = s.direction * (c.lane_index - s.origin_lane)
    crossed = s.crossed or lane.crossed(c.lane_index, s.origin_lane, s.direction)
    if crossed and moved <= 0:  # came back to the origin lane after crossing: aborted
        return _follow(s, c, signal_hold=signal_on)
    if not crossed and not signal_on:  # cancel before the line
        return _follow(s, c, signal_hold=False)
    if not crossed and not c.lc_safe \
            and s.direction * c.lat_offset_m < p.modes.commit_offset_m:  # not begun: rule 6
        return replace(_follow(s, c, signal_hold=False), warning=True)
    if lane.complete(c.lat_offset_m, c.lane_index, s.origin_lane, s.direction,
                     p.modes.lane_done_offset_m):
        return _follow(s, c, signal_hold=signal_on)
    keep_lo = not crossed and c.lo_in_range
    mode = Mode.LCACC if c.ld_in_range or keep_lo else Mode.CC
    return replace(s, mode=mode, crossed=crossed, cap_mps=_cap(s, c),
                   warning=signal_on and not crossed and not c.lc_safe)


def _engaged(s: ModeState, c: ModeConditions, p: Params) -> ModeState:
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


def _fault(s: ModeState, c: ModeConditions, p: Params) -> ModeState:
    """Rule 3: FAULT stays until the driver acts, or recovers after enough good cycles."""
    m = p.modes
    eligible = (c.host_ok and c.driver_ok and c.activated and s.recoveries < m.fault_max_recoveries
                and c.speed_mps >= m.min_speed_mps)
    good = s.good + 1 if eligible else 0
    if good < m.fault_recover_cycles:
        return replace(s, good=good)
    return _follow(replace(_OFF, recoveries=s.recoveries + 1), c, signal_hold=c.turn_signal != 0)


def next_state(state: ModeState, cond: ModeConditions, p: Params) -> ModeState:
    """One cycle of the mode logic (see the module docstring for the rules, in order)."""
    c = cond
    if c.driver_ok:
        if not c.activated:
            return _OFF
        if c.brake_pedal:
            return replace(_OFF, cancelled=state.cancelled or state.mode != Mode.OFF)
    if state.mode == Mode.OFF:
        ready = (c.driver_ok and c.host_ok and not state.cancelled and not c.lo_invalid
                 and (c.speed_mps >= p.modes.min_speed_mps or state.resume))
        return _follow(_OFF, c, signal_hold=False) if ready else state
    if state.mode == Mode.FAULT:
        return _fault(state, c, p)
    if not (c.host_ok and c.driver_ok):  # rule 4
        if state.hold >= p.modes.hold_cycles:
            return replace(_OFF, mode=Mode.FAULT, recoveries=state.recoveries)
        return replace(state, hold=state.hold + 1)
    return _engaged(replace(state, hold=0) if state.hold else state, c, p)


def degraded_flags(s: ModeState, c: ModeConditions) -> Degraded:
    """Which inputs are lost while the system is engaged or in FAULT (none while OFF)."""
    if s.mode == Mode.OFF:
        return Degraded(0)
    f = Degraded(0)
    for lost, bit in ((c.lo_invalid, Degraded.LO), (c.ld_invalid, Degraded.LD),
                      (c.rear_lost, Degraded.REAR), (not c.camera_ok, Degraded.CAMERA),
                      (not c.host_ok, Degraded.HOST), (not c.driver_ok, Degraded.DRIVER),
                      (s.holding, Degraded.HOLD)):
        if lost:
            f |= bit
    return f
