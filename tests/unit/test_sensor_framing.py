"""The plant's sensor readings survive framing through the codec into the ECU's Inputs."""

from __future__ import annotations

import can
import pytest

from hil.plant.simulation import ActuatorCommand
from hil.rig.plant_node import PlantNode
from hil.scenario.schema import load_scenario
from lcacc_ecu.can.contract import ECU_CONSUMED, inputs_from, message_id
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Role, Source, V2VObject

# DBC resolutions (half a step is the worst rounding)
GAP, SPEED, ACCEL = 0.02, 0.01, 0.01


@pytest.fixture()
def node():
    bus = can.Bus(interface="virtual", channel="test-sensor-framing")
    yield PlantNode(bus, load_scenario("s1"), Params().modes.lane_done_offset_m)
    bus.shutdown()


def test_readings_round_trip_into_inputs_every_step(node):
    sup = Supervisor(ECU_CONSUMED)
    sim = node.sim
    last_v2v: dict[Role, V2VObject] = {}
    t_rx: dict[Role, float] = {}
    for step in range(200):  # 10 s: Lo slows, the driver signals, the host steers
        readings = sim.readings()
        t_rx.update({r: sim.t_s for r in Role if readings.v2v[r] is not None})
        for frame in node.sensor_frames(readings, step):
            assert sup.feed(frame, sim.t_s), frame
        inputs = inputs_from(sup, sim.t_s)
        assert inputs.host.valid and inputs.camera.valid and inputs.driver.valid
        assert inputs.host.speed_mps == pytest.approx(readings.host.speed_mps, abs=SPEED / 2)
        assert inputs.camera.lane_index == readings.camera.lane_index
        assert inputs.driver.turn_signal == readings.driver.turn_signal
        for role in Role:
            radar, got = readings.radar[role], inputs.track(role)
            last_v2v.update({role: readings.v2v[role]} if readings.v2v[role] else {})
            assert radar is not None  # s1 has no dropouts
            assert got.present == radar.present and got.valid
            if not radar.present:
                continue
            assert got.gap_m == pytest.approx(radar.gap_m, abs=GAP / 2 + 1e-9)
            assert got.lane == radar.lane and got.object_id == radar.object_id
            w = last_v2v.get(role)
            if step >= 2 and w is not None and w.object_id == radar.object_id:
                # V2V at 10 Hz: the last message, extrapolated by its age (AGE + time on bus)
                age = got.v2v_age_s
                assert got.source == Source.RADAR | Source.V2V
                assert age == pytest.approx(w.age_s + (sim.t_s - t_rx[role]), abs=0.026)
                assert got.accel_mps2 == pytest.approx(w.accel_mps2, abs=ACCEL / 2 + 1e-9)
                assert got.speed_mps == pytest.approx(w.speed_mps + w.accel_mps2 * age,
                                                      abs=SPEED / 2 + 0.03)
        sim.advance(ActuatorCommand(throttle_deg=20.0, valid=True))


def test_a_dropped_radar_frame_is_not_sent_and_times_out(node):
    sup = Supervisor(ECU_CONSUMED)
    sim = node.sim
    for step in range(6):
        readings = sim.readings()
        if step >= 2:  # from step 2 on, Lo's radar frames are lost
            readings.radar[Role.LO] = None
        frames = node.sensor_frames(readings, step)
        ids = {f.arbitration_id for f in frames}
        if step >= 2:
            assert message_id("OBJ_LO") not in ids
        for frame in frames:
            sup.feed(frame, sim.t_s)
        sim.advance(ActuatorCommand(valid=True))
    # last good Lo frame at 0.05 s; 2.5 cycles later (0.175 s) it is stale: invalid, although
    # V2V still arrives (a failed radar is a fault, not bridged by V2V)
    assert not inputs_from(sup, 0.25).lo.valid
    assert inputs_from(sup, 0.25).ld.valid
