"""The report renders from a stored small run (tests/data/compare_small), no processes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hil.analysis.claims import S1_CLAIMS
from hil.analysis.report import claims_table, fmt_value, render_report
from hil.rig.compare import compare_runs
from hil.scenario.schema import load_scenario

DATA = Path(__file__).resolve().parents[1] / "data" / "compare_small"


def test_report_from_stored_run(tmp_path: Path) -> None:
    runs = {"lcacc": DATA / "lcacc", "acc": DATA / "acc"}
    comparison = compare_runs(load_scenario("s1"), runs, tmp_path,
                              commands=["lcacc compare s1 --out out/compare-s1"])
    stored = json.loads((tmp_path / "comparison.json").read_text())
    assert stored["scenario"] == "s1" and stored["rear_traffic"] is None  # not recorded
    assert set(stored["runs"]) == {"lcacc", "acc"}
    assert stored["runs"]["lcacc"]["controller"] == "lcacc"
    assert len(stored["claims"]) == len(S1_CLAIMS) == len(comparison["claims"])
    for claim in stored["claims"]:
        assert set(claim) == {"claim", "paper", "lcacc", "acc", "decidable",
                              "direction_holds", "magnitude_ratio", "holds", "why"}
    # the 12 s trace holds Lo's speed change (5 s) and the lane change (7-11 s)
    assert stored["analysis"]["lcacc"]["trigger_s"] == 5.0
    assert 6.0 < stored["analysis"]["lcacc"]["lane_change_start_s"] < 9.0
    report = (tmp_path / "report.md").read_text()
    headers = ("| claim |", "| run |", "| --- |")
    table_rows = [ln for ln in report.splitlines()
                  if ln.startswith("| ") and not ln.startswith(headers)]
    assert len(table_rows) == len(S1_CLAIMS) + len(runs)  # claim rows + run rows
    for png in ("motion.png", "tracking.png", "safety_modes.png"):
        assert f"]({png})" in report
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "lcacc compare s1 --out out/compare-s1" in report


def test_missing_trace_gives_an_empty_claim_list(tmp_path: Path) -> None:
    runs = {"lcacc": DATA / "lcacc", "acc": tmp_path / "nothing"}
    comparison = compare_runs(load_scenario("s1"), runs, tmp_path / "out")
    assert comparison["claims"] == []
    assert "left no trace" in (tmp_path / "out" / "report.md").read_text()


def test_table_cells() -> None:
    rows = [{"claim": "a|b", "paper": "p", "lcacc": 1.5, "acc": None, "decidable": True,
             "direction_holds": True, "magnitude_ratio": 0.25, "holds": False, "why": "small"},
            {"claim": "c", "paper": "q", "lcacc": "LCACC->ACC", "acc": 2.0, "decidable": False,
             "direction_holds": None, "magnitude_ratio": None, "holds": None, "why": "same"}]
    table = claims_table(rows).splitlines()
    assert table[2] == "| a\\|b | p | 1.5 | not in window | yes | 0.25 | **no** | small |"
    assert table[3] == "| c | q | LCACC->ACC | 2 | n/a |  | undecidable | same |"
    assert fmt_value(True) == "yes"


def test_render_counts_decidable_claims() -> None:
    def row(holds, decidable=True):
        return {"claim": "x", "paper": "p", "lcacc": 1.0, "acc": 2.0, "decidable": decidable,
                "direction_holds": holds, "magnitude_ratio": None, "holds": holds, "why": None}
    comparison = {"scenario": "s2", "runs": {}, "claims": [
        row(True), row(False), row(None), row(None, decidable=False)]}
    text = render_report(comparison, [], ["lcacc compare s2"])
    assert "**1 of 2**" in text and "1 undecidable" in text
    assert text.startswith("# s2: LCACC vs conventional ACC")


def test_figures_carry_the_papers_statements_and_both_rear_distances() -> None:
    from hil.analysis import figures
    from hil.analysis.metrics import RoleTrack
    from lcacc_ecu.core.params import Params

    assert figures.figure_of("Peak acceleration (m/s^2)") == "motion"
    assert figures.figure_of("H-Ld distance error enters the desired range") == "tracking"
    assert figures.figure_of("Gap to Rd minus eq. 11 safe distance") == "safety"
    assert figures.figure_of("Mode sequence after the lane change") == "safety"
    assert ("s1", "accel") in figures.PAPER_LEVELS and ("s2", "speed") in figures.PAPER_LEVELS

    from types import SimpleNamespace

    Run = SimpleNamespace(v_h=np.array([25.0]),  # what lane_change_mss reads of an analysis
                          roles={"ro": RoleTrack(np.array([20.0]), np.array([22.0])),
                                 "rd": RoleTrack(np.array([20.0]), np.array([27.0]))})

    mss = Params().mss
    # eq. 1, Ro: tau_ro v_ro = 1.0 s x 22 m/s
    assert figures.lane_change_mss(Run, "ro", mss)[0] == pytest.approx(22.0)
    # eq. 1, Rd closing at 2 m/s: 0.8 x 2 - 4 / (2 a_rd) + 1.0 x 25
    want = mss.tau_re * 2.0 - 4.0 / (2.0 * mss.a_rd) + mss.tau_rd * 25.0
    assert figures.lane_change_mss(Run, "rd", mss)[0] == pytest.approx(want)
