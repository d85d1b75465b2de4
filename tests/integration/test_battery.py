"""The scenario battery: every battery scenario, LCACC, passes its checks.

The battery (``tools/battery_table.py``'s ``BATTERY``, the files in hil/scenario/builtin) covers
what ACC and lane-change users test: each time-gap setting, set speed above traffic, city speeds,
grades, noisy sensors, cut-ins and cut-outs, stop and go, lane changes left/right/into an empty
lane, a leader braking and a rear car accelerating mid-manoeuvre, a turn-signal flicker
(docs/battery.md). The runs selected are started together, two at a time, when the first test
asks for one. In-process (`lcacc run --inproc`): the same trace as the ECU and plant processes
on the embedded bus (test_inproc.py pins that against the golden two-process traces), without
~1 s of process start-up per node and run; two worker processes run them all, so the imports
are paid twice, not once per scenario. The two-process path has its own tests
(test_run_embedded.py, test_golden_traces.py).
"""

from __future__ import annotations

import importlib.util
import multiprocessing
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

import pytest

from hil.judge.verdict import check_line
from hil.rig.inproc import run_summary
from hil.scenario.schema import builtin_names, load_scenario

_TOOL = Path(__file__).resolve().parents[2] / "tools" / "battery_table.py"
_spec = importlib.util.spec_from_file_location("battery_table", _TOOL)
assert _spec is not None and _spec.loader is not None
battery_table = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(battery_table)
BATTERY: tuple[str, ...] = battery_table.BATTERY

JOBS = 2
MAX_SIMULATED_S = 60.0  # CI budget: the whole battery in ~2 min on 2 cores


def _summary(future: Future) -> dict:
    try:
        return future.result()
    except Exception as exc:  # the run could not even start: its reason in place of a summary
        return {"passed": False, "completed": False, "checks": [], "error": repr(exc)}


@pytest.fixture(scope="module")
def battery_runs(request, tmp_path_factory) -> dict[str, dict]:
    """The selected battery scenarios' summaries, run ``JOBS`` at a time in worker processes
    that import the rig once (forkserver: no fork of this process's threads)."""
    selected = [item.callspec.params["name"] for item in request.session.items
                if item.module is request.module and hasattr(item, "callspec")
                and "name" in item.callspec.params]
    root = tmp_path_factory.mktemp("battery")
    names = list(dict.fromkeys(selected)) or list(BATTERY)
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["hil.rig.inproc"])
    with ProcessPoolExecutor(max_workers=JOBS, mp_context=ctx) as pool:
        futures = [pool.submit(run_summary, n, str(root / n)) for n in names]
        return {n: _summary(f) for n, f in zip(names, futures, strict=True)}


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
    failed = [check_line(c) for c in s["checks"] if not c["passed"]]
    assert not failed and s["passed"], f"{name} failed: " + "; ".join(failed)
