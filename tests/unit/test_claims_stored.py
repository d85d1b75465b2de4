"""The paper's claim rows on the stored runs of `lcacc compare` (docs/data): every row can fail.

``docs/data/compare-SCENARIO.json`` (the tables in README and docs) and the four traces beside
it (``compare-SCENARIO-CONTROLLER.trace.csv.gz``, the paper profile's runs) are stored by
``tools/compare_docs.py --import``. Here the claims are judged again from those traces, so
the tables are what the harness says of the runs they quote; and every row that holds is
judged once more with the two runs swapped, where it must not hold: a row that held either
way would hold by construction (issue 24, item 2).
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from hil.analysis import claims as c
from hil.analysis.metrics import RunAnalysis, analyse_run
from hil.analysis.report import tally
from hil.scenario.schema import load_scenario, with_rear_traffic
from hil.trace import read_trace
from lcacc_ecu.config import load_profile

DATA = Path(__file__).resolve().parents[2] / "docs" / "data"
SCENARIOS = ("s1", "s2")
ROUNDING = 0.011  # the rows' values are rounded to 0.01 (0.1 km/h): one step either way


def stored(name: str) -> dict:
    return json.loads((DATA / f"compare-{name}.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, RunAnalysis]]:
    """Per scenario, the stored LCACC and ACC runs analysed as `lcacc compare` does."""
    out: dict[str, dict[str, RunAnalysis]] = {}
    folder = tmp_path_factory.mktemp("stored-traces")
    for name in SCENARIOS:
        comparison = stored(name)
        scenario = with_rear_traffic(load_scenario(name), comparison["rear_traffic"])
        params = load_profile(comparison["profile"])
        out[name] = {}
        for controller in ("lcacc", "acc"):
            trace = folder / f"{name}-{controller}.csv"
            packed = DATA / f"compare-{name}-{controller}.trace.csv.gz"
            trace.write_bytes(gzip.decompress(packed.read_bytes()))
            out[name][controller] = analyse_run(read_trace(trace), scenario, params)
    return out


def _same(got: object, want: object) -> bool:
    if isinstance(got, float) and isinstance(want, (int, float)) and not isinstance(want, bool):
        return abs(got - want) <= ROUNDING
    return got == want


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_stored_tables_are_what_the_harness_says_of_the_stored_runs(runs, name) -> None:
    lc, acc = runs[name]["lcacc"], runs[name]["acc"]
    got = c.evaluate_claims(name, lc, acc)
    want = stored(name)["claims"]
    assert [r["claim"] for r in got] == [r["claim"] for r in want]
    for g, w in zip(got, want, strict=True):
        for key in ("lcacc", "acc", "decidable", "direction_holds", "holds"):
            assert _same(g[key], w[key]), (name, g["claim"], key, g[key], w[key])


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_row_that_holds_fails_with_the_two_runs_swapped(runs, name) -> None:
    lc, acc = runs[name]["lcacc"], runs[name]["acc"]
    ctx, swapped_ctx = c.context(lc, acc), c.context(acc, lc)
    held = 0
    for fn in c.PAPER_CLAIMS[name]:
        row = fn(lc, acc, ctx)
        if row["holds"] is not True:
            continue
        held += 1
        back = fn(acc, lc, swapped_ctx)
        assert back["holds"] is not True, f"{name}: {row['claim']!r} holds either way round"
    assert held == tally(c.evaluate_claims(name, lc, acc))[0] > 0


@pytest.mark.parametrize("name", SCENARIOS)
def test_rows_that_cannot_tell_are_never_counted_as_holding(runs, name) -> None:
    """A row without a verdict (an event outside the window, or measured before the runs
    differ) is out of the count, never a pass."""
    rows = c.evaluate_claims(name, runs[name]["lcacc"], runs[name]["acc"])
    held, counted, _ = tally(rows)
    silent = [r for r in rows if r["holds"] is None or not r["decidable"]]
    assert counted == len(rows) - len(silent)
    assert all(r["why"] for r in silent)
    assert held == sum(1 for r in rows if r["holds"] is True and r["decidable"])
