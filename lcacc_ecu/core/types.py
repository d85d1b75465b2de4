"""Plain data crossing the controller boundary: SI units, every input with its validity.

The shell (CAN decode + supervision, or a test) builds an :class:`Inputs` each cycle; the pure
controller turns it into :class:`Outputs`. Nothing here knows about CAN, clocks or files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag


class Mode(IntEnum):
    """Controller mode (paper section 1, plus OFF and FAULT)."""

    OFF = 0
    CC = 1
    ACC = 2
    LCACC = 3
    FAULT = 4


class TurnSignal(IntEnum):
    """Driver's lane-change intent."""

    OFF = 0
    LEFT = 1
    RIGHT = 2


class Lane(IntEnum):
    """Lane of an object relative to the host's current lane."""

    OWN = 0
    LEFT = 1
    RIGHT = 2


class Plan(IntEnum):
    """Which MPC plan was applied this cycle (ECU_WEIGHTS.PLAN)."""

    NONE = 0  # no MPC: OFF, FAULT, hold
    FOLLOWING = 1  # the plan that follows the leaders
    CRUISING = 2  # the plan that cruises at the set speed (ACC arbitration, or no leader)


class AebStage(IntEnum):
    """What the emergency-brake function does this cycle (ECU_AEB.AEB_STAGE, core/aeb.py)."""

    OFF = 0
    WARNING = 1  # takeover request: the driver is warned, the ACC brakes within ISO 15622
    PARTIAL = 2  # braking beyond the ACC's authority, up to envelope.aeb_full_mps2
    FULL = 3  # braking beyond envelope.aeb_full_mps2, up to envelope.hard_decel_mps2


class Role(IntEnum):
    """The four surrounding vehicles of the paper; value = bit index in warning masks."""

    LO = 0  # leader, originating lane
    LD = 1  # leader, destination lane
    RO = 2  # rear, originating lane
    RD = 3  # rear, destination lane


#: Role's members in order: iterating the enum class itself costs ~1 us a loop (per-cycle code)
ROLES: tuple[Role, ...] = tuple(Role)


class Source(IntFlag):
    """Which sensors a fused track's values come from (ECU_DIAG page V2V.SOURCES, 2 bits a role).

    RADAR: gap and relative speed measured by radar; V2V: the object's speed and acceleration
    from a fresh V2V message (extrapolated by its age). RADAR alone: speed = host + relative
    speed, acceleration estimated from the radar history; V2V alone: the gap from GNSS
    positions, shortened by a safety margin (lcacc_ecu/core/fusion.py, docs/v2v.md)."""

    NONE = 0
    RADAR = 1
    V2V = 2


class Degraded(IntFlag):
    """Inputs lost while the system is engaged (ECU_STATUS.DEGRADED; policy: docs/faults.md)."""

    LO = 1  # Lo track lost: CC capped at the speed when it was lost
    LD = 2  # Ld track lost: no lane change; a manoeuvre's assistance ends
    REAR = 4  # Ro or Rd track lost: no lane change may start
    CAMERA = 8  # lane camera lost: no lane change; a manoeuvre's assistance ends
    HOST = 16  # host state lost: hold, then FAULT
    DRIVER = 32  # driver inputs lost: hold, then FAULT
    HOLD = 64  # host/driver inputs transiently lost: command held (coast / keep braking)


@dataclass(frozen=True, slots=True)
class ObjectTrack:
    """One surrounding vehicle as radar + V2V report it.

    ``gap_m`` is the bumper-to-bumper longitudinal distance, always >= 0 (ahead for leaders,
    behind for rear vehicles). ``speed_mps`` and ``accel_mps2`` are the object's own values (V2V).
    An absent object (``present`` False) imposes no constraint anywhere.
    """

    present: bool = False
    valid: bool = False
    age_s: float = float("inf")
    gap_m: float = 0.0
    rel_speed_mps: float = 0.0  # v_object - v_host
    speed_mps: float = 0.0
    accel_mps2: float = 0.0
    lane: Lane = Lane.OWN
    object_id: int = 0
    source: int = Source.RADAR | Source.V2V  # what the values come from (default: the paper's)
    v2v_age_s: float = 0.0  # age of the V2V speed/acceleration (inf: none used)
    coasted: bool = False  # a lost track predicted on from its last estimate (tracks.py)

    @property
    def usable(self) -> bool:
        """Present and passed supervision, or a lost track's prediction (``coasted``): what
        may constrain the algorithm. Only a ``valid`` track is followed or judged safe."""
        return self.present and (self.valid or self.coasted)


@dataclass(frozen=True, slots=True)
class RadarObject:
    """One role's radar report (OBJ_xx): gap and relative speed, no acceleration."""

    present: bool = False
    valid: bool = False
    age_s: float = float("inf")
    gap_m: float = 0.0
    rel_speed_mps: float = 0.0
    lane: Lane = Lane.OWN
    object_id: int = 0


@dataclass(frozen=True, slots=True)
class V2VObject:
    """One role's latest V2V message (V2V_xx, an SAE J2735 basic safety message relayed by the
    on-board unit): the sender's own speed and acceleration and the gap from the two GNSS
    positions, all as of ``age_s`` ago (the message's latency plus its time on the bus)."""

    valid: bool = False
    age_s: float = float("inf")
    speed_mps: float = 0.0
    accel_mps2: float = 0.0
    gap_m: float = 0.0
    object_id: int = 0


@dataclass(frozen=True, slots=True)
class HostState:
    """Host vehicle longitudinal state from the vehicle bus."""

    valid: bool = False
    age_s: float = float("inf")
    speed_mps: float = 0.0
    accel_mps2: float = 0.0
    engine_speed_rpm: float = 0.0
    gear: int = 0  # 0 = neutral, 1.. = forward gears


@dataclass(frozen=True, slots=True)
class LaneCamera:
    """Lane camera: lateral offset from the current lane centre (+ left), lane width, lane index.

    ``lane_index`` counts lanes from the right-most (0) leftwards; the lane line is crossed when
    it changes. Progress of a manoeuvre is derived from offset + index change, see
    ``lcacc_ecu.core.lane``.
    """

    valid: bool = False
    age_s: float = float("inf")
    lat_offset_m: float = 0.0
    lane_width_m: float = 3.5
    lane_index: int = 0


@dataclass(frozen=True, slots=True)
class DriverInputs:
    """Driver/body inputs: intent, ACC settings, pedals (override)."""

    valid: bool = False
    age_s: float = float("inf")
    turn_signal: TurnSignal = TurnSignal.OFF
    acc_main: bool = False
    set_speed_mps: float = 0.0
    time_gap_s: float = 1.5
    style: float = 1.0  # c_style of eq. 2: > 1 conservative, < 1 aggressive
    brake_pedal: bool = False
    gas_pedal: bool = False


@dataclass(frozen=True, slots=True)
class Inputs:
    """Everything the controller sees in one cycle; ``t_s`` is time as a value."""

    t_s: float
    host: HostState = field(default_factory=HostState)
    camera: LaneCamera = field(default_factory=LaneCamera)
    driver: DriverInputs = field(default_factory=DriverInputs)
    lo: ObjectTrack = field(default_factory=ObjectTrack)
    ld: ObjectTrack = field(default_factory=ObjectTrack)
    ro: ObjectTrack = field(default_factory=ObjectTrack)
    rd: ObjectTrack = field(default_factory=ObjectTrack)

    def track(self, role: Role) -> ObjectTrack:
        return (self.lo, self.ld, self.ro, self.rd)[role]


@dataclass(frozen=True, slots=True)
class Outputs:
    """What the controller commands and reports each cycle.

    Invariant: never ``throttle_deg > 0`` and ``brake_pressure_pa > 0`` together, both within
    actuator limits. ``solver_time_us`` is the only field that may differ between two runs on
    the same inputs (it is measured); everything else is bit-identical.
    """

    mode: Mode
    a_des_mps2: float
    throttle_deg: float
    brake_pressure_pa: float
    lambda_lo: float
    lambda_ld: float
    warning: bool
    warning_mask: int  # bit Role.X set = that vehicle violates its MSS
    mss_margin_m: tuple[float, float, float, float]  # per Role; +inf where absent
    lane_progress: float  # 0 = origin lane centre, 0.5 = on the line, 1 = destination centre
    solver_ok: bool
    solver_fallback: bool
    solver_iterations: int
    solver_time_us: float
    valid: bool  # all essential inputs valid and fresh
    degraded: int = 0  # Degraded bits of this cycle
    takeover: bool = False  # takeover request: the situation needs more than ACC authority
    time_gap_s: float = 1.5  # the time gap the ECU targets (the driver's, clamped)
    # the tracking-cost weights of the applied plan (lo, ld, set speed): what the MPC used,
    # where lambda_lo/lambda_ld are the weight system's outputs (mpc.tracking_weights)
    plan: Plan = Plan.NONE
    weights_eff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    coop: bool = True  # the leaders are known by V2V: the LCACC's weights (else radar ACC's)
    profile: str = "product"  # the calibration that computed this (Params.profile)
    # the emergency-brake function (core/aeb.py, ECU_AEB): stage, demanded deceleration
    # (> 0 only while braking), the in-path leaders' required deceleration, time to collision
    aeb: AebStage = AebStage.OFF
    aeb_demand_mps2: float = 0.0
    aeb_need_mps2: float = 0.0
    ttc_s: float = math.inf
