"""The scenario battery: every battery scenario, LCACC, passes its checks.

The battery (``tools/battery_table.py``'s ``BATTERY``, the files in hil/scenario/builtin) covers
what ACC and lane-change users test: each time-gap setting, set speed above traffic, city speeds,
grades, noisy sensors, cut-ins and cut-outs, stop and go, lane changes left/right/into an empty
lane, a leader braking and a rear car accelerating mid-manoeuvre, a turn-signal flicker
(docs/battery.md). The runs selected are started together, two at a time, when the first test
asks for one. In-process (`lcacc run --inproc`): the same trace as the ECU and plant processes
on the embedded bus (test_inproc.py pins that against the golden two-process traces), without
~1 s of process start-up per node and run (the whole battery 123 s -> 55 s in CI). The
two-process path has its own tests (test_run_embedded.py, test_golden_traces.py).
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from hil.scenario.schema import builtin_names, load_scenario

_TOOL = Path(__file__).resolve().parents[2] / "tools" / "battery_table.py"
_spec = importlib.util.spec_from_file_location("battery_table", _TOOL)
assert _spec is not None and _spec.loader is not None
battery_table = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(battery_table)
BATTERY: tuple[str, ...] = battery_table.BATTERY

JOBS = 2
MAX_SIMULATED_S = 60.0  # CI budget: the whole battery in ~2 min on 2 cores


def _run(name: str, out: Path) -> dict:
    proc = subprocess.run([sys.executable, "-m", "hil", "run", name, "--inproc", "--quiet",
                           "--out", str(out)], capture_output=True, text=True, timeout=300,
                          check=False)
    summary = out / "summary.json"
    if not summary.exists():
        return {"passed": False, "checks": [], "error": f"exit {proc.returncode}: "
                f"{proc.stderr.strip()[-500:]}"}
    return json.loads(summary.read_text())


@pytest.fixture(scope="module")
def battery_runs(request, tmp_path_factory) -> dict[str, dict]:
    """The selected battery scenarios' summaries, run ``JOBS`` at a time."""
    selected = [item.callspec.params["name"] for item in request.session.items
                if item.module is request.module and hasattr(item, "callspec")
                and "name" in item.callspec.params]
    root = tmp_path_factory.mktemp("battery")
    names = list(dict.fromkeys(selected)) or list(BATTERY)
    with ThreadPoolExecutor(max_workers=JOBS) as pool:
        return dict(zip(names, pool.map(lambda n: _run(n, root / n), names), strict=True))


def test_battery_files_are_builtins_within_the_ci_budget() -> None:
    assert len(BATTERY) == len(set(BATTERY)) >= 12
    assert set(BATTERY) <= set(builtin_names())
    for name in BATTERY:
        sc = load_scenario(name)
        assert sc.description.strip(), name
        assert sc.duration_s <= MAX_SIMULATED_S, (name, sc.duration_s)
        assert any(e.kind == "no_collision" for e in sc.expectations), name


@pytest.mark.parametrize("name", BATTERY)
def test_battery_scenario_passes_with_lcacc(battery_runs, name: str) -> None:
    s = battery_runs[name]
    assert not s.get("error"), s.get("error")
    assert s["completed"], f"{name}: run did not complete"
    failed = [f"{c['name']}: value {c['value']} (limit {c['limit']})"
              for c in s["checks"] if not c["passed"]]
    assert not failed and s["passed"], f"{name} failed: " + "; ".join(failed)
