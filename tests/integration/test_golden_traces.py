"""The s1/s2 lock-step traces are pinned to their references (openpilot's process_replay idea).

Field by field (:func:`hil.trace.first_difference`): decisions, flags and counts exactly, the
float columns within the stated tolerance that absorbs the last bits another CPU's libm and
BLAS kernels round differently. A refactoring must leave them equal. A deliberate behaviour
change regenerates them with ``python tools/update_golden.py`` and says why in its commit.
Runs repeated on one machine stay byte-exact (test_run_embedded.py).
"""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest

from hil.trace import first_difference

GOLDEN = Path(__file__).resolve().parent.parent / "data" / "golden"


@pytest.mark.parametrize("name", ["s1", "s2"])
def test_lockstep_trace_matches_the_golden_reference(run_scenario, name):
    _, _, out = run_scenario(name)
    got = (out / "trace.csv").read_text()
    want = gzip.decompress((GOLDEN / f"{name}.trace.csv.gz").read_bytes()).decode()
    diff = first_difference(got, want)
    assert diff is None, f"{name}: {diff}"
