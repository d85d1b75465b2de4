"""The mapping between frames and the core dataclasses, in both directions.

The plant and the ECU share this one definition of which signal carries which field.

Producer side: :class:`Contract` (holding one :class:`~lcacc_ecu.can.codec.Encoder`, i.e. one
sending node's alive counters) turns ``core.types`` values into frames. Physical values are
saturated to the DBC range of their signal, as a real sensor or actuator interface saturates
(a 300 m gap is sent as 250 m); object IDs wrap modulo 256 and step counters modulo their width.
An absent object (``present`` False) is sent with PRESENT 0 and every other signal 0.
Non-finite values raise :class:`~lcacc_ecu.can.codec.EncodeError` (a producer bug).

Consumer side: :func:`inputs_from` (ECU) and :func:`command_from` / :func:`diagnostics_from` /
:func:`injection_from` (plant) read a :class:`~lcacc_ecu.can.supervision.Supervisor` that was fed
the node's consumed messages (:data:`ECU_CONSUMED`, :data:`PLANT_CONSUMED`). Every group carries
``valid`` and ``age_s``. The two sources of a role are read separately (:func:`radar_from`,
:func:`v2v_from`: the V2V age is its time on the bus plus the message's AGE) and fused into the
role's track by ``lcacc_ecu.core.fusion`` (the node keeps the fusion's memory; without one,
:func:`inputs_from` fuses statelessly).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum

import can

from lcacc_ecu.can import e2e
from lcacc_ecu.can.codec import Encoder, signals_of, untied
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.supervision import KINDS, Received, Supervisor
from lcacc_ecu.core.fusion import FusionParams, fuse_role
from lcacc_ecu.core.params import PROFILES
from lcacc_ecu.core.types import (
    ROLES,
    AebStage,
    DriverInputs,
    HostState,
    Inputs,
    Lane,
    LaneCamera,
    Mode,
    ObjectTrack,
    Outputs,
    RadarObject,
    Role,
    TurnSignal,
    V2VObject,
)

OBJ_MESSAGES: dict[Role, str] = {r: f"OBJ_{r.name}" for r in Role}
V2V_MESSAGES: dict[Role, str] = {r: f"V2V_{r.name}" for r in Role}

#: Messages the ECU reads, in the bit order of ECU_DIAG.INPUT_VALID.
ECU_CONSUMED: tuple[str, ...] = (
    *OBJ_MESSAGES.values(),
    *V2V_MESSAGES.values(),
    "HOST_STATE",
    "LANE_CAMERA",
    "DRIVER_INPUTS",
    "HIL_SYNC",
)
#: Messages the ECU sends. Any received frame with one of these IDs is foreign (neither
#: SocketCAN nor the embedded bus loops a node's own frames back): a spoofing attempt.
ECU_TRANSMITTED: tuple[str, ...] = ("ECU_CMD", "ECU_STATUS", "ECU_WEIGHTS", "ECU_DIAG",
                                     "ECU_AEB")
#: The ECU's receive filter: what it consumes plus its own IDs, to detect spoofing.
ECU_RECEIVE: tuple[str, ...] = (*ECU_CONSUMED, *ECU_TRANSMITTED)
#: Messages the plant (HIL rig) reads.
PLANT_CONSUMED: tuple[str, ...] = ("ECU_CMD", "ECU_STATUS", "ECU_WEIGHTS", "ECU_DIAG",
                                   "ECU_AEB", "HIL_INJECT")


class SolverStatus(IntEnum):
    """ECU_STATUS.SOLVER_STATUS."""

    OK = 0
    FALLBACK = 1  # the QP failed and the fallback law was used
    FAILED = 2  # not ok and no fallback


class InjectCommand(IntEnum):
    """HIL_INJECT.COMMAND: what the plant's driver model is told to do."""

    TURN_SIGNAL = 0
    SET_SPEED = 1
    TIME_GAP = 2
    STYLE = 3
    ACC_MAIN = 4
    PEDAL_BRAKE = 5
    PEDAL_GAS = 6
    RELEASE_PEDALS = 7
    FAULT = 8


class FaultKind(IntEnum):
    """HIL_INJECT.FAULT_KIND: how the plant disturbs the frames of TARGET_ID (4 bits: room)."""

    NONE = 0
    DROP = 1  # stop sending: the receiver times out
    CRC = 2  # corrupt the E2E CRC
    COUNTER = 3  # alive counter stuck at its value when the fault began (CRC recomputed)
    DLC = 4  # one byte short
    RANGE = 5  # one signal's raw value beyond its DBC range (CRC recomputed)
    DELAY = 6  # hold the frames back N steps, then release them in order
    DUPLICATE = 7  # send every frame twice
    STUCK = 8  # frozen physical values, fresh counter and CRC
    NOISE = 9  # random bit flips in the payload (seeded)
    SPOOF = 10  # a forged frame with TARGET_ID (an ECU transmit ID) every step


class DiagPage(IntEnum):
    """ECU_DIAG.PAGE (multiplexer)."""

    TIMING = 0
    REJECTS = 1
    VALIDITY = 2
    SECURITY = 3
    V2V = 4


@dataclass(frozen=True, slots=True)
class EcuCommand:
    """What the plant receives from the ECU (ECU_CMD + ECU_STATUS), Outputs field names."""

    throttle_deg: float = 0.0
    brake_pressure_pa: float = 0.0
    a_des_mps2: float = 0.0
    step: int = 0  # low 16 bits of the HIL_SYNC step answered
    mode: Mode = Mode.OFF
    warning: bool = False
    warning_mask: int = 0
    lambda_lo: float = 0.0
    lambda_ld: float = 0.0
    lane_progress: float = 0.0
    solver_status: SolverStatus = SolverStatus.OK
    inputs_valid: bool = False  # Outputs.valid as the ECU reported it
    degraded: int = 0  # Outputs.degraded (core.types.Degraded bits)
    takeover: bool = False  # Outputs.takeover: takeover request to the driver
    time_gap_s: float = math.nan  # Outputs.time_gap_s: the time gap the ECU targets
    # ECU_WEIGHTS (Outputs.plan, Outputs.weights_eff): NaN until received and while stale
    plan: int = 0
    weights_eff: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    profile: str | None = None  # ECU_WEIGHTS.PROFILE: the calibration (Params.profile)
    coop: bool = False  # Outputs.coop: the leaders are known by V2V (LCACC weights)
    # ECU_AEB (Outputs.aeb ...): OFF / 0 / NaN until received and while stale
    aeb: AebStage = AebStage.OFF
    aeb_demand_mps2: float = 0.0
    aeb_need_mps2: float = math.nan
    ttc_s: float = math.nan
    valid: bool = False  # both frames passed supervision and are fresh
    age_s: float = math.inf


@dataclass(frozen=True, slots=True)
class EcuDiagnostics:
    """The ECU's diagnostics (ECU_DIAG); ``rejected`` maps supervision kinds to counts."""

    compute_time_us: float = 0.0
    lateness_us: float = 0.0
    deadline_misses: int = 0
    rejected: Mapping[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))
    input_valid_mask: int = 0  # bit n = ECU_CONSUMED[n] valid
    lost_frames: int = 0
    spoofed: int = 0  # received frames with an ECU transmit ID the ECU did not send
    implausible_mask: int = 0  # bit 4*role + reason (lcacc_ecu.guard.Implausible)
    foreign: bool = False  # lockout: a CRC-valid foreign sender of the ECU's IDs
    bus_disturbed: bool = False  # minimal-risk hold during a bus disturbance
    e2e_trips: int = 0
    sync_ignored: int = 0
    v2v_age_s: tuple[float, ...] = (math.inf,) * 4  # per Role, inf: no V2V
    v2v_loss: float = 0.0  # fraction of the expected V2V messages that did not arrive
    sources: int = 0  # 2 bits per role: core.types.Source of each fused track
    valid: bool = False  # set when read from the bus
    age_s: float = math.inf

    @classmethod
    def from_supervisor(
        cls,
        sup: Supervisor,
        now_s: float,
        *,
        compute_time_us: float,
        lateness_us: float,
        deadline_misses: int,
        spoofed: int = 0,
        implausible_mask: int = 0,
        foreign: bool = False,
        bus_disturbed: bool = False,
        sync_ignored: int = 0,
        v2v_age_s: tuple[float, ...] = (math.inf,) * 4,
        v2v_loss: float = 0.0,
        sources: int = 0,
    ) -> EcuDiagnostics:
        """The ECU node's own diagnostics from its supervisor and its timing measurements."""
        return cls(
            compute_time_us=compute_time_us,
            lateness_us=lateness_us,
            deadline_misses=deadline_misses,
            rejected=sup.totals,
            input_valid_mask=valid_mask(sup, now_s),
            lost_frames=sum(sup.lost_frames.values()),
            spoofed=spoofed,
            implausible_mask=implausible_mask,
            foreign=foreign,
            bus_disturbed=bus_disturbed,
            e2e_trips=sum(sup.e2e_trips.values()),
            sync_ignored=sync_ignored,
            v2v_age_s=v2v_age_s,
            v2v_loss=v2v_loss,
            sources=sources,
        )


@dataclass(frozen=True, slots=True)
class Injection:
    """One HIL_INJECT command (see the VALUE comment in the DBC for the meaning of value)."""

    command: InjectCommand
    value: float = 0.0
    fault_kind: FaultKind = FaultKind.NONE
    target_id: int = 0
    duration_s: float = 0.0


_REJ_SIGNALS = {"crc": "REJ_CRC", "counter": "REJ_COUNTER", "dlc": "REJ_DLC",
                "range": "REJ_RANGE", "timeout": "REJ_TIMEOUT", "unknown": "REJ_UNKNOWN"}


def _enum(enum_type: type[IntEnum], value: object) -> IntEnum:
    """An enum member from a member, its value or its (case-insensitive) name."""
    if isinstance(value, str):
        try:
            return enum_type[value.upper()]
        except KeyError:
            names = ", ".join(m.name.lower() for m in enum_type)
            raise ValueError(f"unknown {enum_type.__name__} {value!r} (known: {names})") from None
    return enum_type(int(value))  # type: ignore[call-overload]


class Contract:
    """Producer side: core dataclasses -> frames, with one node's alive counters."""

    def __init__(self, encoder: Encoder | None = None) -> None:
        self.encoder = encoder or Encoder()
        cmd = self.encoder.db.get_message_by_name("ECU_CMD")
        self._cmd_step = {s.name: (float(s.scale), float(s.offset)) for s in cmd.signals}

    def _sat(self, message: str, values: Mapping[str, float]) -> can.Message:
        """Saturate each value to its signal's DBC range, then encode (a NaN stays NaN and is
        rejected by the encoder): :meth:`Encoder.encode_saturated`."""
        return self.encoder.encode_saturated(message, values)

    def encode_radar(self, role: Role, r: RadarObject) -> can.Message:
        """OBJ_xx: the radar's report of one role (absent: PRESENT 0, every other signal 0)."""
        if not r.present:
            obj = dict(PRESENT=0, LANE=0, GAP=0.0, REL_SPEED=0.0, OBJECT_ID=0)
        else:
            obj = dict(PRESENT=1, LANE=int(r.lane), GAP=r.gap_m, REL_SPEED=r.rel_speed_mps,
                       OBJECT_ID=int(r.object_id) % 256)
        return self._sat(OBJ_MESSAGES[Role(role)], obj)

    def encode_v2v(self, role: Role, m: V2VObject) -> can.Message:
        """V2V_xx: one relayed V2V message of the role's vehicle, AGE = its age when sent."""
        return self._sat(V2V_MESSAGES[Role(role)], dict(
            SPEED=m.speed_mps, ACCEL=m.accel_mps2, AGE=m.age_s, GAP=m.gap_m,
            OBJECT_ID=int(m.object_id) % 256))

    def encode_track(self, role: Role, t: ObjectTrack) -> list[can.Message]:
        """OBJ_xx and V2V_xx of one role from one track (both sources agree, age 0): test
        equipment and benchmarks; the plant sends its two sources separately."""
        role = Role(role)
        if not t.present:
            return [self.encode_radar(role, RadarObject()),
                    self._sat(V2V_MESSAGES[role], dict(SPEED=0.0, ACCEL=0.0, AGE=0.0, GAP=0.0,
                                                       OBJECT_ID=0))]
        radar = RadarObject(True, True, 0.0, t.gap_m, t.rel_speed_mps, t.lane, t.object_id)
        v2v = V2VObject(True, 0.0, t.speed_mps, t.accel_mps2, t.gap_m, t.object_id)
        return [self.encode_radar(role, radar), self.encode_v2v(role, v2v)]

    def encode_tracks(self, tracks: Mapping[Role, ObjectTrack]) -> list[can.Message]:
        """All roles in Role order; a role missing from ``tracks`` is sent as absent."""
        out: list[can.Message] = []
        for role in Role:
            out += self.encode_track(role, tracks.get(role, ObjectTrack()))
        return out

    def encode_host(self, h: HostState) -> can.Message:
        return self._sat("HOST_STATE", dict(SPEED=h.speed_mps, ACCEL=h.accel_mps2,
                                            ENGINE_SPEED=h.engine_speed_rpm, GEAR=int(h.gear)))

    def encode_camera(self, c: LaneCamera) -> can.Message:
        return self._sat("LANE_CAMERA", dict(LAT_OFFSET=c.lat_offset_m,
                                             LANE_WIDTH=c.lane_width_m,
                                             LANE_INDEX=int(c.lane_index)))

    def encode_driver(self, d: DriverInputs) -> can.Message:
        return self._sat("DRIVER_INPUTS", dict(
            TURN_SIGNAL=int(d.turn_signal), ACC_MAIN=int(d.acc_main),
            BRAKE_PEDAL=int(d.brake_pedal), GAS_PEDAL=int(d.gas_pedal),
            SET_SPEED=d.set_speed_mps, TIME_GAP=d.time_gap_s, STYLE=d.style))

    def encode_outputs(self, out: Outputs, step: int) -> list[can.Message]:
        """ECU_STATUS, ECU_WEIGHTS, ECU_AEB, then ECU_CMD (with the lock-step ``step`` echo, modulo
        2**16). The command closes the cycle: a lock-step master steps as soon as it has the
        echo, so this cycle's status must already be on the bus (sent after it, the trace's
        mode and takeover columns were one cycle older than its a_des).

        The command's values come out of the MPC, through BLAS: they are :func:`untied` first,
        so that no machine's last bits pick the raw step of a value half-way between two."""
        if out.solver_fallback:
            status = SolverStatus.FALLBACK
        elif out.solver_ok:
            status = SolverStatus.OK
        else:
            status = SolverStatus.FAILED
        q = self._cmd_step
        cmd = self._sat("ECU_CMD", dict(
            THROTTLE_ANGLE=untied(out.throttle_deg, *q["THROTTLE_ANGLE"]),
            BRAKE_PRESSURE=untied(out.brake_pressure_pa, *q["BRAKE_PRESSURE"]),
            A_DES=untied(out.a_des_mps2, *q["A_DES"]), STEP=int(step) % 65536))
        st = self._sat("ECU_STATUS", dict(
            MODE=int(out.mode), WARNING=int(out.warning), WARNING_MASK=out.warning_mask & 0xF,
            SOLVER_STATUS=int(status), VALID=int(out.valid), LAMBDA_LO=out.lambda_lo,
            LAMBDA_LD=out.lambda_ld, LANE_PROGRESS=out.lane_progress, COOP=int(out.coop),
            DEGRADED=out.degraded & 0x7F, TAKEOVER=int(out.takeover), TIME_GAP=out.time_gap_s))
        w_lo, w_ld, w_cc = out.weights_eff
        weights = self._sat("ECU_WEIGHTS", dict(PLAN=int(out.plan), W_LO=w_lo, W_LD=w_ld,
                                                W_CC=w_cc, PROFILE=PROFILES.index(out.profile)))
        aeb = self._sat("ECU_AEB", dict(AEB_STAGE=int(out.aeb), AEB_DEMAND=out.aeb_demand_mps2,
                                        AEB_NEED=out.aeb_need_mps2, AEB_TTC=out.ttc_s))
        return [st, weights, aeb, cmd]

    def encode_diag(self, d: EcuDiagnostics) -> list[can.Message]:
        """The five ECU_DIAG pages (timing, rejects, validity, security, V2V); back to back."""
        timing = self._sat("ECU_DIAG", dict(PAGE=DiagPage.TIMING, COMPUTE_TIME=d.compute_time_us,
                                            LATENESS=d.lateness_us,
                                            DEADLINE_MISSES=d.deadline_misses))
        rej: dict[str, float] = {"PAGE": DiagPage.REJECTS}
        for kind, sig in _REJ_SIGNALS.items():
            rej[sig] = d.rejected.get(kind, 0)
        rejects = self._sat("ECU_DIAG", rej)
        validity = self._sat("ECU_DIAG", dict(PAGE=DiagPage.VALIDITY,
                                              INPUT_VALID=d.input_valid_mask & 0xFFFF,
                                              LOST_FRAMES=d.lost_frames, SPOOFED=d.spoofed))
        security = self._sat("ECU_DIAG", dict(PAGE=DiagPage.SECURITY,
                                              IMPLAUSIBLE=d.implausible_mask & 0xFFFF,
                                              FOREIGN=int(d.foreign),
                                              BUS_DISTURBED=int(d.bus_disturbed),
                                              E2E_TRIPS=d.e2e_trips, SYNC_IGNORED=d.sync_ignored))
        ages = {f"V2V_AGE_{r.name}": min(a, V2V_AGE_NONE_S)
                for r, a in zip(ROLES, d.v2v_age_s, strict=True)}
        v2v = self._sat("ECU_DIAG", dict(PAGE=DiagPage.V2V, **ages, V2V_LOSS=100.0 * d.v2v_loss,
                                         SOURCES=d.sources & 0xFF))
        return [timing, rejects, validity, security, v2v]

    def encode_sync(self, step: int, sim_time_s: float) -> can.Message:
        """HIL_SYNC: step modulo 2**24, simulated time rounded to 1 ms (E2E protected)."""
        return self.encoder.encode("HIL_SYNC", dict(STEP=int(step) % SYNC_STEP_MODULO,
                                                    SIM_TIME=round(sim_time_s * 1000) / 1000))

    def encode_inject(
        self,
        command: InjectCommand | str | int,
        value: float = 0.0,
        *,
        fault_kind: FaultKind | str | int = FaultKind.NONE,
        target_id: int | str = 0,
        duration_s: float = 0.0,
    ) -> can.Message:
        """HIL_INJECT; ``command``/``fault_kind`` by member, value or name, ``target_id`` by
        frame ID or message name. Not saturated: a bad value raises (it is a user's typo)."""
        if isinstance(target_id, str):
            target_id = self.encoder.db.get_message_by_name(target_id).frame_id
        return self.encoder.encode("HIL_INJECT", dict(
            COMMAND=int(_enum(InjectCommand, command)),
            FAULT_KIND=int(_enum(FaultKind, fault_kind)),
            TARGET_ID=int(target_id), DURATION=duration_s, VALUE=value))


# -- consumer side ------------------------------------------------------------------------


def _both(a: Received, b: Received) -> tuple[bool, float]:
    return a.valid and b.valid, max(a.age_s, b.age_s)


def radar_from(sup: Supervisor, role: Role, now_s: float) -> RadarObject:
    """One role's radar report from OBJ_xx (never seen: invalid)."""
    obj = sup.get(OBJ_MESSAGES[role], now_s)
    o = obj.values
    if not o:
        return RadarObject()
    if not o["PRESENT"]:
        return RadarObject(present=False, valid=obj.valid, age_s=obj.age_s)
    return RadarObject(True, obj.valid, obj.age_s, o["GAP"], o["REL_SPEED"], Lane(int(o["LANE"])),
                       int(o["OBJECT_ID"]))


def v2v_from(sup: Supervisor, role: Role, now_s: float) -> V2VObject:
    """One role's latest V2V message from V2V_xx; its age = time on the bus + AGE."""
    r = sup.get(V2V_MESSAGES[role], now_s)
    w = r.values
    if not w:
        return V2VObject()
    return V2VObject(r.valid, r.age_s + w.get("AGE", 0.0), w["SPEED"], w["ACCEL"],
                     w.get("GAP", 0.0), int(w["OBJECT_ID"]))


def sources_from(sup: Supervisor, now_s: float) -> tuple[tuple[RadarObject, V2VObject], ...]:
    """(radar, V2V) of every role, in Role order: the fusion's input."""
    return tuple((radar_from(sup, r, now_s), v2v_from(sup, r, now_s)) for r in ROLES)


def track_from(sup: Supervisor, role: Role, now_s: float) -> ObjectTrack:
    """One role's track from OBJ_xx + V2V_xx, fused without memory (core.fusion)."""
    host = sup.get("HOST_STATE", now_s).values
    track, _ = fuse_role(None, radar_from(sup, role, now_s), v2v_from(sup, role, now_s),
                         host.get("SPEED", 0.0), host.get("ACCEL", 0.0), now_s, role,
                         FusionParams())
    return track


def inputs_from(sup: Supervisor, now_s: float,
                tracks: tuple[ObjectTrack, ...] | None = None) -> Inputs:
    """The controller's Inputs at ``now_s`` from an ECU supervisor (never-seen groups: defaults
    with valid False and age inf); ``tracks``: the fused tracks (None: fused without memory)."""
    r = sup.get("HOST_STATE", now_s)
    v = r.values
    host = HostState(valid=r.valid, age_s=r.age_s, speed_mps=v["SPEED"], accel_mps2=v["ACCEL"],
                     engine_speed_rpm=v["ENGINE_SPEED"], gear=int(v["GEAR"])) if v else HostState()
    r = sup.get("LANE_CAMERA", now_s)
    v = r.values
    camera = LaneCamera(valid=r.valid, age_s=r.age_s, lat_offset_m=v["LAT_OFFSET"],
                        lane_width_m=v["LANE_WIDTH"], lane_index=int(v["LANE_INDEX"])) \
        if v else LaneCamera()
    r = sup.get("DRIVER_INPUTS", now_s)
    v = r.values
    driver = DriverInputs(
        valid=r.valid, age_s=r.age_s, turn_signal=TurnSignal(int(v["TURN_SIGNAL"])),
        acc_main=bool(v["ACC_MAIN"]), set_speed_mps=v["SET_SPEED"], time_gap_s=v["TIME_GAP"],
        style=v["STYLE"], brake_pedal=bool(v["BRAKE_PEDAL"]), gas_pedal=bool(v["GAS_PEDAL"]),
    ) if v else DriverInputs()
    lo, ld, ro, rd = tracks if tracks is not None else (track_from(sup, r, now_s) for r in ROLES)
    return Inputs(t_s=now_s, host=host, camera=camera, driver=driver, lo=lo, ld=ld, ro=ro, rd=rd)


def valid_mask(sup: Supervisor, now_s: float, names: tuple[str, ...] = ECU_CONSUMED) -> int:
    """Bit n set = ``names[n]`` valid (ECU_DIAG.INPUT_VALID)."""
    return sum(1 << i for i, name in enumerate(names) if sup.valid(name, now_s))


def command_from(sup: Supervisor, now_s: float) -> EcuCommand:
    """What the ECU last commanded, from a plant supervisor (ECU_CMD + ECU_STATUS)."""
    cmd, st = sup.get("ECU_CMD", now_s), sup.get("ECU_STATUS", now_s)
    if not cmd.values or not st.values:
        return EcuCommand(age_s=max(cmd.age_s, st.age_s))
    c, s = cmd.values, st.values
    valid, age = _both(cmd, st)
    supervised = "ECU_WEIGHTS" in sup.consumed  # a supervisor may watch CMD and STATUS only
    w = sup.get("ECU_WEIGHTS", now_s) if supervised else None
    fresh = w is not None and bool(w.values) and w.valid
    plan = int(w.values["PLAN"]) if w is not None and fresh else 0
    profile = PROFILES[int(w.values["PROFILE"])] if w is not None and fresh else None
    weights = (w.values["W_LO"], w.values["W_LD"], w.values["W_CC"]) \
        if w is not None and fresh else (math.nan, math.nan, math.nan)
    e = sup.get("ECU_AEB", now_s) if "ECU_AEB" in sup.consumed else None
    aeb = e.values if e is not None and e.values and e.valid else None
    return EcuCommand(
        throttle_deg=c["THROTTLE_ANGLE"], brake_pressure_pa=c["BRAKE_PRESSURE"],
        a_des_mps2=c["A_DES"], step=int(c["STEP"]), mode=Mode(int(s["MODE"])),
        warning=bool(s["WARNING"]), warning_mask=int(s["WARNING_MASK"]),
        lambda_lo=s["LAMBDA_LO"], lambda_ld=s["LAMBDA_LD"], lane_progress=s["LANE_PROGRESS"],
        solver_status=SolverStatus(int(s["SOLVER_STATUS"])), inputs_valid=bool(s["VALID"]),
        degraded=int(s["DEGRADED"]), takeover=bool(s["TAKEOVER"]), time_gap_s=s["TIME_GAP"],
        plan=plan, weights_eff=weights, profile=profile, coop=bool(s.get("COOP", 0)),
        aeb=AebStage(int(aeb["AEB_STAGE"])) if aeb else AebStage.OFF,
        aeb_demand_mps2=aeb["AEB_DEMAND"] if aeb else 0.0,
        aeb_need_mps2=aeb["AEB_NEED"] if aeb else math.nan,
        ttc_s=aeb["AEB_TTC"] if aeb else math.nan,
        valid=valid, age_s=age,
    )


def diagnostics_from(sup: Supervisor, now_s: float) -> EcuDiagnostics:
    """The ECU's diagnostics as last received (pages not yet seen read as 0)."""
    r = sup.get("ECU_DIAG", now_s)
    v = r.values
    if not v:
        return EcuDiagnostics()
    return EcuDiagnostics(
        compute_time_us=v.get("COMPUTE_TIME", 0.0), lateness_us=v.get("LATENESS", 0.0),
        deadline_misses=int(v.get("DEADLINE_MISSES", 0)),
        rejected={kind: int(v.get(sig, 0)) for kind, sig in _REJ_SIGNALS.items()},
        input_valid_mask=int(v.get("INPUT_VALID", 0)), lost_frames=int(v.get("LOST_FRAMES", 0)),
        spoofed=int(v.get("SPOOFED", 0)), implausible_mask=int(v.get("IMPLAUSIBLE", 0)),
        foreign=bool(v.get("FOREIGN", 0)), bus_disturbed=bool(v.get("BUS_DISTURBED", 0)),
        e2e_trips=int(v.get("E2E_TRIPS", 0)), sync_ignored=int(v.get("SYNC_IGNORED", 0)),
        v2v_age_s=tuple(_v2v_age(v.get(f"V2V_AGE_{role.name}")) for role in ROLES),
        v2v_loss=v.get("V2V_LOSS", 0.0) / 100.0, sources=int(v.get("SOURCES", 0)),
        valid=r.valid, age_s=r.age_s,
    )


V2V_AGE_NONE_S = 5.1  # ECU_DIAG.V2V_AGE_xx at its maximum: no V2V for the role (or older)


def _v2v_age(value: float | None) -> float:
    """A V2V age from ECU_DIAG: the saturated maximum (and a page not yet seen) reads inf."""
    return math.inf if value is None or value >= V2V_AGE_NONE_S - 1e-6 else value


def injection_from(values: Mapping[str, float]) -> Injection:
    """An Injection from the values of an accepted HIL_INJECT frame (``sup.get(...).values``)."""
    return Injection(
        command=InjectCommand(int(values["COMMAND"])), value=float(values["VALUE"]),
        fault_kind=FaultKind(int(values["FAULT_KIND"])), target_id=int(values["TARGET_ID"]),
        duration_s=float(values["DURATION"]),
    )


def message_id(name: str) -> int:
    """Frame ID of a message of the contract."""
    return load_database().get_message_by_name(name).frame_id


SYNC_STEP_MODULO = 2**24  # HIL_SYNC_STEP is 24 bits: 9.7 days of 20 Hz steps
SYNC_RESYNC = 3  # out-of-sequence syncs that agree among themselves before the ECU follows them
SYNC_RESYNC_SILENCE_S = 0.5  # ... and only once no in-sequence sync came for this long (wall)


class SyncGuard:
    """For the lock-step clock: (step, simulated time) of a genuine HIL_SYNC frame, else None.

    A sync counts only when its length and E2E CRC are right and its STEP continues the
    sequence (last + 1 modulo 2**24) with a simulated time that does not go back: a forged
    sync (a jump in time, a repeated or stale step) is no tick; it reaches supervision as a
    bad HIL_SYNC frame and is counted in :attr:`ignored`. The first sync sets the reference;
    ``SYNC_RESYNC`` out-of-sequence syncs in sequence with each other (a restarted time
    master, syncs the ECU missed) re-synchronise, as AUTOSAR's E2E profile 2 does after a
    wrong sequence, but only when the genuine sequence has been silent for
    ``SYNC_RESYNC_SILENCE_S`` of wall time: while the real master ticks, a forger never wins.
    """

    def __init__(self, now: Callable[[], float] = time.monotonic) -> None:
        self._now = now
        self._last_wall = -math.inf
        self._msg = load_database().get_message_by_name("HIL_SYNC")
        self._data_id = e2e.fixed_data_id(self._msg)
        self._last: tuple[int, float] | None = None
        self._pending: list[tuple[int, float]] = []
        self.ignored = 0
        self.resyncs = 0

    def reset(self) -> None:
        self._last = None
        self._pending = []

    def _well_formed(self, msg: can.Message) -> tuple[int, float] | None:
        sync = self._msg
        if msg.arbitration_id != sync.frame_id or msg.is_extended_id \
                or len(msg.data) != sync.length:
            return None
        data = bytes(msg.data)
        if self._data_id is None or not e2e.crc_ok_id(data, self._data_id):
            self.ignored += 1
            return None
        try:
            values = signals_of(sync, data, decode_choices=False)
        except Exception:  # a malformed sync is no sync
            self.ignored += 1
            return None
        return int(values["HIL_SYNC_STEP"]), float(values["SIM_TIME"])

    def __call__(self, msg: can.Message) -> tuple[int, float] | None:
        got = self._well_formed(msg)
        if got is None:
            return None
        now = self._now()
        if self._last is None or _follows(self._last, got):
            self._last, self._pending, self._last_wall = got, [], now
            return got
        self.ignored += 1
        if self._pending and _follows(self._pending[-1], got):
            self._pending.append(got)
        else:
            self._pending = [got]
        if len(self._pending) >= SYNC_RESYNC and now - self._last_wall >= SYNC_RESYNC_SILENCE_S:
            self.resyncs += 1
            self._last, self._pending, self._last_wall = got, [], now
            return got
        return None


def _follows(last: tuple[int, float], new: tuple[int, float]) -> bool:
    return (new[0] - last[0]) % SYNC_STEP_MODULO == 1 and new[1] >= last[1]


def sync_decoder() -> SyncGuard:
    """For the lock-step clock: a :class:`SyncGuard` (genuine, in-sequence syncs only)."""
    return SyncGuard()
