"""Scenario loader: built-ins load; every validation error names file, field and problem."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest

from hil.plant.radar import RadarSpec
from hil.plant.traffic import BrakeEvent, LaneChangeEvent, SpeedEvent
from hil.plant.v2v import V2VSpec
from hil.scenario.schema import (
    ScenarioError,
    builtin_names,
    load_scenario,
    scenario_from_dict,
    with_rear_traffic,
)

BASE: dict[str, Any] = {
    "name": "t",
    "duration_s": 20.0,
    "host": {"speed_kmh": 90.0},
    "vehicles": [
        {"name": "lo", "lane": 0, "gap_m": 40.0, "speed_kmh": 80.0,
         "events": [{"kind": "brake", "at_s": 5.0, "decel_mps2": 3.0, "duration_s": 2.0}]},
        {"name": "rd", "lane": 1, "gap_m": -20.0, "speed_kmh": 95.0},
    ],
    "driver": {"lane_change": {"trigger": "time", "at_s": 3.0}},
    "expectations": [{"kind": "no_collision"}],
}


def with_(path: str, value: Any) -> dict[str, Any]:
    """BASE with one dotted/indexed path set (value None deletes the key)."""
    data = copy.deepcopy(BASE)
    node: Any = data
    parts = path.replace("]", "").replace("[", ".").split(".")
    for p in parts[:-1]:
        node = node[int(p)] if p.isdigit() else node.setdefault(p, {})
    last: Any = int(parts[-1]) if parts[-1].isdigit() else parts[-1]
    if value is None:
        del node[last]
    else:
        node[last] = value
    return data


def error(data: dict[str, Any]) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data, "x.toml")
    return info.value


def test_builtins_load_with_their_expectations() -> None:
    names = builtin_names()
    assert {"s1", "s2", "cruise", "unsafe_lane_change", "aborted_lane_change",
            "lead_emergency_brake", "cut_in"} <= set(names)
    for n in names:
        sc = load_scenario(n)
        assert sc.name == n and sc.expectations and sc.step_s == 0.05


def test_s1_and_s2_are_the_papers_section_9() -> None:
    s1 = {v.name: v for v in load_scenario("s1").vehicles}
    assert s1["lo"].x_m == pytest.approx(4.5 + 40.0)  # centre: half lengths + 40 m gap
    assert s1["ld"].x_m - s1["lo"].x_m == pytest.approx(4.5 + 30.0)  # 30 m ahead of Lo
    assert s1["ro"].x_m == s1["rd"].x_m == pytest.approx(-(4.5 + 30.0))
    assert s1["lo"].events == (SpeedEvent(5.0, 70 / 3.6, 1.0),)
    assert all(s1[n].events[0].speed_mps == pytest.approx(75 / 3.6) for n in ("ld", "ro", "rd"))
    s2 = load_scenario("s2")
    v2 = {v.name: v for v in s2.vehicles}
    assert s2.host_speed_mps == pytest.approx(25.0)
    assert v2["lo"].events == (BrakeEvent(70.0, 1.5, 10.0),)
    assert v2["ld"].x_m == pytest.approx(4.5 + 1.0)
    assert v2["ld"].speed_mps == pytest.approx(80 / 3.6)
    at_60 = [next(e for e in v2[n].events if e.at_s == 60.0) for n in ("ld", "ro", "rd")]
    assert [e.speed_mps * 3.6 for e in at_60] == pytest.approx([85.0, 70.0, 75.0])
    # read: the rear vehicles (90 km/h as written) slow with H to the traffic's 80 km/h first
    assert all(v2[n].speed_mps == pytest.approx(25.0) for n in ("ro", "rd"))
    assert all(v2[n].events[0] == SpeedEvent(0.0, 80 / 3.6, 1.0) for n in ("ro", "rd"))


def test_minimal_scenario_gets_the_documented_defaults() -> None:
    sc = scenario_from_dict(BASE, "x.toml")
    assert (sc.lanes, sc.lane_width_m, sc.step_s, sc.seed, sc.host_lane) == (2, 3.5, 0.05, 0, 0)
    assert sc.driver.set_speed_mps == pytest.approx(25.0)  # defaults to the host's speed
    assert sc.sensors.default_side == "left" and sc.plant["mass_factor"] == 1.0
    assert sc.vehicles[1].x_m == pytest.approx(-(4.5 + 20.0))
    assert sc.sensors.radar == RadarSpec() and sc.sensors.v2v == V2VSpec()
    assert sc.sensors.v2v.rate_hz == 10.0 and sc.sensors.v2v.loss == 0.0
    assert all(v.v2v for v in sc.vehicles)


def test_both_sources_and_unequipped_vehicles_are_read() -> None:
    data = with_("sensors", {"radar": {"front_fov_deg": 12.0, "gap_noise_m": 0.3},
                             "v2v": {"loss": 0.3, "burst_length": 4.0, "latency_s": 0.2}})
    data["vehicles"][0]["v2v"] = False
    sc = scenario_from_dict(data, "x.toml")
    assert sc.sensors.radar.front_fov_deg == 12.0 and sc.sensors.radar.gap_noise_m == 0.3
    v = sc.sensors.v2v
    assert (v.loss, v.burst_length, v.latency_s, v.rate_hz) == (0.3, 4.0, 0.2, 10.0)
    assert not sc.vehicles[0].v2v and sc.vehicles[1].v2v


@pytest.mark.parametrize(("path", "value", "field", "problem"), [
    ("colour", "red", "colour", "unknown key"),
    ("host.speed_mph", 50, "host.speed_mph", "unknown key"),
    ("vehicles[0].events[0].decel", 3.0, "vehicles[0].events[0].decel", "unknown key"),
    ("name", None, "name", "is required"),
    ("host", None, "host", "is required"),
    ("vehicles[1].gap_m", None, "vehicles[1].gap_m", "is required"),
    ("vehicles[0].events[0].duration_s", None, "vehicles[0].events[0].duration_s", "required"),
    ("duration_s", "long", "duration_s", "must be a number"),
    ("seed", 1.5, "seed", "must be an integer"),
    ("driver.acc_main", 1, "driver.acc_main", "must be true or false"),
    ("vehicles[0].name", 3, "vehicles[0].name", "must be a string"),
    ("road", 2, "road", "must be a table"),
    ("vehicles", {"a": 1}, "vehicles", "array of tables"),
    ("duration_s", -1.0, "duration_s", "must be > 0"),
    ("road.lanes", 0, "road.lanes", "must be >= 1"),
    ("host.lane", 2, "host.lane", "must be < 2"),
    ("vehicles[0].events[0].at_s", 25.0, "vehicles[0].events[0].at_s", "must be <= 20"),
    ("sensors.radar.dropout", 1.0, "sensors.radar.dropout", "must be < 1"),
    ("sensors.radar.front_fov_deg", 200.0, "sensors.radar.front_fov_deg", "must be <= 180"),
    ("sensors.v2v.loss", 1.0, "sensors.v2v.loss", "must be < 1"),
    ("sensors.v2v.burst_length", 0.5, "sensors.v2v.burst_length", "must be >= 1"),
    ("sensors.v2v.rate_hz", 0.0, "sensors.v2v.rate_hz", "must be >= 1"),
    ("sensors.v2v.latency_s", -0.1, "sensors.v2v.latency_s", "must be >= 0"),
    ("sensors.v2v.gnss_error_m", "1m", "sensors.v2v.gnss_error_m", "must be a number"),
    ("sensors.v2v.range", 100.0, "sensors.v2v.range", "unknown key"),
    ("vehicles[0].v2v", "no", "vehicles[0].v2v", "must be true or false"),
    ("plant.mass_factor", 0.0, "plant.mass_factor", "must be > 0"),
    ("vehicles[0].gap_m", 0.0, "vehicles[0].gap_m", "not 0"),
    ("vehicles[1].gap_m", 1.0e400, "vehicles[1].gap_m", "finite"),
    ("vehicles[0].events[0].kind", "teleport", "vehicles[0].events[0].kind", "must be one of"),
    ("driver.events", [{"kind": "horn", "at_s": 1.0, "value": 1.0}], "driver.events[0].kind",
     "must be one of"),
    ("expectations[0].kind", "be_nice", "expectations[0].kind", "must be one of"),
    ("expectations", [{"kind": "min_gap_m", "role": "lx", "ge_m": 2.0}],
     "expectations[0].role", "must be one of lo, ld, ro, rd"),
    ("expectations", [{"kind": "mode_sequence", "modes": ["ACC", "TURBO"]}],
     "expectations[0].modes[1]", "must be one of"),
    ("expectations", [{"kind": "min_speed_kmh"}], "expectations[0].ge", "give ge, le"),
    ("expectations", [{"kind": "no_collision", "from_s": 5.0, "to_s": 2.0}],
     "expectations[0].to_s", "must be > from_s"),
    ("driver.lane_change", {"trigger": "vehicle_decelerating", "vehicle": "ghost"},
     "driver.lane_change.vehicle", "unknown vehicle 'ghost'"),
    ("driver.lane_change.obedience", "pray", "driver.lane_change.obedience", "must be one of"),
    ("sensors.default_side", "up", "sensors.default_side", "must be one of left, right"),
    ("vehicles[1].name", "lo", "vehicles[1].name", "unique"),
    ("vehicles[1].lane", 5, "vehicles[1].lane", "must be < 2"),
    # driver settings are held to the ranges DRIVER_INPUTS carries (the DBC), never clipped
    ("driver.style", 5.0, "driver.style",
     "must be within 0.1..2.5 (got 5): the range DRIVER_INPUTS.STYLE carries on the bus"),
    ("driver.time_gap_s", 0.3, "driver.time_gap_s", "must be within 0.5..5 s"),
    ("driver.set_speed_kmh", 260.0, "driver.set_speed_kmh", "must be within 0..250.02 km/h"),
    ("driver.events", [{"kind": "style", "at_s": 1.0, "value": 3.0}], "driver.events[0].value",
     "DRIVER_INPUTS.STYLE"),
    ("driver.events", [{"kind": "time_gap", "at_s": 1.0, "value": 6.0}],
     "driver.events[0].value", "DRIVER_INPUTS.DRIVER_INPUTS_TIME_GAP"),
])
def test_every_validation_error_names_file_field_and_problem(path, value, field, problem):
    err = error(with_(path, value))
    assert err.file == "x.toml" and err.field == field and problem in err.problem
    assert str(err).startswith(f"x.toml: {field}: ")


def test_vehicles_may_not_start_overlapping() -> None:
    data = with_("vehicles[1]", {"name": "side", "lane": 0, "gap_m": 0.5, "speed_kmh": 90.0})
    data["vehicles"][0]["gap_m"] = 2.0  # lo 2 m ahead and side 0.5 m ahead: bodies overlap
    err = error(data)
    assert err.field == "vehicles[1].gap_m" and "overlapping 'lo'" in err.problem


def test_vehicle_lane_change_target_must_exist() -> None:
    data = with_("vehicles[1].events", [{"kind": "lane_change", "at_s": 1.0, "to_lane": 3,
                                         "duration_s": 3.0}])
    assert error(data).field == "vehicles[1].events[0].to_lane"
    ok = with_("vehicles[1].events", [{"kind": "lane_change", "at_s": 1.0, "to_lane": 0,
                                       "duration_s": 3.0}])
    assert scenario_from_dict(ok).vehicles[1].events == (LaneChangeEvent(1.0, 0, 3.0),)


def test_bad_toml_and_missing_files_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 's'\nduration_s = = 3\n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="no such built-in scenario or file"):
        load_scenario(tmp_path / "nope.toml")
    good = tmp_path / "good.toml"
    good.write_text('name = "g"\nduration_s = 5.0\n[host]\nspeed_kmh = 50.0\n'
                    '[sensors]\nrange = 100.0\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(good)
    assert str(info.value).startswith(f"{good}: sensors.range: unknown key")


def test_rear_traffic_reactive_by_default_scripted_for_the_papers_comparison() -> None:
    sc = scenario_from_dict(BASE, "x.toml")
    assert sc.compare_rear_traffic == "reactive"
    assert all(v.reacts_to_host for v in sc.vehicles)
    scripted = with_rear_traffic(sc, "scripted")
    assert {v.name: (v.reacts_to_host, v.scripted) for v in scripted.vehicles} == \
        {"lo": (True, False), "rd": (False, True)}
    assert load_scenario("s2").compare_rear_traffic == "scripted"
    assert all(v.reacts_to_host for v in load_scenario("s2").vehicles)  # `lcacc run`: reactive
    one = scenario_from_dict(with_("vehicles[1].reacts_to_host", False), "x.toml")
    assert not one.vehicles[1].reacts_to_host
    assert "rear_traffic" in str(error(with_("compare.rear_traffic", "frozen")))
    with pytest.raises(ValueError, match="rear traffic"):
        with_rear_traffic(sc, "frozen")


def test_the_paper_setup_table_is_generated_from_the_builtin_files() -> None:
    """docs/scenarios.md's S1/S2 table (the paper's words beside our values) comes from the
    built-in files: a value changed in s2.toml makes the docs stale."""
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    tool = [sys.executable, str(repo / "tools" / "paper_setup_table.py")]
    check = subprocess.run([*tool, "--check", str(repo / "docs" / "scenarios.md")],
                           capture_output=True, text=True)
    assert check.returncode == 0, check.stderr
    printed = subprocess.run(tool, capture_output=True, text=True, check=True).stdout
    assert "| Ld | \"Ld 1 m in front of H\" | Ld lane 1, gap 1 m at 80 km/h |" in printed
    assert "(80 -> 26 km/h), then holds" in printed
