"""`lcacc run --inproc` gives the two-process lock-step run's trace.

Byte for byte against a two-process run on the same machine (s1); field by field
(:func:`hil.trace.first_difference`) against the golden traces, recorded by two-process runs on
whatever machine last regenerated them (tools/update_golden.py): s1, s2 and fault_tour (every
frame-fault kind, one after another).
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from hil.cli import main
from hil.rig.inproc import run_inproc
from hil.rig.launcher import RunConfig
from hil.scenario.schema import load_scenario
from hil.trace import first_difference

GOLDEN = Path(__file__).resolve().parent.parent / "data" / "golden"


@pytest.mark.parametrize("name", ["s1", "s2", "fault_tour"])
def test_inproc_trace_is_the_two_process_trace(tmp_path: Path, name: str) -> None:
    result = run_inproc(RunConfig(load_scenario(name), name, out_dir=tmp_path / "out"))
    got = (tmp_path / "out" / "trace.csv").read_text()
    want = gzip.decompress((GOLDEN / f"{name}.trace.csv.gz").read_bytes()).decode()
    diff = first_difference(got, want)
    assert diff is None, f"{name}: in-process trace against the two-process golden one: {diff}"
    s = result.summary
    assert s["completed"] and s["inproc"] and s["error"] is None
    assert not (tmp_path / "out" / "bus.blf").exists()  # no bus to log, so no (empty) log
    assert s["passed"] and result.exit_code == 0
    assert s["frames"]["sent"] > 0 and s["frames"]["received"] > 0
    assert s["plant"]["ecu_timeouts"] == 0


def test_inproc_trace_is_byte_identical_to_a_two_process_run_here(run_scenario,
                                                                    tmp_path: Path) -> None:
    _, two_summary, two_process = run_scenario("s1")
    run_inproc(RunConfig(load_scenario("s1"), "s1", out_dir=tmp_path / "out"))
    got = (tmp_path / "out" / "trace.csv").read_bytes()
    assert got == (two_process / "trace.csv").read_bytes()
    # both ways write the summary.json that hil.analysis.summary.RunSummary defines
    inproc_summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    for s in (two_summary, inproc_summary):
        assert_is_a_run_summary(s)
    assert set(two_summary) ^ set(inproc_summary) == {"inproc", "bus_log"}


def assert_is_a_run_summary(s: dict) -> None:
    """summary.json has every key RunSummary requires and none it does not define, its
    frame counts are FrameCounts, and the keys that hold a type hold it."""
    from hil.analysis.summary import FrameCounts, RunSummary

    keys = set(s)
    assert RunSummary.__required_keys__ <= keys, RunSummary.__required_keys__ - keys
    assert keys <= RunSummary.__required_keys__ | RunSummary.__optional_keys__, \
        keys - RunSummary.__required_keys__ - RunSummary.__optional_keys__
    assert set(s["frames"]) == FrameCounts.__required_keys__
    assert all(isinstance(v, int) for v in s["frames"].values())
    for key, kind in (("scenario", str), ("passed", bool), ("completed", bool),
                      ("checks", list), ("sim_time_s", float), ("ecu_cycles", int)):
        assert isinstance(s[key], kind), (key, s[key])


def test_inproc_refuses_a_fault_on_the_sync_frame(tmp_path: Path) -> None:
    text = (Path(__file__).resolve().parents[2] / "hil" / "scenario" / "builtin"
            / "cruise.toml").read_text()
    sc = tmp_path / "sync_drop.toml"
    sc.write_text(text + '\n[[faults]]\nmessage = "HIL_SYNC"\nkind = "drop"\nat_s = 1.0\n'
                  'duration_s = 0.5\n')
    res = CliRunner().invoke(main, ["run", str(sc), "--inproc", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert "HIL_SYNC" in res.output and "without --inproc" in res.output


def test_inproc_refuses_a_bus_log_it_would_not_write(tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["run", "s1", "--inproc", "--log", str(tmp_path / "x.asc"),
                                    "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert "--log" in res.output and not (tmp_path / "o").exists()


def test_the_paper_profile_is_reported_on_the_bus_in_the_trace_and_the_summary(
        tmp_path: Path) -> None:
    result = run_inproc(RunConfig(load_scenario("s1"), "s1", out_dir=tmp_path / "paper",
                                  profile="paper"))
    assert result.summary["profile"] == "paper" and result.summary["completed"]
    rows = (tmp_path / "paper" / "trace.csv").read_text().splitlines()
    col = rows[0].split(",").index("profile")
    assert {r.split(",")[col] for r in rows[1:]} == {"paper"}  # ECU_WEIGHTS.PROFILE each cycle
    product = gzip.decompress((GOLDEN / "s1.trace.csv.gz").read_bytes()).decode().splitlines()
    assert {r.split(",")[col] for r in product[1:]} == {"product"}
