"""Verdict lines: units, the passing side, rounding, and "not judged (why)" instead of PASS."""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest

from hil.judge.expectations import judge
from hil.judge.registry import KINDS, Reading
from hil.judge.verdict import check_line, figure
from hil.scenario.schema import load_scenario
from hil.trace import read_trace
from lcacc_ecu.core.params import Params

GOLDEN = Path(__file__).parents[1] / "data" / "golden"


@pytest.mark.parametrize(("value", "unit", "text"), [
    (75.58423809970981, "km/h", "75.6 km/h"),
    (-2.90975, "m/s^2", "-2.91 m/s^2"),
    (0.0500, "s", "0.05 s"),          # no trailing zeros
    (0.024767921567743025, "", "0.0248"),
    (3.0, "m/s^2", "3 m/s^2"),        # whole numbers as such
    (1234.56, "m", "1235 m"),         # no exponent
    (-1e-9, "m", "0 m"),              # never "-0"
    (None, "s", "none"),
])
def test_figures_have_three_significant_digits_and_their_unit(value, unit, text):
    assert figure(value, unit) == text


def _check(**kw):
    base = {"name": "min_speed_kmh", "passed": True, "value": 75.584, "limit": 60.0,
            "judged": True, "what": "lowest speed", "unit": "km/h", "sense": ">=", "why": ""}
    return {**base, **kw}


def test_a_line_says_what_was_measured_against_which_side_of_the_limit():
    assert check_line(_check()) == "PASS min_speed_kmh: lowest speed 75.6 km/h (>= 60 km/h)"
    assert check_line(_check(passed=False, value=55.04)) == \
        "FAIL min_speed_kmh: lowest speed 55 km/h (>= 60 km/h)"


def test_a_check_that_found_nothing_is_not_judged_with_its_reason_never_a_pass():
    line = check_line(_check(name="aeb.overbraking", value=None, limit=0.0, judged=False,
                             why="no emergency braking"))
    assert line == "--   aeb.overbraking: not judged (no emergency braking)"
    assert "PASS" not in line


def test_a_failure_without_a_figure_says_what_did_not_happen():
    line = check_line(_check(name="warning_within", passed=False, value=None, limit=2.0,
                             what="warning delay", unit="s", sense="<=",
                             why="no warning (or no turn signal) came"))
    assert line == ("FAIL warning_within: no warning (or no turn signal) came "
                    "(warning delay <= 2 s)")


def test_every_kind_and_every_part_of_a_real_run_reads_in_words(tmp_path):
    """A new kind (or part) must say what its value is: the generic reading is never used."""
    plain = Reading("value")
    for kind in KINDS.values():
        if not kind.default:  # the default kinds report parts, checked on the run below
            assert kind.reading != plain, f"{kind.name} has no reading"
    trace = tmp_path / "trace.csv"
    trace.write_bytes(gzip.decompress((GOLDEN / "s1.trace.csv.gz").read_bytes()))
    rows = read_trace(trace)
    results, _ = judge(load_scenario("s1").expectations, rows, Params())
    assert results
    for r in results:
        assert r.what != "value", f"{r.name} has no reading"
        assert r.sense in ("<=", ">=")
        assert r.judged or r.why, f"{r.name} is not judged without a reason"
    units = {r.name: r.unit for r in results}
    assert units["min_speed_kmh"] == "km/h"
    assert units["iso15622.jerk_1s"] == "m/s^3"
    assert units["comfort.a_des_std_steady_mps2"] == "m/s^2"


def test_min_speed_reads_against_the_bound_it_broke():
    kind = KINDS["min_speed_kmh"]
    both = {"ge": 60.0, "le": 80.0}
    passed, value, limit, _, at = kind.check([{"t_s": 3.0, "v_host_mps": 25.0}], both, None)
    assert not passed and limit == 80.0 and kind.reading_for(both, value).sense == "<="
    assert at == 3.0  # 90 km/h at 3 s
    passed, value, limit, *_ = kind.check([{"t_s": 0.0, "v_host_mps": 15.0}], both, None)
    assert not passed and limit == 60.0 and kind.reading_for(both, value).sense == ">="


def test_a_failed_check_says_when_it_failed():
    rows = [{"t_s": 0.05 * i, "gap_lo_m": g, "v_host_mps": 20.0, "a_host_mps2": a}
            for i, (g, a) in enumerate([(30.0, 0.0), (12.0, -4.2), (18.0, -1.0)])]
    kind = KINDS["min_gap_m"]
    passed, value, _, _, at = kind.check(rows, {"role": "lo", "ge_m": 15.0}, None)
    assert (passed, value, at) == (False, 12.0, 0.05)
    passed, *_, at = KINDS["max_decel"].check(rows, {"limit_mps2": 3.0}, None)
    assert not passed and at == 0.05
    passed, *_, at = KINDS["max_decel"].check(rows, {"limit_mps2": 5.0}, None)
    assert passed and at is None  # a pass points at nothing
    line = check_line(_check(name="min_gap_m_lo", passed=False, value=12.0, limit=15.0,
                             what="smallest gap", unit="m", at_s=0.05))
    assert line == "FAIL min_gap_m_lo: smallest gap 12 m (>= 15 m), at 0.05 s"
