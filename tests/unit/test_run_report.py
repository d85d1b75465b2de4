"""report.html: self-contained, the verdict in words, failures numbered on the plots, input
escaped."""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import pytest

from hil.analysis.run_report import render, write_report
from hil.trace import read_trace
from lcacc_ecu.core.params import Params

GOLDEN = Path(__file__).parents[1] / "data" / "golden"


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    trace = tmp_path_factory.mktemp("report") / "trace.csv"
    trace.write_bytes(gzip.decompress((GOLDEN / "s1.trace.csv.gz").read_bytes()))
    return read_trace(trace)


def _summary(**kw):
    checks = [
        {"name": "min_gap_m_lo", "passed": False, "value": 12.0, "limit": 15.0, "judged": True,
         "what": "smallest gap", "unit": "m", "sense": ">=", "why": "", "at_s": 7.25},
        {"name": "min_speed_kmh", "passed": True, "value": 75.584, "limit": 60.0,
         "judged": True, "what": "lowest speed", "unit": "km/h", "sense": ">=", "why": ""},
        {"name": "aeb.overbraking", "passed": True, "value": None, "limit": 0.0,
         "judged": False, "what": "worst braking beyond the true need", "unit": "m/s^2",
         "sense": "<=", "why": "no emergency braking"},
    ]
    base = {"scenario": "s1", "ecu": "ours", "controller": "lcacc", "profile": "product",
            "clock": "lockstep", "interface": "remote", "channel": "embedded",
            "sim_time_s": 35.0, "wall_time_s": 2.0, "realtime_factor": 17.5, "completed": True,
            "passed": False, "checks": checks}
    return {**base, **kw}


def test_the_page_has_the_verdict_in_words_and_the_failure_marked_where_it_failed(rows):
    page = render(_summary(), rows, Params(), "H changes lane behind a slower Lo.")
    assert '<span class="verdict failed">FAILED</span>' in page
    row = re.search(r'<tr class="fail">.*?</tr>', page, re.S).group(0)
    assert "min_gap_m_lo" in row and "smallest gap" in row and "12 m" in row
    assert "&gt;= 15 m" in row and "[1] 7.25 s" in row
    assert "not judged" in page and "no emergency braking" in page
    assert "75.6 km/h" in page
    svg = page[page.index("<svg"):page.index("</svg>")]
    assert "[1]" in svg  # the failure's number drawn on the plots
    assert "3 checks: 1 failed, 1 not judged" in page


def test_the_page_is_self_contained_and_runs_no_script(rows):
    page = render(_summary(), rows, Params())
    assert "<script" not in page.lower()
    for ref in re.findall(r'(?:href|src)="([^"]*)"', page):
        assert ref.startswith("#"), ref  # only references inside the page (SVG defs)
    assert "<?xml" not in page and "<!DOCTYPE svg" not in page  # inline SVG, not a file


def test_what_comes_from_a_file_is_escaped(rows):
    page = render(_summary(scenario="<img src=x onerror=alert(1)>"), rows, Params(),
                  "<script>alert(1)</script>")
    assert "<script>alert" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "<img src=x" not in page


def test_a_run_without_rows_still_gets_its_verdict(tmp_path):
    path = write_report(tmp_path, _summary(checks=[], completed=False,
                                           error="plant died"), [], Params())
    page = path.read_text()
    assert path.name == "report.html" and "No trace rows" in page and "plant died" in page
