"""The launcher's supervision of a run's nodes (hil.rig.launcher._supervise), on stand-in nodes:
when the scenario is over the ECU is stopped alongside the plant's exit, and a node that dies
before that is the run's error."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

from hil.rig.launcher import RunConfig, _supervise
from hil.scenario.schema import load_scenario
from lcacc_ecu.process import StopFlag


class StandInNode:
    """What _supervise uses of a node: its name, exit code, terminate() and log tail."""

    def __init__(self, name: str, returncode: int | None = None) -> None:
        self.name, self.returncode = name, returncode
        self.terminated = False
        self.on_terminate = lambda: None

    def terminate(self) -> None:
        self.terminated = True
        self.returncode = 0  # a clean exit on SIGTERM
        self.on_terminate()

    def tail(self, lines: int = 10) -> str:
        return f"last words of the {self.name}"


def _cfg() -> RunConfig:
    return RunConfig(load_scenario("s1"), "s1", progress=False)


def test_the_ecu_is_stopped_once_the_plant_reports_the_scenario_over(tmp_path: Path) -> None:
    result = tmp_path / "plant.json"
    result.write_text(json.dumps({"completed": True}))
    ecu, plant = StandInNode("ecu"), StandInNode("plant")
    ecu.on_terminate = lambda: setattr(plant, "returncode", 0)  # the plant then exits too
    error = _supervise(_cfg(), ecu, plant, SimpleNamespace(sim_time_s=35.0), StopFlag(),
                       result)
    assert error is None and ecu.terminated  # its exit after the stop is not a failure


def test_a_node_that_dies_before_the_end_is_the_runs_error(tmp_path: Path) -> None:
    result = tmp_path / "plant.json"
    result.write_text(json.dumps({"completed": False}))
    ecu, plant = StandInNode("ecu", returncode=3), StandInNode("plant")
    error = _supervise(_cfg(), ecu, plant, SimpleNamespace(sim_time_s=10.0), StopFlag(),
                       result)
    assert error is not None and error.startswith("ecu died (exit status 3)")
    assert "last words of the ecu" in error and not ecu.terminated
