"""tools/warm_bytecode.py: the packages' bytecode written as pip would, a broken source named."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("warm_bytecode", ROOT / "tools" / "warm_bytecode.py")
assert _spec is not None and _spec.loader is not None
tool = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tool)


def _tree(root: Path, sources: dict[str, str]) -> list[Path]:
    paths = []
    for rel, text in sources.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        paths.append(path)
    return paths


def test_every_module_of_both_packages_gets_its_cached_bytecode(tmp_path: Path) -> None:
    paths = _tree(tmp_path, {"lcacc_ecu/__init__.py": "", "lcacc_ecu/core/step.py": "X = 1\n",
                             "hil/__init__.py": "", "hil/plant/car.py": "Y = 2\n",
                             "other/skipped.py": "Z = 3\n"})
    tool.compile_sources(tmp_path)
    cached = {p: Path(importlib.util.cache_from_source(str(p))).is_file() for p in paths}
    assert cached == {p: "other" not in p.parts for p in paths}


def test_a_source_that_does_not_compile_fails_loudly(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    _tree(tmp_path, {"lcacc_ecu/ok.py": "A = 1\n", "hil/broken.py": "def (:\n"})
    with pytest.raises(RuntimeError, match="hil"):
        tool.compile_sources(tmp_path)
    assert "broken.py" in capsys.readouterr().out
