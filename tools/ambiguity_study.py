#!/usr/bin/env python3
"""Which of the paper's claims hinge on what the paper leaves open: S1/S2 under its ambiguities.

    python tools/ambiguity_study.py                          # run and print the tables
    python tools/ambiguity_study.py --write docs/compare.md  # run, store, rewrite the region
    python tools/ambiguity_study.py --render docs/compare.md # rewrite from the stored data

The paper does not say when its driver reacts, how long his lane change takes, how fast S1's
Lo slows to 70 km/h or S2's Ld, Ro and Rd change speed, or how far its ACC follows a leader.
Our scenarios choose a value for each (docs/scenarios.md). This study changes one of them at
a time to other plausible readings, runs `lcacc compare`'s pair (LCACC and ACC, the paper
profile, scripted rear traffic, in-process: the same traces as the processes) and judges the
claims as `lcacc compare` does. A row that fails with our choice but holds under another
reading of an ambiguity is explained by that ambiguity; a row that fails under every reading
is not.

Nothing is tuned here: the scenarios and the profile keep their values; the table only says
how far each verdict depends on them. Results are stored in docs/data/ambiguity-study.json;
tests/unit/test_compare_docs.py checks the generated region against it.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import tempfile
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.analysis.claims import MAGNITUDE_TOLERANCE

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "data" / "ambiguity-study.json"
BEGIN, END = "<!-- BEGIN AMBIGUITY STUDY -->", "<!-- END AMBIGUITY STUDY -->"
SCENARIOS = ("s1", "s2")


@dataclass(frozen=True)
class Ambiguity:
    """One thing the paper leaves open: where our set-up holds it, our value, the others."""

    name: str
    where: tuple[str, ...]  # dotted paths into the scenario's TOML, or ("params:SECTION.FIELD",)
    chosen: float
    others: tuple[float, ...]
    unit: str
    paper: str  # what the paper says (or does not)
    scenarios: tuple[str, ...] = SCENARIOS


AMBIGUITIES = (
    Ambiguity("driver's reaction", ("driver.lane_change.reaction_s",), 1.0, (0.5, 1.5, 2.0),
              "s", "\"when the driver notices Lo slowing, he changes lane\": no time given"),
    Ambiguity("signal to steering", ("driver.lane_change.steer_delay_s",), 1.0, (0.5, 1.5), "s",
              "the turn signal's lead on the steering is not given"),
    Ambiguity("lane-change duration", ("driver.lane_change.duration_s",), 5.0, (4.0, 6.0), "s",
              "Fig. 8's steering angle only; no duration stated"),
    Ambiguity("Lo's deceleration to 70 km/h", ("vehicles.lo.events.0.accel_mps2",), 1.0,
              (0.5, 2.0), "m/s^2", "\"Lo changes to 70 km/h\": no rate given", ("s1",)),
    Ambiguity("Ld's acceleration to 85 km/h", ("vehicles.ld.events.0.accel_mps2",), 1.0,
              (0.5, 2.0), "m/s^2", "\"Ld changes to 85 km/h\": no rate given", ("s2",)),
    Ambiguity("Ro's and Rd's deceleration at 60 s",
              ("vehicles.ro.events.1.accel_mps2", "vehicles.rd.events.1.accel_mps2"), 1.0,
              (0.5, 2.0), "m/s^2", "\"the speed of Ro changes to 70 km/h, and the speed of Rd "
              "changes to 75 km/h\": no rate given", ("s2",)),
    Ambiguity("ACC work range", ("params:modes.acc_range_m",), 120.0, (60.0, 90.0, 150.0), "m",
              "not stated (a leader beyond it is not followed)"),
)


def variants() -> list[tuple[str, str, Ambiguity | None, float | None]]:
    """(scenario, label, ambiguity, value): our set-up first, then one change at a time."""
    out: list[tuple[str, str, Ambiguity | None, float | None]] = []
    for name in SCENARIOS:
        out.append((name, "our set-up", None, None))
        for amb in AMBIGUITIES:
            if name in amb.scenarios:
                out += [(name, f"{amb.name} {v:g} {amb.unit}", amb, v) for v in amb.others]
    return out


def judge_pair(name: str, amb: Ambiguity | None, value: float | None) -> list[dict[str, Any]]:
    """The claim rows of ``name`` with ``amb`` set to ``value`` (None: our set-up)."""
    from hil.analysis.claims import evaluate_claims
    from hil.analysis.metrics import analyse_run
    from hil.rig.inproc import run_inproc
    from hil.rig.launcher import RunConfig
    from hil.scenario.schema import scenario_data, scenario_from_dict, with_rear_traffic
    from hil.sweep.spec import set_path
    from hil.trace import read_trace
    from lcacc_ecu.config import load_params, load_profile

    data, file = scenario_data(name)
    params_file = None
    with tempfile.TemporaryDirectory() as tmp:
        for where in amb.where if amb is not None else ():
            if where.startswith("params:"):
                section, field = where.removeprefix("params:").split(".")
                params_file = str(Path(tmp) / "params.toml")
                Path(params_file).write_text(f"[{section}]\n{field} = {value!r}\n")
            else:
                set_path(data, where, value)
        scenario = scenario_from_dict(data, file)
        scenario = with_rear_traffic(scenario, scenario.compare_rear_traffic)
        params = load_profile("paper")
        if params_file:
            params = load_params(params_file, params)
        analyses = {}
        for controller in ("lcacc", "acc"):
            out = Path(tmp) / controller
            run_inproc(RunConfig(scenario, name, controller, out_dir=out,
                                 params_file=params_file, profile="paper",
                                 rear_traffic=scenario.compare_rear_traffic, progress=False,
                                 report=False))
            analyses[controller] = analyse_run(read_trace(out / "trace.csv"), scenario, params)
    rows = evaluate_claims(name, analyses["lcacc"], analyses["acc"])
    return [{k: r[k] for k in ("claim", "lcacc", "acc", "decidable", "magnitude_ratio",
                               "holds")} for r in rows]


def run_study(jobs: int) -> dict[str, Any]:
    """Every variant judged; {"ambiguities": [...], "scenarios": {name: {label: rows}}}."""
    todo = variants()
    ctx = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = [pool.submit(judge_pair, name, amb, value) for name, _, amb, value in todo]
        results = [f.result() for f in futures]
    study: dict[str, Any] = {
        "ambiguities": [{"name": a.name, "where": list(a.where), "chosen": a.chosen,
                         "others": list(a.others), "unit": a.unit, "paper": a.paper,
                         "scenarios": list(a.scenarios)} for a in AMBIGUITIES],
        "scenarios": {name: {} for name in SCENARIOS},
    }
    for (name, label, _, _), rows in zip(todo, results, strict=True):
        study["scenarios"][name][label] = rows
    return study


def _counted(rows: Sequence[Mapping[str, Any]]) -> tuple[int, int]:
    counted = [r for r in rows if r["decidable"] and r["holds"] is not None]
    return sum(1 for r in counted if r["holds"]), len(counted)


#: A magnitude ratio this close (relative) to a tolerance bound is marked: its verdict could
#: go either way with a slightly different run (the study is documentation, not a test).
EDGE = 0.025


def _verdict(row: Mapping[str, Any]) -> str:
    if not row["decidable"] or row["holds"] is None:
        return "-"
    ratio = row["magnitude_ratio"]
    if ratio is None:
        return "yes" if row["holds"] else "no"
    edge = any(abs(ratio - bound) <= EDGE * bound for bound in MAGNITUDE_TOLERANCE)
    return f"{'yes' if row['holds'] else 'no'} ({ratio:g}x{', at the edge' if edge else ''})"


def render(study: Mapping[str, Any]) -> str:
    """The docs region: per scenario, what each reading gives, and what explains each row
    that fails with our set-up."""
    lines = ["| ambiguity | the paper | our value | also run |", "| --- | --- | --- | --- |"]
    for a in study["ambiguities"]:
        others = ", ".join(f"{v:g}" for v in a["others"])
        lines.append(f"| {a['name']} ({'/'.join(a['scenarios']).upper()}) | {a['paper']} | "
                     f"{a['chosen']:g} {a['unit']} | {others} {a['unit']} |")
    for name, by_label in study["scenarios"].items():
        ours = by_label["our set-up"]
        held, counted = _counted(ours)
        lines += ["", f"**{name.upper()}**, rows held of those counted: our set-up {held} of "
                  f"{counted}; " + "; ".join(
                      f"{label} {'{} of {}'.format(*_counted(rows))}"
                      for label, rows in by_label.items() if label != "our set-up") + ".", "",
                  "| row | our set-up | holds under |", "| --- | --- | --- |"]
        for i, row in enumerate(ours):
            if row["holds"] is True:
                continue
            under = [f"{label} ({_verdict(rows[i])})" for label, rows in by_label.items()
                     if label != "our set-up" and rows[i]["holds"] is True
                     and rows[i]["decidable"]]
            lines.append(f"| {row['claim']} | {_verdict(row)} | "
                         f"{'; '.join(under) if under else 'none of the readings tried'} |")
    return "\n".join(lines)


def replace_region(text: str, content: str) -> str:
    from lcacc_ecu.can.table import replace_between

    return replace_between(text, BEGIN, END, content)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", metavar="FILE", help="run, store the data, rewrite FILE")
    group.add_argument("--render", metavar="FILE", help="rewrite FILE from the stored data")
    parser.add_argument("--jobs", type=int, default=2, help="pairs at a time (default 2)")
    args = parser.parse_args(argv)
    if args.render:
        study = json.loads(DATA.read_text(encoding="utf-8"))
    else:
        study = run_study(max(1, args.jobs))
    text = render(study)
    target = args.write or args.render
    if not target:
        print(text)
        return 0
    if args.write:
        DATA.write_text(json.dumps(study, indent=1) + "\n", encoding="utf-8")
    path = Path(target)
    try:
        path.write_text(replace_region(path.read_text(encoding="utf-8"), text),
                        encoding="utf-8")
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
