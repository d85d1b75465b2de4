#!/usr/bin/env python3
"""Which of the paper's claims hinge on what the paper leaves open: S1/S2 under its ambiguities.

    python tools/ambiguity_study.py                          # run and print the tables
    python tools/ambiguity_study.py --write docs/compare.md  # run, store, rewrite the region
    python tools/ambiguity_study.py --render docs/compare.md # rewrite from the stored data
    python tools/ambiguity_study.py --study product ...      # the product features instead

The paper does not say when its driver reacts, how long his lane change takes, how fast S1's
Lo slows to 70 km/h or S2's Ld, Ro and Rd change speed, how far its ACC follows a leader, nor
the values of eq. 6, 9 and 10 or Fig. 2's membership functions.
Our scenarios choose a value for each (docs/scenarios.md). This study changes one of them at
a time to other plausible readings, runs `lcacc compare`'s pair (LCACC and ACC, the paper
profile, scripted rear traffic, in-process: the same traces as the processes) and judges the
claims as `lcacc compare` does. A row that fails with our choice but holds under another
reading of an ambiguity is explained by that ambiguity; a row that fails under every reading
is not.

``--study product`` asks the same of the product profile's features: each one set back to the
paper's value (the switches of lcacc_ecu/profiles/paper.toml, grouped by feature), one at a
time, so the table says what each feature costs or buys against the paper's claims.

Nothing is tuned here: the scenarios and the profiles keep their values; the tables only say
how far each verdict depends on them. Results are stored in docs/data/ambiguity-study.json and
docs/data/product-ablation.json; tests/unit/test_compare_docs.py checks the generated regions
against them.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import tempfile
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.analysis.claims import MAGNITUDE_TOLERANCE
from hil.analysis.report import md_cell

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("s1", "s2")
BASE = "our set-up"  # the label of the unchanged pair


Reading = float | str | tuple[float, ...]  # a number, a switch's name, or breakpoints


@dataclass(frozen=True)
class Ambiguity:
    """One thing the paper leaves open: where our set-up holds it, our value, the others."""

    name: str
    where: tuple[str, ...]  # dotted paths into the scenario's TOML, or ("params:SECTION.FIELD",)
    chosen: Reading
    others: tuple[Reading, ...]
    unit: str
    paper: str  # what the paper says (or does not)
    scenarios: tuple[str, ...] = SCENARIOS


def _value(v: Reading | list[float], unit: str = "") -> str:
    """A reading as the tables print it: a number with its unit, a switch's name, or
    breakpoints joined by slashes."""
    if isinstance(v, (tuple, list)):
        text = "/".join(f"{x:g}" for x in v)
    else:
        text = f"{v:g}" if isinstance(v, (int, float)) else str(v)
    return f"{text} {unit}" if unit else text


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
    Ambiguity("ACC work range", ("params:modes.work_range",), "distance", ("state",), "",
              "\"if the H-Ld state is beyond the ACC work range (enough space in the destination "
              "lane) -> switch directly to CC\": a range in distance alone, or in the state "
              "(farther than d_des + the desired range's upper limit and pulling away)"),
    Ambiguity("ACC follow distance", ("params:modes.acc_range_m",), 120.0, (60.0, 90.0, 150.0),
              "m", "not stated (a leader farther than it is not followed)"),
    Ambiguity("time gap tau (eq. 6)", ("driver.time_gap_s",), 1.5, (1.0, 1.2, 2.0), "s",
              "d_des = tau v_h + d_safe: tau not given (ours: the driver's time-gap setting)"),
    Ambiguity("standstill distance d_safe (eq. 6)", ("params:following.d_safe",), 5.0,
              (2.0, 10.0), "m", "d_des = tau v_h + d_safe: d_safe not given"),
    Ambiguity("driver's sensitivities S_DE, S_VE", ("params:tracking.S_DE",
                                                    "params:tracking.S_VE"), 1.0,
              (0.5, 0.75, 1.5, 2.0), "", "eq. 10's desired range delta_min/S .. delta_max/S: "
              "no values given (ours: -10..15 m, -3..3 m/s at S = 1)"),
    Ambiguity("distance-error weight w_dd (eq. 9)", ("params:tracking.w_dd",), 6.0, (3.0, 12.0),
              "", "L_tra = lambda (w_dd dd^2 + w_dv dv^2): no weights given (ours: with w_a = 1, "
              "the first-input gains of docs/algorithm.md)"),
    Ambiguity("speed-error weight w_dv (eq. 9)", ("params:tracking.w_dv",), 4.0, (2.0, 8.0), "",
              "as w_dd: not given"),
    Ambiguity("lane-change phase sets (Fig. 2)", ("params:fuzzy.phase_points",),
              (0.05, 0.3, 0.45, 0.55, 0.7, 0.95),
              ((0.05, 0.2, 0.35, 0.65, 0.8, 0.95), (0.1, 0.4, 0.48, 0.52, 0.6, 0.9),
               (0.02, 0.15, 0.3, 0.55, 0.65, 0.8)), "",
              "start / before / after crossing / finish over the lane-change progress: Fig. 2 "
              "is missing (breakpoints; ours overlap around the line at 0.5; also run: wider, "
              "narrower, all earlier)"),
    Ambiguity("Ld close to Lo (Fig. 2)", ("params:fuzzy.rel_close_m",), 10.0, (5.0, 20.0), "m",
              "the 'close' set of Ld's position relative to Lo: Fig. 2 is missing"),
)


@dataclass(frozen=True)
class Feature:
    """A product feature and the paper's values that switch it off (params: section.field)."""

    name: str
    paper_values: tuple[tuple[str, Any], ...]
    what: str


#: The product profile's features, each set back to lcacc_ecu/profiles/paper.toml's values.
PRODUCT_FEATURES = (
    Feature("ISO time gap", (("following.gap_model", "eq6"),),
            "d_des = max(tau v, d_safe) instead of eq. 6's tau v + d_safe"),
    Feature("cruise/follow arbitration", (("modes.plan_arbitration", False),),
            "a cruising plan beside the following one, the smaller first input wins"),
    Feature("ISO 15622 envelope", (("envelope.iso_limits", False),),
            "speed-dependent limits and a takeover request beyond them"),
    Feature("Rd brake bound", (("envelope.rd_brake_bound", False),),
            "braking bounded mid-manoeuvre in front of a closing Rd"),
    Feature("leader THW floor", (("safety.leader_thw_fraction", 1.0),),
            "min(Table II, 0.8 tau) for the leaders' THW floors"),
    Feature("standing-leader approach", (("safety.approach_decel_mps2", 0.0),
                                         ("tracking.closing_decel_mps2", 0.0)),
            "the TTC bound and the distance term shaped by an approach deceleration"),
    Feature("capped shortfall", (("tracking.max_close_error_m", 1000.0),),
            "a short gap opens gradually (5 m at a time)"),
    Feature("3.5 s horizon", (("timing.tail_steps", 0), ("tracking.w_dd", 6.0),
                             ("tracking.w_dv", 4.0)),
            "a coarse tail after the paper's 10 steps, with weights refitted to it"),
    Feature("decaying accelerations", (("timing.accel_tau_s", 0.0),),
            "the surrounding vehicles' accelerations decay over the horizon (eq. 7 keeps them)"),
    Feature("object filter gains", (("tracks.speed_gain", 0.08), ("tracks.accel_gain", 0.15)),
            "lower alpha-beta gains for sensor noise"),
)


@dataclass(frozen=True)
class Variant:
    """One pair to run: the scenario's TOML edits, the parameter file's, on ``profile``."""

    scenario: str
    label: str
    profile: str
    scenario_edits: tuple[tuple[str, Any], ...] = ()
    params_edits: tuple[tuple[str, Any], ...] = ()


def ambiguity_variants() -> list[Variant]:
    """The paper profile: our set-up first, then one ambiguity changed at a time."""
    out: list[Variant] = []
    for name in SCENARIOS:
        out.append(Variant(name, BASE, "paper"))
        for amb in AMBIGUITIES:
            if name not in amb.scenarios:
                continue
            for v in amb.others:
                label = f"{amb.name} {_value(v, amb.unit)}"
                params = tuple((w.removeprefix("params:"), v) for w in amb.where
                               if w.startswith("params:"))
                edits = tuple((w, v) for w in amb.where if not w.startswith("params:"))
                out.append(Variant(name, label, "paper", edits, params))
    return out


def product_variants() -> list[Variant]:
    """The product profile: as it ships, then each feature set back to the paper's values."""
    out: list[Variant] = []
    for name in SCENARIOS:
        out.append(Variant(name, BASE, "product"))
        out += [Variant(name, f"without {f.name}", "product", (), f.paper_values)
                for f in PRODUCT_FEATURES]
    return out


@dataclass(frozen=True)
class Study:
    name: str
    data: Path
    begin: str
    end: str
    variants: Callable[[], list[Variant]]


STUDIES = {
    "ambiguities": Study("ambiguities", ROOT / "docs" / "data" / "ambiguity-study.json",
                         "<!-- BEGIN AMBIGUITY STUDY -->", "<!-- END AMBIGUITY STUDY -->",
                         ambiguity_variants),
    "product": Study("product", ROOT / "docs" / "data" / "product-ablation.json",
                     "<!-- BEGIN PRODUCT ABLATION -->", "<!-- END PRODUCT ABLATION -->",
                     product_variants),
}


def judge_pair(v: Variant) -> list[dict[str, Any]]:
    """The claim rows of one variant's LCACC/ACC pair, judged as `lcacc compare` does."""
    import tomli_w

    from hil.analysis.claims import evaluate_claims
    from hil.analysis.metrics import analyse_run
    from hil.rig.inproc import run_inproc
    from hil.rig.launcher import RunConfig
    from hil.scenario.schema import scenario_data, scenario_from_dict, with_rear_traffic
    from hil.sweep.spec import set_path
    from hil.trace import read_trace
    from lcacc_ecu.config import load_params, load_profile

    data, file = scenario_data(v.scenario)
    for path, value in v.scenario_edits:
        set_path(data, path, value)
    scenario = scenario_from_dict(data, file)
    scenario = with_rear_traffic(scenario, scenario.compare_rear_traffic)
    with tempfile.TemporaryDirectory() as tmp:
        params_file = None
        if v.params_edits:
            tables: dict[str, dict[str, Any]] = {}
            for path, value in v.params_edits:
                section, field = path.split(".")
                tables.setdefault(section, {})[field] = value
            params_file = str(Path(tmp) / "params.toml")
            Path(params_file).write_text(tomli_w.dumps(tables), encoding="utf-8")
        params = load_profile(v.profile)
        if params_file:
            params = load_params(params_file, params)
        analyses = {}
        for controller in ("lcacc", "acc"):
            out = Path(tmp) / controller
            run_inproc(RunConfig(scenario, v.scenario, controller, out_dir=out,
                                 params_file=params_file, profile=v.profile,
                                 rear_traffic=scenario.compare_rear_traffic, progress=False,
                                 report=False))
            analyses[controller] = analyse_run(read_trace(out / "trace.csv"), scenario, params)
    rows = evaluate_claims(v.scenario, analyses["lcacc"], analyses["acc"])
    return [{k: r[k] for k in ("claim", "lcacc", "acc", "decidable", "magnitude_ratio",
                               "holds")} for r in rows]


def run_study(study: Study, jobs: int) -> dict[str, Any]:
    """Every variant judged: {"study", "ambiguities" | "features", "scenarios": {name:
    {label: rows}}}."""
    todo = study.variants()
    ctx = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        results = list(pool.map(judge_pair, todo))
    out: dict[str, Any] = {"study": study.name, "scenarios": {name: {} for name in SCENARIOS}}
    if study.name == "ambiguities":
        out["ambiguities"] = [{"name": a.name, "where": list(a.where), "chosen": a.chosen,
                               "others": list(a.others), "unit": a.unit, "paper": a.paper,
                               "scenarios": list(a.scenarios)} for a in AMBIGUITIES]
    else:
        out["features"] = [{"name": f.name, "what": f.what,
                            "paper_values": [[k, val] for k, val in f.paper_values]}
                           for f in PRODUCT_FEATURES]
    for v, rows in zip(todo, results, strict=True):
        out["scenarios"][v.scenario][v.label] = rows
    return out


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
    """The docs region of either study."""
    return render_ambiguities(study) if study["study"] == "ambiguities" else render_product(study)


def render_ambiguities(study: Mapping[str, Any]) -> str:
    """Per scenario, what each reading gives, and what explains each row that fails with our
    set-up."""
    lines = ["| ambiguity | the paper | our value | also run |", "| --- | --- | --- | --- |"]
    for a in study["ambiguities"]:
        others = ", ".join(_value(v) for v in a["others"])
        unit = f" {a['unit']}" if a["unit"] else ""
        lines.append(f"| {a['name']} ({'/'.join(a['scenarios']).upper()}) | {a['paper']} | "
                     f"{_value(a['chosen'], a['unit'])} | {others}{unit} |")
    for name, by_label in study["scenarios"].items():
        ours = by_label[BASE]
        held, counted = _counted(ours)
        lines += ["", f"**{name.upper()}**, rows held of those counted: our set-up {held} of "
                  f"{counted}; " + "; ".join(
                      f"{label} {'{} of {}'.format(*_counted(rows))}"
                      for label, rows in by_label.items() if label != BASE) + ".", "",
                  "| row | our set-up | holds under |", "| --- | --- | --- |"]
        unexplained = []
        for i, row in enumerate(ours):
            if row["holds"] is True:
                continue
            under = [f"{label} ({_verdict(rows[i])})" for label, rows in by_label.items()
                     if label != BASE and rows[i]["holds"] is True
                     and rows[i]["decidable"]]
            lines.append(f"| {md_cell(row['claim'])} | {_verdict(row)} | "
                         f"{'; '.join(under) if under else 'none of the readings tried'} |")
            if row["holds"] is False and row["decidable"] and not under:
                unexplained.append(row["claim"])
        lines += ["", f"{name.upper()}: {counted - len(unexplained)} of the {counted} counted "
                  f"rows hold with our set-up or under one other reading ({held} and "
                  f"{counted - held - len(unexplained)}); explained by none: "
                  + ("; ".join(unexplained) if unexplained else "no row") + "."]
    return "\n".join(lines)


def render_product(study: Mapping[str, Any]) -> str:
    """Per feature: the rows held without it, and the rows it costs (they hold only without
    it) or buys (they hold only with it)."""
    names = list(study["scenarios"])
    lines = ["| product feature | what it does | set back to the paper's | "
             + " | ".join(f"{n.upper()} held" for n in names) + " | it costs | it buys |",
             "| --- | --- | --- | " + " | ".join("---" for _ in names) + " | --- | --- |"]
    base = {n: study["scenarios"][n][BASE] for n in names}
    lines.append("| (the product as it ships) | | | " + " | ".join(
        "{} of {}".format(*_counted(base[n])) for n in names) + " | | |")
    for f in study["features"]:
        label = f"without {f['name']}"
        costs, buys = [], []
        for n in names:
            for ours, without in zip(base[n], study["scenarios"][n][label], strict=True):
                held, held_without = _held(ours), _held(without)
                if held_without and not held:
                    costs.append(f"{n.upper()} {md_cell(ours['claim'])}")
                elif held and not held_without:
                    buys.append(f"{n.upper()} {md_cell(ours['claim'])}")
        values = ", ".join(f"`{k} = {json.dumps(v)}`" for k, v in f["paper_values"])
        lines.append(f"| {f['name']} | {f['what']} | {values} | " + " | ".join(
            "{} of {}".format(*_counted(study["scenarios"][n][label])) for n in names)
            + f" | {'; '.join(costs) or '-'} | {'; '.join(buys) or '-'} |")
    return "\n".join(lines)


def _held(row: Mapping[str, Any]) -> bool:
    return bool(row["decidable"] and row["holds"] is True)


def replace_region(study: Study, text: str, content: str) -> str:
    from lcacc_ecu.can.table import replace_between

    return replace_between(text, study.begin, study.end, content)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", metavar="FILE", help="run, store the data, rewrite FILE")
    group.add_argument("--render", metavar="FILE", help="rewrite FILE from the stored data")
    parser.add_argument("--study", choices=sorted(STUDIES), default="ambiguities",
                        help="the paper's ambiguities (default) or the product's features")
    parser.add_argument("--jobs", type=int, default=2, help="pairs at a time (default 2)")
    args = parser.parse_args(argv)
    study = STUDIES[args.study]
    if args.render:
        data = json.loads(study.data.read_text(encoding="utf-8"))
    else:
        data = run_study(study, max(1, args.jobs))
    text = render(data)
    target = args.write or args.render
    if not target:
        print(text)
        return 0
    if args.write:
        study.data.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    path = Path(target)
    try:
        path.write_text(replace_region(study, path.read_text(encoding="utf-8"), text),
                        encoding="utf-8")
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
