"""tools/compare_docs.py: README's and docs' comparison figures stay those of docs/data/."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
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


_study_spec = importlib.util.spec_from_file_location("ambiguity_study",
                                                     ROOT / "tools" / "ambiguity_study.py")
assert _study_spec is not None and _study_spec.loader is not None
study_tool = importlib.util.module_from_spec(_study_spec)
sys.modules["ambiguity_study"] = study_tool  # its dataclasses look their module up there
_study_spec.loader.exec_module(study_tool)


@pytest.mark.parametrize("name", sorted(study_tool.STUDIES))
def test_the_study_regions_are_generated_from_their_stored_data(name: str) -> None:
    """docs/compare.md's study tables are what tools/ambiguity_study.py renders from
    docs/data/, and the data covers every variant the tool runs."""
    study = study_tool.STUDIES[name]
    data = json.loads(study.data.read_text(encoding="utf-8"))
    text = (ROOT / "docs" / "compare.md").read_text(encoding="utf-8")
    assert study_tool.replace_region(study, text, study_tool.render(data)) == text, \
        f"run python tools/ambiguity_study.py --study {name} --render docs/compare.md"
    labels = {(v.scenario, v.label) for v in study.variants()}
    stored = {(s, label) for s, by in data["scenarios"].items() for label in by}
    assert labels == stored, f"run python tools/ambiguity_study.py --study {name} --write ..."


def test_the_ambiguity_studys_own_set_up_is_the_stored_comparison() -> None:
    data = json.loads(study_tool.STUDIES["ambiguities"].data.read_text(encoding="utf-8"))
    for scenario in tool.SCENARIOS:
        ours = data["scenarios"][scenario][study_tool.BASE]
        assert [r["holds"] for r in ours] == [r["holds"] for r in tool.load(scenario)["claims"]]


def test_each_product_feature_is_set_back_to_the_paper_profiles_values() -> None:
    """The ablation's 'paper values' are lcacc_ecu/profiles/paper.toml's, and the product
    ships the other value: each row really switches a feature off."""
    from lcacc_ecu.config import load_profile

    paper, product = load_profile("paper"), load_profile("product")
    for feature in study_tool.PRODUCT_FEATURES:
        for path, value in feature.paper_values:
            section, field = path.split(".")
            assert getattr(getattr(paper, section), field) == value, (feature.name, path)
        assert any(getattr(getattr(product, p.split(".")[0]), p.split(".")[1]) != v
                   for p, v in feature.paper_values), feature.name


def test_the_study_starts_from_the_values_our_scenarios_and_paper_profile_hold() -> None:
    """Each ambiguity's 'our value' is what the scenario file or the paper profile says."""
    from hil.scenario.schema import scenario_data
    from lcacc_ecu.config import load_profile

    for amb in study_tool.AMBIGUITIES:
        for name, where in ((n, w) for n in amb.scenarios for w in amb.where):
            if where.startswith("params:"):
                section, field = where.removeprefix("params:").split(".")
                value = getattr(getattr(load_profile("paper"), section), field)
            else:
                node = scenario_data(name)[0]
                for part in where.split("."):
                    if isinstance(node, list):
                        node = (node[int(part)] if part.isdigit()
                                else next(v for v in node if v.get("name") == part))
                    else:
                        node = node[part]
                value = node
            assert value == amb.chosen, (amb.name, name, where, value)
