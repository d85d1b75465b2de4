"""Contract: core dataclasses -> frames -> supervisor -> core dataclasses, both directions."""

from __future__ import annotations

import dataclasses
import math

import pytest

from lcacc_ecu.can.codec import EncodeError, decode
from lcacc_ecu.can.contract import (
    ECU_CONSUMED,
    PLANT_CONSUMED,
    Contract,
    EcuDiagnostics,
    FaultKind,
    InjectCommand,
    SolverStatus,
    command_from,
    diagnostics_from,
    injection_from,
    inputs_from,
    message_id,
    sync_decoder,
    v2v_from,
    valid_mask,
)
from lcacc_ecu.can.supervision import KINDS, Supervisor
from lcacc_ecu.core.types import (
    AebStage,
    DriverInputs,
    HostState,
    Lane,
    LaneCamera,
    Mode,
    ObjectTrack,
    Outputs,
    Plan,
    Role,
    Source,
    TurnSignal,
    V2VObject,
)

T = 0.05
LD = ObjectTrack(present=True, gap_m=12.34, rel_speed_mps=1.25, speed_mps=23.61,
                 accel_mps2=-1.5, lane=Lane.LEFT, object_id=42)
HOST = HostState(speed_mps=22.22, accel_mps2=0.31, engine_speed_rpm=2150.5, gear=5)
CAM = LaneCamera(lat_offset_m=-0.432, lane_width_m=3.75, lane_index=2)
DRV = DriverInputs(turn_signal=TurnSignal.LEFT, acc_main=True, set_speed_mps=25.0,
                   time_gap_s=1.8, style=0.8, brake_pedal=True, gas_pedal=False)


def outputs(**kw: object) -> Outputs:
    base = dict(mode=Mode.LCACC, a_des_mps2=-1.23, throttle_deg=0.0, brake_pressure_pa=1.2e6,
                lambda_lo=0.4, lambda_ld=0.6, warning=True, warning_mask=0b1010,
                mss_margin_m=(1.0, -2.0, math.inf, -0.5), lane_progress=0.55, solver_ok=True,
                solver_fallback=False, solver_iterations=12, solver_time_us=800.0, valid=True)
    base.update(kw)
    return Outputs(**base)  # type: ignore[arg-type]


def sensor_frames(c: Contract, k: int, tracks: dict[Role, ObjectTrack] | None = None) -> list:
    frames = c.encode_tracks(tracks if tracks is not None else {Role.LD: LD})
    frames += [c.encode_host(HOST), c.encode_camera(CAM), c.encode_driver(DRV),
               c.encode_sync(k, k * T)]
    return frames


def ecu_after(cycles: int, tracks: dict[Role, ObjectTrack] | None = None) -> Supervisor:
    sup, c = Supervisor(ECU_CONSUMED), Contract()
    for k in range(cycles):
        for f in sensor_frames(c, k, tracks):
            assert sup.feed(f, k * T), decode(f)
    return sup


def test_inputs_round_trip() -> None:
    now = 2 * T
    inp = inputs_from(ecu_after(3), now)
    assert inp.t_s == now
    assert inp.host.valid and inp.host.age_s == 0.0
    assert inp.host.speed_mps == pytest.approx(22.22) and inp.host.gear == 5
    assert inp.host.accel_mps2 == pytest.approx(0.31)
    assert inp.host.engine_speed_rpm == pytest.approx(2150.5)
    assert inp.camera == LaneCamera(valid=True, age_s=0.0, lat_offset_m=pytest.approx(-0.432),
                                    lane_width_m=pytest.approx(3.75), lane_index=2)
    assert inp.driver.turn_signal is TurnSignal.LEFT and inp.driver.acc_main
    assert inp.driver.brake_pedal and not inp.driver.gas_pedal
    assert inp.driver.set_speed_mps == pytest.approx(25.0)
    assert inp.driver.time_gap_s == pytest.approx(1.8) and inp.driver.style == pytest.approx(0.8)
    ld = inp.ld
    assert ld.usable and ld.lane is Lane.LEFT and ld.object_id == 42
    assert ld.gap_m == pytest.approx(12.34) and ld.rel_speed_mps == pytest.approx(1.25)
    assert ld.speed_mps == pytest.approx(23.61) and ld.accel_mps2 == pytest.approx(-1.5)
    for absent in (inp.lo, inp.ro, inp.rd):  # present=0 frames: valid info "nobody there"
        assert absent == ObjectTrack(present=False, valid=True, age_s=0.0)


def test_sync_decoder_reads_hil_sync_and_ignores_other_or_short_frames() -> None:
    decode, c = sync_decoder(), Contract()
    assert decode(c.encode_sync(2, 0.1)) == (2, pytest.approx(0.1))
    short = c.encode_sync(3, 0.15)
    short.data, short.dlc = short.data[:-1], short.dlc - 1
    assert decode(short) is None
    assert decode(c.encode_host(HostState(valid=True, age_s=0.0))) is None


def test_never_received_gives_defaults_invalid_and_infinitely_old() -> None:
    inp = inputs_from(Supervisor(ECU_CONSUMED), 1.0)
    assert inp.host == HostState() and inp.camera == LaneCamera() and inp.lo == ObjectTrack()
    assert not inp.driver.valid and math.isinf(inp.driver.age_s)
    assert command_from(Supervisor(PLANT_CONSUMED), 1.0).valid is False


def test_validity_is_per_group() -> None:
    sup, c = ecu_after(3), Contract()
    now = 2 * T + 0.2  # everything timed out ...
    assert sup.feed(c.encode_host(HOST), now)  # ... the host state resumes (new counter)
    assert not inputs_from(sup, now).host.valid  # 1 of 2 frames after a timeout
    assert sup.feed(c.encode_host(HOST), now + T)
    inp = inputs_from(sup, now + T)
    assert inp.host.valid and inp.host.age_s == 0.0
    assert not inp.camera.valid and not inp.driver.valid and not inp.ld.valid
    assert inp.camera.age_s == pytest.approx(0.25)


def test_track_falls_back_to_radar_when_v2v_is_missing_or_for_another_object() -> None:
    sup, c = Supervisor(ECU_CONSUMED), Contract()
    obj, v2v = c.encode_track(Role.LO, LD)
    sup.feed(c.encode_host(HOST), 0.0)
    sup.feed(obj, 0.0)
    lo = inputs_from(sup, 0.0).lo
    assert lo.usable and lo.source == Source.RADAR and math.isinf(lo.v2v_age_s)
    assert lo.speed_mps == pytest.approx(22.22 + 1.25)  # host + relative speed
    other = Contract().encode_track(Role.LO, ObjectTrack(present=True, gap_m=5.0, object_id=7))
    sup.feed(other[1], 0.0)  # V2V of object 7 while the radar tracks 42
    assert inputs_from(sup, 0.0).lo.source == Source.RADAR
    assert not sup.feed(v2v, T)  # counter 0 again on V2V_LO: a repeat, rejected
    for k in (1, 2):  # in sequence on both streams; V2V_LO needs 2 good frames after the repeat
        for f in c.encode_track(Role.LO, LD):
            assert sup.feed(f, k * T)
        assert inputs_from(sup, k * T).lo.source == (Source.RADAR | Source.V2V if k == 2
                                                     else Source.RADAR)
    lo = inputs_from(sup, 2 * T).lo
    assert lo.usable and lo.object_id == 42 and lo.speed_mps == pytest.approx(23.61)
    assert lo.v2v_age_s == 0.0


def test_v2v_frame_carries_age_and_gnss_gap() -> None:
    sup, c = Supervisor(ECU_CONSUMED), Contract()
    msg = V2VObject(True, 0.15, 20.0, -1.0, 33.3, 5)
    assert sup.feed(c.encode_v2v(Role.LD, msg), 1.0)
    got = v2v_from(sup, Role.LD, 1.05)
    assert got.valid and got.age_s == pytest.approx(0.2)  # 0.15 s old when sent + 0.05 s
    assert got.gap_m == pytest.approx(33.3, abs=0.0625 / 2)
    assert (got.speed_mps, got.accel_mps2, got.object_id) == (20.0, -1.0, 5)
    assert decode(c.encode_v2v(Role.LD, V2VObject(True, 1.0, 20.0, 0.0, 0.0, 5)))[1]["AGE"] \
        == pytest.approx(0.35)  # saturates at the signal's range


def test_producer_saturates_to_the_dbc_ranges() -> None:
    c = Contract()
    far = ObjectTrack(present=True, gap_m=400.0, rel_speed_mps=-90.0, speed_mps=80.0,
                      accel_mps2=-30.0, object_id=300)
    obj, v2v = (decode(f)[1] for f in c.encode_track(Role.RD, far))
    assert obj["GAP"] == pytest.approx(250.0) and obj["REL_SPEED"] == pytest.approx(-70.0)
    assert obj["OBJECT_ID"] == 300 % 256 == v2v["OBJECT_ID"]
    assert v2v["SPEED"] == pytest.approx(69.45) and v2v["ACCEL"] == pytest.approx(-15.0)
    cmd = decode(c.encode_outputs(outputs(throttle_deg=120.0, brake_pressure_pa=-5.0,
                                          lane_progress=3.0), 1)[-1])[1]
    assert cmd["THROTTLE_ANGLE"] == pytest.approx(90.0) and cmd["BRAKE_PRESSURE"] == 0.0
    with pytest.raises(EncodeError, match="finite"):
        c.encode_host(HostState(speed_mps=math.nan))


def test_absent_object_is_sent_as_zeros() -> None:
    obj, v2v = Contract().encode_track(Role.LO, ObjectTrack(present=False, gap_m=33.0,
                                                            object_id=9))
    assert decode(obj)[1] == {"CRC": obj.data[0], "COUNTER": 0, "PRESENT": 0, "LANE": 0,
                              "GAP": 0.0, "REL_SPEED": 0.0, "OBJECT_ID": 0}
    assert bytes(v2v.data[1:]) == bytes(7)


def test_outputs_round_trip_to_the_plant() -> None:
    plant, ecu = Supervisor(PLANT_CONSUMED), Contract()
    for f in ecu.encode_outputs(outputs(), step=70_000):
        assert plant.feed(f, 1.0)
    cmd = command_from(plant, 1.0)
    assert cmd.valid and cmd.age_s == 0.0
    assert cmd.step == 70_000 - 65_536  # 16-bit echo
    assert cmd.mode is Mode.LCACC and cmd.warning and cmd.warning_mask == 0b1010
    assert cmd.throttle_deg == 0.0 and cmd.brake_pressure_pa == pytest.approx(1.2e6)
    assert cmd.a_des_mps2 == pytest.approx(-1.23)
    assert cmd.lambda_lo == pytest.approx(0.4) and cmd.lambda_ld == pytest.approx(0.6)
    assert cmd.lane_progress == pytest.approx(0.55)
    assert cmd.solver_status is SolverStatus.OK and cmd.inputs_valid


def test_a_command_half_way_between_two_steps_is_sent_alike_whatever_its_last_bits() -> None:
    """The jerk ramp puts a_des on 0.475 = 47.5 A_DES steps by construction; the MPC's last bits
    (BLAS, per CPU) must not pick 0.47 or 0.48 (codec.untied)."""
    frames = set()
    for rel in (0.0, 2e-16, -2e-16, 1e-13, -1e-13):
        out = dataclasses.replace(outputs(), a_des_mps2=0.475 * (1 + rel),
                                  throttle_deg=11.0125 * (1 + rel), brake_pressure_pa=0.0)
        sent = Contract().encode_outputs(out, step=1)
        frames.add(bytes(sent[-1].data))
        plant = Supervisor(PLANT_CONSUMED)
        assert all(plant.feed(f, 1.0) for f in sent)
        assert command_from(plant, 1.0).a_des_mps2 == pytest.approx(0.48)
    assert len(frames) == 1


def test_the_command_frame_closes_the_cycle() -> None:
    """A lock-step master steps on the ECU_CMD echo: the cycle's status and weights are sent
    before it, so what the trace records with a command is that command's own cycle."""
    frames = Contract().encode_outputs(outputs(), step=5)
    assert [f.arbitration_id for f in frames] == [
        message_id("ECU_STATUS"), message_id("ECU_WEIGHTS"), message_id("ECU_AEB"),
        message_id("ECU_CMD")]


def test_the_emergency_brake_state_reaches_the_plant_saturated_to_its_signals() -> None:
    out = outputs(aeb=AebStage.FULL, aeb_demand_mps2=6.5, aeb_need_mps2=math.inf, ttc_s=0.84)
    plant = Supervisor(PLANT_CONSUMED)
    for f in Contract().encode_outputs(out, step=3):
        assert plant.feed(f, 1.0)
    cmd = command_from(plant, 1.0)
    assert cmd.aeb == AebStage.FULL and cmd.aeb_demand_mps2 == pytest.approx(6.5)
    assert cmd.aeb_need_mps2 == pytest.approx(40.95)  # inf (inside min_gap_m): the DBC maximum
    assert cmd.ttc_s == pytest.approx(0.8)  # 0.1 s resolution
    calm = command_from(_fed(outputs()), 1.0)
    assert calm.aeb == AebStage.OFF and calm.ttc_s == pytest.approx(25.5)  # nobody closes


def _fed(out: Outputs) -> Supervisor:
    plant = Supervisor(PLANT_CONSUMED)
    for f in Contract().encode_outputs(out, step=3):
        plant.feed(f, 1.0)
    return plant


def test_effective_weights_reach_the_plant_and_read_nan_without_the_frame() -> None:
    out = outputs(plan=Plan.FOLLOWING, weights_eff=(0.0, 0.7, 0.3))
    plant = Supervisor(PLANT_CONSUMED)
    frames = Contract().encode_outputs(out, step=3)
    assert [f.arbitration_id for f in frames][1] == message_id("ECU_WEIGHTS")
    for f in frames:
        assert plant.feed(f, 1.0)
    cmd = command_from(plant, 1.0)
    assert cmd.plan == Plan.FOLLOWING
    assert cmd.weights_eff == pytest.approx((0.0, 0.7, 0.3), abs=0.004)
    old = Supervisor(PLANT_CONSUMED)  # an ECU that does not send ECU_WEIGHTS
    for f in (frames[0], frames[-1]):
        old.feed(f, 1.0)
    cmd = command_from(old, 1.0)
    assert cmd.valid and cmd.plan == 0 and all(math.isnan(w) for w in cmd.weights_eff)
    assert cmd.aeb == AebStage.OFF and math.isnan(cmd.aeb_need_mps2)  # nor ECU_AEB
    pair_only = Supervisor(["ECU_CMD", "ECU_STATUS"])  # a monitor that does not watch it
    for f in frames:
        pair_only.feed(f, 1.0)
    assert command_from(pair_only, 1.0).valid


@pytest.mark.parametrize(
    ("ok", "fallback", "status"),
    [(True, False, SolverStatus.OK), (False, True, SolverStatus.FALLBACK),
     (True, True, SolverStatus.FALLBACK), (False, False, SolverStatus.FAILED)],
)
def test_solver_status_mapping(ok: bool, fallback: bool, status: SolverStatus) -> None:
    st = Contract().encode_outputs(outputs(solver_ok=ok, solver_fallback=fallback), 0)[0]
    assert decode(st)[1]["SOLVER_STATUS"] == status


def test_diagnostics_round_trip_and_saturate() -> None:
    sup = ecu_after(2)
    own = Contract().encode_outputs(outputs(), 0)[-1]
    assert own.arbitration_id == message_id("ECU_CMD")
    assert not sup.feed(own, 2 * T)  # the ECU does not consume its own command: unknown
    d = EcuDiagnostics.from_supervisor(sup, 2 * T - 0.01, compute_time_us=1234.6,
                                       lateness_us=70_000, deadline_misses=3)
    assert d.rejected == {**dict.fromkeys(KINDS, 0), "unknown": 1}
    assert d.input_valid_mask == (1 << len(ECU_CONSUMED)) - 1
    plant = Supervisor(PLANT_CONSUMED)
    diag_sender = Contract()
    frames = diag_sender.encode_diag(d)
    assert len(frames) == 5  # timing, rejects, validity, security, V2V
    for f in frames:
        assert plant.feed(f, 0.0)
    got = diagnostics_from(plant, 0.0)
    assert got.valid and got.compute_time_us == 1235 and got.lateness_us == 65535
    assert got.deadline_misses == 3 and got.rejected["unknown"] == 1
    assert got.input_valid_mask == 0xFFF
    v2v = EcuDiagnostics(v2v_age_s=(0.1, math.inf, 0.5, 0.04), v2v_loss=0.3, sources=0b11_01)
    for f in diag_sender.encode_diag(v2v):
        assert plant.feed(f, 0.1)
    got = diagnostics_from(plant, 0.1)
    assert got.v2v_age_s == pytest.approx((0.1, math.inf, 0.5, 0.04))  # none: sent as 5.1 s
    assert got.v2v_loss == pytest.approx(0.3) and got.sources == 0b1101
    big = EcuDiagnostics(rejected={"crc": 999})
    assert decode(Contract().encode_diag(big)[1])[1]["REJ_CRC"] == 255


def test_valid_mask_bits_follow_ecu_consumed() -> None:
    sup, c = Supervisor(ECU_CONSUMED), Contract()
    sup.feed(c.encode_host(HOST), 0.0)
    sup.feed(c.encode_sync(0, 0.0), 0.0)
    bits = (1 << ECU_CONSUMED.index("HOST_STATE")) | (1 << ECU_CONSUMED.index("HIL_SYNC"))
    assert valid_mask(sup, 0.0) == bits == 0b1001_0000_0000


def test_injection_round_trip() -> None:
    plant, inj = Supervisor(PLANT_CONSUMED), Contract()
    assert plant.feed(inj.encode_inject("set_speed", 27.5), 0.0)
    got = injection_from(plant.get("HIL_INJECT", 0.0).values)
    assert got.command is InjectCommand.SET_SPEED and got.value == pytest.approx(27.5)
    frame = inj.encode_inject(InjectCommand.FAULT, fault_kind="drop", target_id="OBJ_LO",
                              duration_s=2.5)
    assert plant.feed(frame, 1.0)
    got = injection_from(plant.get("HIL_INJECT", 1.0).values)
    assert got.fault_kind is FaultKind.DROP and got.target_id == 0x200
    assert got.duration_s == pytest.approx(2.5)
    with pytest.raises(ValueError, match="set_speed"):
        inj.encode_inject("warp_speed", 1.0)
    with pytest.raises(EncodeError, match="VALUE"):
        inj.encode_inject("set_speed", 700.0)


def test_sync_wraps_and_rounds_to_milliseconds() -> None:
    values = decode(Contract().encode_sync(2**24 + 5, 12.3456))[1]
    assert values["STEP"] == 5 and values["SIM_TIME"] == pytest.approx(12.346)
