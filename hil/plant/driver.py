"""The driver model: turn signal, reaction to the ECU's warning, steering, pedals, ACC settings.

The paper's simulator had a human at the wheel; here a scripted driver decides when to signal
(at a time, or ``reaction_s`` after noticing Lo decelerate), how to treat the ECU's lane-change
warning (``wait`` for it to clear, ``abort``, or ``ignore``), steers the host along a quintic
lateral path ``steer_delay_s`` after signalling and switches the signal off once the lane change
is complete (the same ``lcacc_ecu.core.lane`` test the ECU uses). Warnings are heeded only before
steering starts: once the wheel is turned the driver is committed, unless a scripted or injected
cancel arrives before the line is crossed, in which case he steers back to the origin lane.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from hil.plant.lateral import LateralMotion, camera, lane_centre, lane_of
from lcacc_ecu.can.contract import InjectCommand
from lcacc_ecu.core import lane
from lcacc_ecu.core.types import DriverInputs, TurnSignal
from lcacc_ecu.units import mps


class Phase(StrEnum):
    """Lane-change phase as reported in the truth column ``lc_phase``."""

    NONE = "none"
    INTENT = "intent"  # signal on, not steering yet
    STEERING = "steering"  # moving, line not crossed
    CROSSED = "crossed"  # centre in the destination lane, not yet settled
    DONE = "done"  # settled in the destination lane, signal off
    ABORTED = "aborted"  # signal went off before the line was crossed


OBEDIENCE = ("wait", "abort", "ignore")
TRIGGERS = ("none", "time", "lo_decelerating", "vehicle_decelerating")
#: The driver's ACC settings and pedals a scripted event or a live injection may change.
SETTINGS = (InjectCommand.SET_SPEED, InjectCommand.TIME_GAP, InjectCommand.STYLE,
            InjectCommand.ACC_MAIN, InjectCommand.PEDAL_BRAKE, InjectCommand.PEDAL_GAS)


@dataclass(frozen=True)
class LaneChangePlan:
    """When and how the driver changes lane (at most one scripted manoeuvre per run)."""

    trigger: str = "none"
    at_s: float = 0.0  # "time": signal time; "lo_decelerating": watch from this time on
    direction: int = 1  # +1 left, -1 right
    accel_threshold_mps2: float = -0.5  # Lo "decelerating" below this
    reaction_s: float = 1.0  # from noticing Lo to the signal
    steer_delay_s: float = 1.5  # from the signal (or the warning clearing) to steering
    duration_s: float = 5.0  # lateral manoeuvre, centre to centre
    obedience: str = "wait"
    give_up_s: float = 10.0  # "wait": signal off when the warning lasts this long
    cancel_at_s: float | None = None  # scripted cancel (signal off) if not crossed by then
    watch: str | None = None  # "vehicle_decelerating": name of the vehicle watched


@dataclass(frozen=True)
class DriverEvent:
    """A scripted setting change at ``at_s``; pedals are released after ``duration_s``."""

    at_s: float
    kind: InjectCommand  # one of SETTINGS
    value: float  # SI: set speed in m/s, time gap in s, style c_style, pedals 0..1, acc 0/1
    duration_s: float | None = None


@dataclass(frozen=True)
class DriverSpec:
    """Initial ACC settings, scripted events and the lane-change plan."""

    acc_main: bool = True
    set_speed_mps: float = mps(100)
    time_gap_s: float = 1.5
    style: float = 1.0
    events: tuple[DriverEvent, ...] = ()
    lane_change: LaneChangePlan = field(default_factory=LaneChangePlan)


@dataclass(frozen=True)
class Maneuver:
    """An active lane change: the lane the host left and where it is going."""

    origin: int
    direction: int
    signal_s: float

    @property
    def destination(self) -> int:
        return self.origin + self.direction


class Driver:
    """Driver state and decisions; owns the host's lateral motion (the driver steers)."""

    def __init__(self, spec: DriverSpec, lateral: LateralMotion, lane_width_m: float,
                 n_lanes: int, done_offset_m: float) -> None:
        self.spec = spec
        self.plan = spec.lane_change
        self.lateral = lateral
        self.lane_width_m = lane_width_m
        self.n_lanes = n_lanes
        self.done_offset_m = done_offset_m
        self.acc_main = spec.acc_main
        self.set_speed_mps = spec.set_speed_mps
        self.time_gap_s = spec.time_gap_s
        self.style = spec.style
        self.brake_pedal = 0.0
        self.gas_pedal = 0.0
        self.turn_signal = TurnSignal.OFF
        self.phase = Phase.NONE
        self.maneuver: Maneuver | None = None
        self._pending = sorted(spec.events, key=lambda e: e.at_s)
        self._releases: list[tuple[float, InjectCommand]] = []
        self._triggered = self.plan.trigger == "none"
        self._noticed_s: float | None = None
        self._clear_since_s: float | None = None  # warning-free since (INTENT phase)

    # ---- observations -------------------------------------------------------------------
    def camera(self, t_s: float) -> tuple[int, float]:
        return camera(self.lateral.state(t_s).y_m, self.lane_width_m, self.n_lanes)

    def observe(self, t_s: float) -> None:
        """Phase transitions that follow from where the host is now (crossed, done)."""
        m = self.maneuver
        if m is None or self.phase not in (Phase.STEERING, Phase.CROSSED):
            return
        index, offset = self.camera(t_s)
        if self.phase is Phase.STEERING and lane.crossed(index, m.origin, m.direction):
            self.phase = Phase.CROSSED
        if self.phase is Phase.CROSSED and lane.complete(offset, index, m.origin, m.direction,
                                                         self.done_offset_m):
            self.phase = Phase.DONE
            self.turn_signal = TurnSignal.OFF
            self.maneuver = None

    # ---- decisions ----------------------------------------------------------------------
    def decide(self, t_s: float, warning: bool, watched_accel_mps2: float | None) -> None:
        """One decision step at ``t_s``: the ECU's warning, the watched vehicle's true accel.

        The watched vehicle is Lo (``lo_decelerating``) or ``plan.watch``; None when absent.
        """
        self._settings(t_s)
        if not self._triggered:
            self._watch_trigger(t_s, watched_accel_mps2)
        cancel = self.plan.cancel_at_s
        if self.phase is Phase.INTENT:
            self._intent(t_s, warning)
        if (cancel is not None and t_s >= cancel - 1e-9
                and self.phase in (Phase.INTENT, Phase.STEERING)):
            self.cancel(t_s)

    def _watch_trigger(self, t_s: float, lo_accel: float | None) -> None:
        p = self.plan
        if t_s < p.at_s - 1e-9:
            return
        if p.trigger == "time":
            self._triggered = True
            self.signal(p.direction, t_s)
            return
        if self._noticed_s is None and lo_accel is not None and lo_accel < p.accel_threshold_mps2:
            self._noticed_s = t_s
        if self._noticed_s is not None and t_s >= self._noticed_s + p.reaction_s - 1e-9:
            self._triggered = True
            self.signal(p.direction, t_s)

    def _intent(self, t_s: float, warning: bool) -> None:
        p, m = self.plan, self.maneuver
        assert m is not None
        heeded = warning and p.obedience != "ignore"
        if heeded and p.obedience == "abort":
            self.cancel(t_s)
            return
        if heeded:
            self._clear_since_s = None
            if t_s - m.signal_s >= p.give_up_s - 1e-9:
                self.cancel(t_s)
            return
        if self._clear_since_s is None:
            self._clear_since_s = t_s
        # Steer a reaction delay after the last moment the way was judged clear.
        if t_s >= self._clear_since_s + p.steer_delay_s - 1e-9:
            self.lateral.steer_to(lane_centre(m.destination, self.lane_width_m), t_s,
                                  p.duration_s)
            self.phase = Phase.STEERING

    def signal(self, direction: int, t_s: float) -> bool:
        """Turn the signal on for a lane change; False if there is no lane that way."""
        if self.maneuver is not None:
            return False
        origin = lane_of(self.lateral.state(t_s).y_m, self.lane_width_m, self.n_lanes)
        if not 0 <= origin + direction < self.n_lanes:
            return False
        self.maneuver = Maneuver(origin, direction, t_s)
        self.turn_signal = TurnSignal.LEFT if direction > 0 else TurnSignal.RIGHT
        self.phase = Phase.INTENT
        self._clear_since_s = None
        return True

    def cancel(self, t_s: float) -> None:
        """Signal off. Before the line: abort and steer back; after it: finish the change."""
        self.turn_signal = TurnSignal.OFF
        m = self.maneuver
        if m is None or self.phase is Phase.CROSSED:
            return
        if self.phase is Phase.STEERING:
            self.lateral.steer_to(lane_centre(m.origin, self.lane_width_m), t_s,
                                  self.plan.duration_s)
        self.phase = Phase.ABORTED
        self.maneuver = None

    def _settings(self, t_s: float) -> None:
        while self._releases and self._releases[0][0] <= t_s + 1e-9:
            self._apply(self._releases.pop(0)[1], 0.0)
        while self._pending and self._pending[0].at_s <= t_s + 1e-9:
            ev = self._pending.pop(0)
            self._apply(ev.kind, ev.value)
            if ev.duration_s is not None:
                self._releases.append((ev.at_s + ev.duration_s, ev.kind))
                self._releases.sort()

    def _apply(self, kind: InjectCommand, value: float) -> None:
        if kind is InjectCommand.SET_SPEED:
            self.set_speed_mps = value
        elif kind is InjectCommand.TIME_GAP:
            self.time_gap_s = value
        elif kind is InjectCommand.STYLE:
            self.style = value
        elif kind is InjectCommand.ACC_MAIN:
            self.acc_main = bool(value)
        elif kind is InjectCommand.PEDAL_BRAKE:
            self.brake_pedal = min(max(value, 0.0), 1.0)
        elif kind is InjectCommand.PEDAL_GAS:
            self.gas_pedal = min(max(value, 0.0), 1.0)
        else:
            raise ValueError(f"{kind.name.lower()} is not a driver setting")

    # ---- live injection -----------------------------------------------------------------
    def inject(self, command: InjectCommand, value: float, t_s: float) -> None:
        """Apply one live input from ``lcacc inject`` (SI units, as on the bus); a value that
        does not fit raises ValueError."""
        if command is InjectCommand.TURN_SIGNAL:
            code = int(value)
            if code == TurnSignal.OFF:
                self.cancel(t_s)
            elif code in (TurnSignal.LEFT, TurnSignal.RIGHT):
                self.signal(1 if code == TurnSignal.LEFT else -1, t_s)
            else:
                raise ValueError(f"turn_signal must be 0, 1 or 2 (got {value!r})")
        elif command is InjectCommand.RELEASE_PEDALS:
            self.brake_pedal = self.gas_pedal = 0.0
        else:
            self._apply(command, value)

    def inputs(self) -> DriverInputs:
        """What the body bus reports about the driver."""
        return DriverInputs(
            valid=True, age_s=0.0, turn_signal=self.turn_signal, acc_main=self.acc_main,
            set_speed_mps=self.set_speed_mps, time_gap_s=self.time_gap_s, style=self.style,
            brake_pedal=self.brake_pedal > 0.0, gas_pedal=self.gas_pedal > 0.0,
        )
