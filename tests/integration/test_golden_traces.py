"""The s1/s2 lock-step traces are pinned byte for byte (openpilot's process_replay idea).

A refactoring must leave them identical. A deliberate behaviour change regenerates them with
``python tools/update_golden.py`` and says why in its commit.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest

GOLDEN = Path(__file__).resolve().parent.parent / "data" / "golden"


@pytest.mark.parametrize("name", ["s1", "s2"])
def test_lockstep_trace_matches_the_golden_reference(run_scenario, name):
    _, _, out = run_scenario(name)
    got = (out / "trace.csv").read_text().splitlines()
    want = gzip.decompress((GOLDEN / f"{name}.trace.csv.gz").read_bytes()).decode().splitlines()
    assert got[0] == want[0], "trace columns changed"
    for i, (g, w) in enumerate(zip(got, want, strict=False), start=1):
        assert g == w, f"{name}: first difference at trace row {i}:\n got  {g}\n want {w}"
    assert len(got) == len(want)
