"""Integration tests: the ECU and the plant as separate OS processes on a real bus."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def lcacc(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    """Run the `lcacc` CLI as a user would (same interpreter, separate process)."""
    return subprocess.run([sys.executable, "-m", "hil", *args], capture_output=True, text=True,
                          timeout=timeout, check=False)


@pytest.fixture(scope="session")
def cli():
    """The `lcacc` command as a function: cli("run", "s1", ...) -> CompletedProcess."""
    return lcacc


@pytest.fixture(scope="session")
def run_scenario(tmp_path_factory):
    """Run a scenario once per session and share the result: (completed process, summary, dir)."""
    cache: dict[tuple[str, ...], tuple[subprocess.CompletedProcess[str], dict, Path]] = {}

    def _run(name: str, *extra: str):
        key = (name, *extra)
        if key not in cache:
            out = tmp_path_factory.mktemp(name)
            proc = lcacc("run", name, "--quiet", "--out", str(out), *extra)
            summary = json.loads((out / "summary.json").read_text())
            cache[key] = (proc, summary, out)
        return cache[key]

    return _run
