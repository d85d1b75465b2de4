"""tools/compare_docs.py: README's and docs' comparison figures stay those of docs/data/."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("compare_docs", ROOT / "tools" / "compare_docs.py")
assert _spec is not None and _spec.loader is not None
tool = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tool)

FIELDS = {"claim", "paper", "lcacc", "acc", "decidable", "direction_holds", "magnitude_ratio",
          "holds", "why"}


def test_docs_are_generated_from_the_stored_comparisons() -> None:
    assert tool.stale() == [], "run python tools/compare_docs.py --write"


def test_stored_comparisons_have_every_row_field_and_no_run_summaries() -> None:
    for name in tool.SCENARIOS:
        data = tool.load(name)
        assert data["scenario"] == name and "runs" not in data
        assert data["rear_traffic"] == "scripted"
        assert data["claims"] and all(set(row) == FIELDS for row in data["claims"])


def test_a_changed_number_makes_the_docs_stale(tmp_path: Path) -> None:
    data_dir = tmp_path / "docs" / "data"
    shutil.copytree(ROOT / "docs" / "data", data_dir)
    for rel, _, _ in tool.REGIONS:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / rel, tmp_path / rel)
    assert tool.stale(tmp_path, data_dir) == []
    path = data_dir / "compare-s2.json"
    c = json.loads(path.read_text())
    row = next(r for r in c["claims"] if r["claim"].startswith("Minimum speed"))
    row["lcacc"] = 99.9
    path.write_text(json.dumps(c))
    assert set(tool.stale(tmp_path, data_dir)) == {"README.md", "docs/compare.md",
                                                   "docs/algorithm.md"}
    tool.write(tmp_path, data_dir)
    assert tool.stale(tmp_path, data_dir) == []
    assert "99.9" in (tmp_path / "docs" / "algorithm.md").read_text()


def test_missing_markers_are_an_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="markers"):
        tool.render_file("no markers here", "COMPARE TABLES", "x")
