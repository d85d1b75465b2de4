"""tools/bench_instructions.py: per-unit counts from two callgrind totals, clear errors."""

from __future__ import annotations

import importlib.util
import os
import stat
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("bench_instructions",
                                               ROOT / "tools" / "bench_instructions.py")
assert _spec is not None and _spec.loader is not None
tool = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = tool  # its dataclass looks its module up
_spec.loader.exec_module(tool)

# A stand-in for setarch and valgrind: reports 1000 instructions plus 7 per controller step
# or 5,000 per scenario run, read from the program it was given (its last argument).
FAKE = r"""#!/bin/sh
for last; do :; done
if [ "$(basename "$0")" = setarch ]; then shift 2; exec "$@"; fi
n=$(printf '%s' "$last" | sed -n "s/.*run_bench('daqp', \([0-9]*\)).*/\1/p")
runs=$(printf '%s' "$last" | sed -n 's/.*range(\([0-9]*\)).*/\1/p')
if [ -n "$n" ]; then total=$((1000 + 7 * n)); else total=$((1000 + 5000 * runs)); fi
echo "==1== Events    : Ir" >&2
echo "==1== Collected : $total" >&2
"""


@pytest.fixture()
def fake_valgrind(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("setarch", "valgrind"):
        path = tmp_path / name
        path.write_text(FAKE)
        path.chmod(path.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{tmp_path}{os.pathsep}{os.environ['PATH']}")


def test_the_count_is_callgrinds_last_total_and_its_absence_is_an_error() -> None:
    assert tool.collected("==7== Events : Ir\n==7== Collected : 123456789\n") == 123456789
    with pytest.raises(ValueError, match="no instruction count"):
        tool.collected("valgrind: the 'impossible' happened")


def test_start_up_drops_out_of_the_difference() -> None:
    assert tool.per_unit(3_000_000, 3_000_000 + 500 * 2_200, 500) == 2_200
    with pytest.raises(ValueError, match="more units"):
        tool.per_unit(1, 2, 0)


def test_each_tree_and_case_is_measured_per_unit(fake_valgrind: None, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    other = tmp_path / "before"
    (other / "lcacc_ecu").mkdir(parents=True)
    assert tool.main(["--case", "controller", "--case", "s1", "--tree", str(other),
                      "--steps", "300"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4
    assert [line.split()[:5] for line in lines] == [
        ["controller", "7", "instructions", "per", "step"],
        ["controller", "7", "instructions", "per", "step"],
        ["s1", "5,000", "instructions", "per", "run"],
        ["s1", "5,000", "instructions", "per", "run"],
    ]
    assert all("x1.000" in line for line in lines)


@pytest.mark.parametrize(("argv", "hint"), [
    (["--steps", "100"], "more than 100"),
    (["--case", "nowhere"], "unknown case nowhere"),
    (["--tree", "/"], "not a checkout"),
    (["--jobs", "0"], "at least 1"),
])
def test_bad_options_exit_2_with_a_hint(fake_valgrind: None, argv: list[str], hint: str,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        tool.main(argv)
    assert exc.value.code == 2
    assert hint in capsys.readouterr().err


def test_without_valgrind_it_says_what_to_install(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(SystemExit) as exc:
        tool.main([])
    assert exc.value.code == 2
    assert "apt-get install valgrind" in capsys.readouterr().err
