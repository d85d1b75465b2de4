"""The ECU node fuses radar and V2V and reports the V2V age, loss rate and source mix on
ECU_DIAG (page V2V) and the cooperative weights on ECU_STATUS.COOP."""

from __future__ import annotations

from collections.abc import Callable

import can
import pytest

from lcacc_ecu.can.codec import decode
from lcacc_ecu.can.contract import Contract
from lcacc_ecu.clock import Tick
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import (
    DriverInputs,
    HostState,
    LaneCamera,
    Mode,
    RadarObject,
    Role,
    V2VObject,
)
from lcacc_ecu.node import EcuNode

T = 0.05
HOST = HostState(True, 0.0, 25.0, 0.0, 2000.0, 5)
CAM = LaneCamera(True, 0.0, 0.0, 3.5, 0)
DRV = DriverInputs(True, 0.0, acc_main=True, set_speed_mps=25.0, time_gap_s=1.5)


def drive(channel: str, steps: int,
          frames_at: Callable[[int, float], list[can.Message]]) -> list[tuple[float, str, dict]]:
    """Cycle an ECU node (lock-step ticks, no clock) on a virtual bus with ``frames_at(k, t)``
    each step; every frame it sends, decoded: (t, message name, values by field)."""
    ecu_bus = can.Bus(interface="virtual", channel=channel)
    listener = can.Bus(interface="virtual", channel=channel)
    node = EcuNode(ecu_bus, Params(), clock=None)  # type: ignore[arg-type]
    sent: list[tuple[float, str, dict]] = []
    try:
        for k in range(steps):
            t = k * T
            node.cycle(Tick(k, t, [(f, t) for f in frames_at(k, t)]))
            while (msg := listener.recv(timeout=0.0)) is not None:
                name, values = decode(msg)
                sent.append((t, name, values))
    finally:
        ecu_bus.shutdown()
        listener.shutdown()
    return sent


def test_v2v_loss_and_sources_reach_ecu_diag_and_status() -> None:
    sender = Contract()

    def frames(k: int, t: float) -> list[can.Message]:  # 4 s: V2V at 10 Hz for 2 s, then lost
        out = [sender.encode_host(HOST), sender.encode_camera(CAM), sender.encode_driver(DRV),
               sender.encode_radar(Role.LO, RadarObject(True, True, 0.0, 37.5, 0.0,
                                                        object_id=3))]
        out += [sender.encode_radar(r, RadarObject(False, True, 0.0))
                for r in (Role.LD, Role.RO, Role.RD)]
        if k % 2 == 0 and t < 2.0:
            out.append(sender.encode_v2v(Role.LO, V2VObject(True, 0.05, 25.0, 0.0, 38.0, 3)))
        return out

    sent = drive("test-node-fusion", 80, frames)
    pages = [{"t": t, **v} for t, n, v in sent if n == "ECU_DIAG" and v["PAGE"] == 4]
    status = [{"t": t, **v} for t, n, v in sent if n == "ECU_STATUS"]
    before = [p for p in pages if 1.5 <= p["t"] < 2.0]
    after = [p for p in pages if p["t"] >= 3.9]
    assert before and after
    assert all(p["SOURCES"] == 0b11 for p in before)  # Lo: radar + V2V
    assert all(p["V2V_AGE_LO"] <= 0.12 for p in before)  # 0.05 s AGE + up to one cycle
    assert all(p["V2V_LOSS"] <= 10 for p in before)
    assert after[-1]["SOURCES"] == 0b01  # radar only
    assert after[-1]["V2V_AGE_LO"] == pytest.approx(5.1)  # none: saturated
    assert after[-1]["V2V_LOSS"] == 100  # no message for the last 2 s
    assert status[-1]["COOP"] == 0 and any(s["COOP"] == 1 for s in status if s["t"] < 2.0)


def test_a_forged_v2v_phantom_on_an_empty_road_costs_no_braking() -> None:
    """Issue 25: 60 valid V2V_LO frames over 6 s claiming a slow car 30 m ahead, where the
    working radar sees nothing, braked the car at -7 m/s^2 from 100 km/h to a standstill. The
    claim is implausible: Lo lost (DEGRADED LO: CC capped at the speed of the moment)."""
    plant, attacker = Contract(), Contract()
    host = HostState(True, 0.0, 27.8, 0.0, 2500.0, 6)
    driver = DriverInputs(True, 0.0, acc_main=True, set_speed_mps=27.8, time_gap_s=1.5)

    def frames(k: int, t: float) -> list[can.Message]:  # 10 s; the phantom 2-8 s at 10 Hz
        out = [plant.encode_host(host), plant.encode_camera(CAM), plant.encode_driver(driver)]
        out += [plant.encode_radar(r, RadarObject(False, True, 0.0)) for r in Role]
        if k % 2 == 0 and 2.0 <= t < 8.0:
            out.append(attacker.encode_v2v(Role.LO, V2VObject(True, 0.05, 14.0, 0.0, 30.0, 9)))
        return out

    sent = drive("test-node-phantom", 200, frames)
    a_des = [v["A_DES"] for t, n, v in sent if n == "ECU_CMD" and t >= 2.0]
    degraded = [int(v["DEGRADED"]) for t, n, v in sent if n == "ECU_STATUS" and 2.5 <= t < 8.0]
    assert a_des and min(a_des) > -1.0  # before: -7 m/s^2
    assert degraded and all(d & 1 for d in degraded)  # Degraded.LO: the claim is not trusted


def _behind_lo(plant: Contract, host: HostState, lo_rel_mps: float, *,
               corrupt_driver: bool) -> list[can.Message]:
    """One cycle's frames 40 m behind a radar-seen Lo (the other roles empty); with
    ``corrupt_driver`` two corrupt DRIVER_INPUTS frames as well: the E2E window trips."""
    out = [plant.encode_host(host), plant.encode_camera(CAM), plant.encode_driver(DRV),
           plant.encode_radar(Role.LO, RadarObject(True, True, 0.0, 40.0, lo_rel_mps,
                                                   object_id=3))]
    out += [plant.encode_radar(r, RadarObject(False, True, 0.0))
            for r in (Role.LD, Role.RO, Role.RD)]
    if corrupt_driver:
        good = plant.encode_driver(DRV)
        out += [can.Message(arbitration_id=good.arbitration_id, is_extended_id=False,
                            data=bytes([good.data[0] ^ 0xFF, *good.data[1:]]))] * 2
    return out


def test_a_disturbance_on_the_driver_inputs_does_not_brake_for_a_leader_the_radar_shows() -> None:
    """Issue 25: in a bus disturbance the minimal-risk reaction extrapolated the leader as
    braking at 7 m/s^2 (~-4 m/s^2 for the whole disturbance, 25 km/h lost in 2 s) although
    clean, valid radar and V2V frames kept showing it cruising. Bad frames on DRIVER_INPUTS
    say nothing about Lo: it is used while its own frames are clean."""
    plant = Contract()
    host = HostState(True, 0.0, 22.0, 0.0, 2000.0, 5)

    def frames(k: int, t: float) -> list[can.Message]:  # 8 s behind a 22 m/s leader at 40 m
        out = _behind_lo(plant, host, 0.0, corrupt_driver=3.0 <= t < 6.0)
        if k % 2 == 0:
            out.append(plant.encode_v2v(Role.LO, V2VObject(True, 0.05, 22.0, 0.0, 40.0, 3)))
        return out

    sent = drive("test-node-disturbance", 160, frames)
    a_des = [v["A_DES"] for t, n, v in sent if n == "ECU_CMD" and 3.0 <= t < 6.5]
    takeover = [int(v["TAKEOVER"]) for t, n, v in sent if n == "ECU_STATUS" and 3.0 <= t < 6.0]
    assert any(takeover)  # the disturbance was seen: the minimal-risk reaction commanded
    assert a_des and min(a_des) > -1.0  # before: about -4 m/s^2 throughout


def test_after_a_disturbance_at_a_crawl_the_ecu_resumes_instead_of_staying_off() -> None:
    """Issue 25 defect 5: the controller restarted after a bus disturbance re-engaged only as
    a driver's activation does, above 30 km/h: below it the ECU stayed OFF for good and, at a
    standstill, OFF released the brakes. Engaged at 22 m/s, slowed to 3 m/s by the time the
    disturbance on DRIVER_INPUTS (3.0-5.0 s) ends: it is engaged (ACC) again."""
    plant = Contract()

    def frames(k: int, t: float) -> list[can.Message]:
        v = 22.0 if t < 2.0 else 3.0
        return _behind_lo(plant, HostState(True, 0.0, v, 0.0, 2000.0, 5), v - 3.0,
                          corrupt_driver=3.0 <= t < 5.0)

    sent = drive("test-node-resume", 160, frames)
    modes = [int(v["MODE"]) for t, n, v in sent if n == "ECU_STATUS"]
    disturbed = [int(v["TAKEOVER"]) for t, n, v in sent if n == "ECU_STATUS" and 3.0 <= t < 5.0]
    after = [int(v["MODE"]) for t, n, v in sent if n == "ECU_STATUS" and t >= 7.0]
    assert Mode.ACC in modes[:40] and any(disturbed)
    assert after and all(m == Mode.ACC for m in after)  # before: OFF from the restart on
