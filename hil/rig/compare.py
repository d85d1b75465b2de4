"""`lcacc compare`: run a scenario with LCACC and with conventional ACC, then judge the claims.

Orchestration only: two :func:`hil.launcher.run` calls one after the other (each owns its
bus; on a shared real bus they must not overlap) into ``DIR/lcacc`` and ``DIR/acc``, then
:mod:`hil.analysis.metrics` -> :mod:`hil.analysis.claims` -> ``DIR/comparison.json``, PNG figures
(:mod:`hil.analysis.figures`) and ``DIR/report.md`` (:mod:`hil.analysis.report`).
:func:`compare_runs` does the second half alone on stored run folders.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.analysis.claims import context, evaluate_claims
from hil.analysis.figures import write_figures
from hil.analysis.metrics import RunAnalysis, analyse_run
from hil.analysis.report import render_report
from hil.analysis.summary import clean_json
from hil.rig.launcher import RunConfig, run
from hil.rig.run_params import run_params
from hil.scenario.schema import Scenario, with_rear_traffic
from hil.trace import read_trace
from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.core.params import Params

CONTROLLERS = ("lcacc", "acc")


@dataclass(frozen=True)
class CompareConfig:
    """What `lcacc compare` was asked for; bus/clock/params/solver apply to both runs."""

    scenario: Scenario
    scenario_ref: str
    out_dir: Path
    bus: BusOptions = field(default_factory=lambda: BusOptions(None, None, None))
    clock: str = "lockstep"
    params_file: str | None = None
    solver: str | None = None
    progress: bool = True
    command: str = ""  # the command line, for the report
    rear_traffic: str = "reactive"  # vehicles behind H (hil.scenario.schema.REAR_TRAFFIC)
    profile: str = "product"  # the ECU's calibration in both runs (--profile)


@dataclass
class CompareResult:
    comparison: dict[str, Any]
    exit_code: int  # 0 both runs completed, 1 a run failed
    errors: dict[str, str | None]


def _t(x: float | None) -> float | None:
    return None if x is None else round(x, 3)


def _window_facts(a: RunAnalysis) -> dict[str, Any]:
    return {"window_s": [round(a.window[0], 3), round(a.window[1], 3)],
            "trigger_s": round(a.t_trigger_s, 3), "lane_change_start_s": _t(a.t_lc_s),
            "line_crossed_s": _t(a.t_cross_s), "lane_change_done_s": _t(a.t_done_s)}


def compare_runs(scenario: Scenario, run_dirs: dict[str, Path], out_dir: Path,
                 params: Params | None = None, commands: Sequence[str] = (),
                 rear_traffic: str | None = None) -> dict[str, Any]:
    """Claims, figures, comparison.json and report.md from two finished run folders.

    ``run_dirs`` maps "lcacc" and "acc" to folders with ``trace.csv`` and ``summary.json``.
    Claims need both traces; with one missing the claim list is empty.
    """
    params = params if params is not None else run_params(None)
    summaries: dict[str, Any] = {}
    analyses: dict[str, RunAnalysis] = {}
    for name in CONTROLLERS:
        d = run_dirs[name]
        summary_path, trace_path = d / "summary.json", d / "trace.csv"
        summaries[name] = json.loads(summary_path.read_text()) if summary_path.exists() else {}
        rows = read_trace(trace_path) if trace_path.exists() else []
        if rows:
            analyses[name] = analyse_run(rows, scenario, params)
    complete = len(analyses) == len(CONTROLLERS)
    claims = evaluate_claims(scenario.name, analyses["lcacc"], analyses["acc"]) if complete \
        else []
    comparison: dict[str, Any] = {
        "scenario": scenario.name,
        "profile": params.profile,  # the ECU's calibration in both runs
        "rear_traffic": rear_traffic,  # None: not recorded (re-rendered from stored runs)
        "claims": claims,
        "runs": summaries,
        # each run's report.html, relative to the comparison's folder (a run without: none)
        "reports": {name: os.path.relpath(run_dirs[name] / "report.html", out_dir)
                    for name in CONTROLLERS if (run_dirs[name] / "report.html").exists()},
        "analysis": {name: _window_facts(a) for name, a in analyses.items()},
    }
    if complete:
        comparison["analysis"]["commands_differ_from_s"] = _t(
            context(analyses["lcacc"], analyses["acc"]).t_diverge_s)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "comparison.json").write_text(
        json.dumps(clean_json(comparison), indent=2, allow_nan=False))
    figures = write_figures(scenario.name, analyses, out_dir, claims, params.mss) \
        if complete else []
    notes = [] if complete else ["A run left no trace: no claims, no figures."]
    rel = [p.relative_to(out_dir).as_posix() for p in figures]
    (out_dir / "report.md").write_text(render_report(comparison, rel, commands, notes))
    return comparison


def compare(cfg: CompareConfig) -> CompareResult:
    """Run both controllers, then :func:`compare_runs`; never raises for a failed run."""
    errors: dict[str, str | None] = {}
    run_dirs: dict[str, Path] = {}
    scenario = with_rear_traffic(cfg.scenario, cfg.rear_traffic)
    completed = True
    for name in CONTROLLERS:
        run_dirs[name] = cfg.out_dir / name
        result = run(RunConfig(scenario, cfg.scenario_ref, name, cfg.clock, cfg.bus,
                               run_dirs[name], cfg.params_file, cfg.solver,
                               progress=cfg.progress, rear_traffic=cfg.rear_traffic,
                               profile=cfg.profile))
        errors[name] = result.error
        completed = completed and bool(result.summary.get("completed"))
    commands = [cfg.command] if cfg.command else []
    comparison = compare_runs(scenario, run_dirs, cfg.out_dir,
                              run_params(cfg.params_file, cfg.profile),
                              commands, cfg.rear_traffic)
    return CompareResult(comparison, 0 if completed else 1, errors)
