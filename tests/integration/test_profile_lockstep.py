"""tools/profile_lockstep.py: a lock-step run with the ECU as its own process, the plant
profiled from the loop's first step (the tool had gone stale once, unnoticed: a changed
signature of the plant's start-up wait broke it at its first line of work)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


SCENARIO = """name = "cruise-short"
description = "Two seconds of free-road cruise: enough steps to profile, no event."
duration_s = 2.0
step_s = 0.05

[road]
lanes = 2

[host]
lane = 0
speed_kmh = 80.0

[driver]
acc_main = true
set_speed_kmh = 80.0

[[expectations]]
kind = "no_collision"
"""


def test_the_plant_is_profiled_over_its_steps_and_not_over_the_ecus_start(tmp_path: Path) -> None:
    scenario = tmp_path / "cruise-short.toml"
    scenario.write_text(SCENARIO)
    done = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "profile_lockstep.py"), str(scenario),
         "--sort", "cumulative", "--top", "400"],
        cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert re.search(r"cruise-short: 40 steps, loop \d+\.\d+ s", out), out[:400]
    assert "ecu timeouts 0" in out
    plant = out.split("== plant (in-process) ==", 1)[1]
    assert "_await_command" in plant and "sensor_frames" in plant  # the steps are profiled ...
    assert "_wait_for_ecu" not in plant  # ... the wait for the ECU's start-up is not
