#!/usr/bin/env python3
"""The paper-comparison numbers in README.md and docs/, generated from stored comparison.json.

    python tools/compare_docs.py --import out/compare-s1 out/compare-s2  # store fresh results
    python tools/compare_docs.py --write     # rewrite the generated regions of the docs
    python tools/compare_docs.py --check     # exit 1 if a region is stale (tests run this)
    python tools/compare_docs.py             # print the regions

One source of truth: ``docs/data/compare-SCENARIO.json`` is ``lcacc compare``'s
``comparison.json`` without the run summaries (their wall times change on every run). Every
table and quoted figure of the comparison in README.md, docs/compare.md and docs/algorithm.md
sits between ``<!-- BEGIN COMPARE ... -->`` markers and is rendered from it.
``--import DIR...`` copies ``DIR/comparison.json`` of a paper-profile comparison there with its
two traces (``compare-SCENARIO-CONTROLLER.trace.csv.gz``: tests/unit/test_claims_stored.py
judges them again, and swaps them to show every row can fail), and the figures of any
(``docs/img/compare-SCENARIO-PROFILE-FIGURE.png``, both profiles shown in docs/compare.md).
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from hil.analysis.claims import MAGNITUDE_TOLERANCE
from hil.analysis.report import claims_table, tally
from lcacc_ecu.can.table import replace_between

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "data"
SCENARIOS = {"s1": "S1, two leading vehicles", "s2": "S2, Lo emergency brake"}
Comparison = Mapping[str, Any]


def load(name: str, data_dir: Path = DATA) -> Comparison:
    """The stored comparison of one scenario."""
    return json.loads((data_dir / f"compare-{name}.json").read_text(encoding="utf-8"))


def _row(c: Comparison, key: str) -> Mapping[str, Any]:
    """The claim row whose text starts with ``key``."""
    for row in c["claims"]:
        if row["claim"].startswith(key):
            return row
    raise ValueError(f"{c['scenario']}: no claim starting with {key!r}")


def headline(c: Comparison) -> str:
    """'X of Y counted claims hold (Z undecidable, not counted)'."""
    held, counted, undecidable = tally(c["claims"])
    return (f"{held} of {counted} counted claims hold ({undecidable} undecidable by "
            "construction, not counted)")


def scenario_tables(comparisons: Mapping[str, Comparison]) -> str:
    """README's and docs/compare.md's region: per scenario a headline and the claim table."""
    lo, hi = MAGNITUDE_TOLERANCE
    parts = [f"*direction*: the paper's direction; *ratio*: our LCACC-vs-ACC difference over "
             f"the paper's; *holds*: direction and, where the paper gives a number, a ratio "
             f"from {lo:g} to {hi:g}."]
    for name, c in comparisons.items():
        parts += ["", f"**{SCENARIOS.get(name, name)}** (`lcacc compare {name}`, "
                  f"{c.get('profile') or 'product'} profile, rear traffic "
                  f"{c.get('rear_traffic')}): {headline(c)}.", "",
                  claims_table(c["claims"])]
    return "\n".join(parts)


def quoted_figures(comparisons: Mapping[str, Comparison]) -> str:
    """docs/algorithm.md's region: the figures its text quotes."""
    s1, s2 = comparisons["s1"], comparisons["s2"]
    v = _row(s2, "Minimum speed")
    d = _row(s2, "Peak deceleration")
    a = _row(s1, "Peak acceleration")
    return (f"`lcacc compare` today ({s1.get('profile') or 'product'} profile): S1 "
            f"{headline(s1)}, peak acceleration {a['lcacc']:g} "
            f"(LCACC) vs {a['acc']:g} m/s^2 (ACC), the paper's 0.4 vs 0.9; S2 {headline(s2)}, "
            f"minimum speed {v['lcacc']:g} vs {v['acc']:g} km/h (the paper's 58 vs 55), peak "
            f"deceleration {d['lcacc']:g} vs {d['acc']:g} m/s^2 (0.5 s mean). Rear traffic "
            f"{s2.get('rear_traffic')}; every row: README, docs/compare.md.")


#: (file, region name, renderer)
REGIONS: tuple[tuple[str, str, Callable[[Mapping[str, Comparison]], str]], ...] = (
    ("README.md", "COMPARE TABLES", scenario_tables),
    ("docs/compare.md", "COMPARE TABLES", scenario_tables),
    ("docs/algorithm.md", "COMPARE FIGURES", quoted_figures),
)


def markers(region: str) -> tuple[str, str]:
    return f"<!-- BEGIN {region} -->", f"<!-- END {region} -->"


def render_file(text: str, region: str, content: str) -> str:
    """``text`` with ``region`` replaced by ``content``; ValueError when the markers are off."""
    return replace_between(text, *markers(region), content)


def stale(root: Path = ROOT, data_dir: Path = DATA) -> list[str]:
    """The files whose generated region differs from what the stored data renders."""
    comparisons = {name: load(name, data_dir) for name in SCENARIOS}
    out = []
    for rel, region, render in REGIONS:
        text = (root / rel).read_text(encoding="utf-8")
        if render_file(text, region, render(comparisons)) != text:
            out.append(rel)
    return out


def write(root: Path = ROOT, data_dir: Path = DATA) -> None:
    comparisons = {name: load(name, data_dir) for name in SCENARIOS}
    for rel, region, render in REGIONS:
        path = root / rel
        path.write_text(render_file(path.read_text(encoding="utf-8"), region,
                                    render(comparisons)), encoding="utf-8")


FIGURES = ("motion", "tracking", "safety_modes")


def import_runs(dirs: Sequence[Path], data_dir: Path = DATA,
                img_dir: Path = ROOT / "docs" / "img") -> None:
    """Store ``DIR/comparison.json`` (without the run summaries) of each paper-profile folder,
    and every folder's figures as ``docs/img/compare-SCENARIO-PROFILE-FIGURE.png`` (the tables
    are the paper profile's; the figures are shown for both profiles)."""
    data_dir.mkdir(parents=True, exist_ok=True)
    for d in dirs:
        c = json.loads((d / "comparison.json").read_text(encoding="utf-8"))
        name, profile = c["scenario"], c.get("profile") or "paper"
        if name not in SCENARIOS:
            raise ValueError(f"{d}: scenario {name!r} is not one of the paper's "
                             f"({', '.join(SCENARIOS)})")
        if profile == "paper":
            kept = {k: v for k, v in c.items() if k != "runs"}
            (data_dir / f"compare-{name}.json").write_text(json.dumps(kept, indent=2) + "\n",
                                                           encoding="utf-8")
            for controller in ("lcacc", "acc"):  # the runs the table quotes, for its tests
                trace = (d / controller / "trace.csv").read_bytes()
                packed = gzip.compress(trace, compresslevel=9, mtime=0)  # same bytes, same file
                (data_dir / f"compare-{name}-{controller}.trace.csv.gz").write_bytes(packed)
        for fig in FIGURES:
            if (d / f"{fig}.png").exists():
                shutil.copyfile(d / f"{fig}.png", img_dir / f"compare-{name}-{profile}-{fig}.png")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--check", action="store_true", help="exit 1 if a region is stale")
    group.add_argument("--write", action="store_true", help="rewrite the regions")
    group.add_argument("--import", dest="imports", nargs="+", type=Path, metavar="DIR",
                       help="store DIR/comparison.json of `lcacc compare` runs")
    args = parser.parse_args(argv)
    try:
        if args.imports:
            import_runs(args.imports)
            return 0
        if args.check:
            bad = stale()
            for rel in bad:
                print(f"{rel}: comparison figures out of date; run python "
                      "tools/compare_docs.py --write", file=sys.stderr)
            return 1 if bad else 0
        if args.write:
            write()
            return 0
        comparisons = {name: load(name) for name in SCENARIOS}
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for rel, region, render in REGIONS:
        print(f"{rel} ({region}):\n{render(comparisons)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
