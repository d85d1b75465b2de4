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
from lcacc_ecu.core.types import Role

# DBC resolutions (half a step is the worst rounding)
GAP, SPEED, ACCEL = 0.02, 0.01, 0.01


@pytest.fixture()
def node():
    bus = can.Bus(interface="virtual", channel="test-sensor-framing")
    yield PlantNode(bus, load_scenario("s1"), Params())
    bus.shutdown()


def test_readings_round_trip_into_inputs_every_step(node):
    sup = Supervisor(ECU_CONSUMED)
    sim = node.sim
    for step in range(200):  # 10 s: Lo slows, the driver signals, the host steers
        readings = sim.readings()
        for frame in node.sensor_frames(readings, step):
            assert sup.feed(frame, sim.t_s), frame
        inputs = inputs_from(sup, sim.t_s)
        assert inputs.host.valid and inputs.camera.valid and inputs.driver.valid
        assert inputs.host.speed_mps == pytest.approx(readings.host.speed_mps, abs=SPEED / 2)
        assert inputs.camera.lane_index == readings.camera.lane_index
        assert inputs.driver.turn_signal == readings.driver.turn_signal
        for role in Role:
            sent = readings.tracks[role]
            got = inputs.track(role)
            assert sent is not None  # s1 has no dropouts
            assert got.present == sent.present and got.valid
            if sent.present:
                assert got.gap_m == pytest.approx(sent.gap_m, abs=GAP / 2 + 1e-9)
                assert got.speed_mps == pytest.approx(sent.speed_mps, abs=SPEED / 2 + 1e-9)
                assert got.accel_mps2 == pytest.approx(sent.accel_mps2, abs=ACCEL / 2 + 1e-9)
                assert got.lane == sent.lane and got.object_id == sent.object_id
        sim.advance(ActuatorCommand(throttle_deg=20.0, valid=True))


def test_a_dropped_track_is_not_sent_and_times_out(node):
    sup = Supervisor(ECU_CONSUMED)
    sim = node.sim
    for step in range(6):
        readings = sim.readings()
        if step >= 2:  # from step 2 on, Lo's frames are lost
            readings.tracks[Role.LO] = None
        frames = node.sensor_frames(readings, step)
        ids = {f.arbitration_id for f in frames}
        if step >= 2:
            assert message_id("OBJ_LO") not in ids and message_id("V2V_LO") not in ids
        for frame in frames:
            sup.feed(frame, sim.t_s)
        sim.advance(ActuatorCommand(valid=True))
    # last good Lo frame at 0.05 s; 2.5 cycles later (0.175 s) it is stale
    assert not inputs_from(sup, 0.25).lo.valid
    assert inputs_from(sup, 0.25).ld.valid
