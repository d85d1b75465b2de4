"""The composed plant: runs s1 closed-loop with a trivial in-test ECU; relabels roles; is
deterministic; watchdog, pedals, injection, collision."""

from __future__ import annotations

import dataclasses
import math

import pytest

from hil.plant.simulation import ActuatorCommand, SensorReadings, Simulation
from hil.scenario.schema import load_scenario
from hil.trace import TRUTH_COLUMNS
from lcacc_ecu.can.contract import InjectCommand
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Role, TurnSignal

OFFSET = Params().modes.lane_done_offset_m  # the ECU's default lane-change completion offset


def p_ecu(r: SensorReadings) -> ActuatorCommand:
    """A P controller on speed (set speed, capped by a crude follow of Lo)."""
    v = r.host.speed_mps
    target = r.driver.set_speed_mps
    lo = r.radar[Role.LO]
    if lo is not None and lo.present:
        target = min(target, v + lo.rel_speed_mps + 0.2 * (lo.gap_m - (1.5 * v + 5.0)))
    e = target - v
    return ActuatorCommand(throttle_deg=max(0.0, 10.0 + 8.0 * e),
                           brake_pressure_pa=max(0.0, -e) * 1.5e6, valid=True)


def run(sim: Simulation) -> list[dict]:
    rows = []
    while not sim.done:
        rows.append(sim.truth())
        sim.advance(p_ecu(sim.readings()))
    return rows


@pytest.fixture(scope="module")
def s1_rows() -> list[dict]:
    return run(Simulation(load_scenario("s1"), OFFSET))


def test_s1_runs_to_the_end_and_changes_lane(s1_rows: list[dict]) -> None:
    assert len(s1_rows) == 700 and s1_rows[-1]["t_s"] == pytest.approx(34.95)
    assert set(TRUTH_COLUMNS) <= set(s1_rows[0])
    assert not any(r["collision"] for r in s1_rows)
    assert s1_rows[0]["lane_index"] == 0 and s1_rows[-1]["lane_index"] == 1
    phases = [r["lc_phase"] for r in s1_rows]
    for a, b in (("none", "intent"), ("intent", "steering"), ("steering", "crossed"),
                 ("crossed", "done")):
        assert phases.index(b) > phases.index(a)
    # Lo starts slowing in the step from 5.0 s; the driver sees it at 5.05 s and signals a
    # reaction time (1 s) later, then steers after his 1 s steering delay
    assert s1_rows[phases.index("intent")]["t_s"] == pytest.approx(6.05)
    assert s1_rows[phases.index("steering")]["t_s"] == pytest.approx(7.05)
    assert s1_rows[-1]["turn_signal"] == TurnSignal.OFF


def test_s1_roles_relabel_at_completion(s1_rows: list[dict]) -> None:
    i = next(k for k, r in enumerate(s1_rows) if r["lc_phase"] == "done")
    before, after = s1_rows[i - 1], s1_rows[i]
    # Ld becomes the new Lo and Rd the new Ro: same vehicles, same gaps across the switch
    assert after["gap_lo_m"] == pytest.approx(before["gap_ld_m"], abs=0.2)
    assert after["v_lo_mps"] == pytest.approx(before["v_ld_mps"], abs=0.05)
    assert after["gap_ro_m"] == pytest.approx(before["gap_rd_m"], abs=0.2)
    # right lane is now the destination (no lane further left): old Lo/Ro there
    assert after["gap_ld_m"] == pytest.approx(before["gap_lo_m"], abs=0.2)
    assert after["origin_lane"] == 1 and after["dest_lane"] == 0


def test_same_scenario_and_commands_give_identical_truth_rows() -> None:
    sc = dataclasses.replace(load_scenario("s1"), duration_s=12.0)
    radar = dataclasses.replace(sc.sensors.radar, gap_noise_m=0.3, dropout=0.1)
    v2v = dataclasses.replace(sc.sensors.v2v, loss=0.3, burst_length=3.0, gnss_error_m=1.0)
    sc = dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, radar=radar, v2v=v2v))
    a, b = run(Simulation(sc, OFFSET)), run(Simulation(sc, OFFSET))
    assert len(a) == len(b) == 240
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            same = (ra[k] == rb[k] or (isinstance(ra[k], float) and math.isnan(ra[k])
                                       and math.isnan(rb[k])))
            assert same, k


def test_no_valid_command_means_no_throttle_and_no_brake() -> None:
    sim = Simulation(load_scenario("cruise"), OFFSET)
    sim.advance(ActuatorCommand(throttle_deg=50.0, brake_pressure_pa=1e6, valid=False))
    row = sim.truth()
    assert row["throttle_applied_deg"] == 0.0 and row["brake_applied_pa"] == 0.0
    assert row["v_host_mps"] < 80 / 3.6  # coasting


def test_brake_pedal_overrides_the_ecu_and_inject_is_applied() -> None:
    sim = Simulation(load_scenario("cruise"), OFFSET)
    sim.inject(InjectCommand.PEDAL_BRAKE, 0.5)
    sim.advance(ActuatorCommand(throttle_deg=30.0, valid=True))
    row = sim.truth()
    assert row["throttle_applied_deg"] == 0.0 and row["brake_applied_pa"] == 5.0e6
    assert sim.readings().driver.brake_pedal
    sim.inject(InjectCommand.SET_SPEED, 110 / 3.6)
    with pytest.raises(ValueError, match="turn_signal"):
        sim.inject(InjectCommand.TURN_SIGNAL, 3.0)  # no such signal: nothing changes
    sim.advance(ActuatorCommand(valid=True))
    assert sim.readings().driver.set_speed_mps == pytest.approx(110 / 3.6)


def test_driving_into_lo_is_a_collision_and_ends_the_run() -> None:
    sim = Simulation(load_scenario("lead_emergency_brake"), OFFSET)
    while not sim.done:
        sim.advance(ActuatorCommand(throttle_deg=40.0, valid=True))  # never brakes
    assert sim.collision and sim.t_s < 30.0 and sim.truth()["collision"] == 1.0


def test_readings_are_core_types_and_absent_roles_are_reported_absent() -> None:
    sim = Simulation(load_scenario("lead_emergency_brake"), OFFSET)
    r = sim.readings()
    assert r.radar[Role.LO].present and r.radar[Role.LO].gap_m == pytest.approx(37.5)
    assert not r.radar[Role.LD].present and not r.radar[Role.RO].present
    assert r.v2v[Role.LD] is None and r.v2v[Role.RO] is None  # nobody there to send
    assert r.camera.lane_index == 0 and r.camera.lane_width_m == 3.5
    assert math.isnan(sim.truth()["gap_ld_m"])


def test_the_runs_params_reach_the_driver() -> None:
    params = Params()
    params = params.replace(modes=dataclasses.replace(params.modes, lane_done_offset_m=0.5))
    assert Simulation(load_scenario("s1"), params.modes.lane_done_offset_m).driver.done_offset_m \
        == 0.5
