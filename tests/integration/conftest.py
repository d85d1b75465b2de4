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


@pytest.fixture(scope="session", autouse=True)
def _private_ecu_state(tmp_path_factory):
    """ECUs started without --state-dir keep their DTC memory in $XDG_STATE_HOME/lcacc: point
    it at a temporary folder, so tests neither share one nor touch the user's."""
    import os

    old = os.environ.get("XDG_STATE_HOME")
    os.environ["XDG_STATE_HOME"] = str(tmp_path_factory.mktemp("xdg-state"))
    yield
    if old is None:
        os.environ.pop("XDG_STATE_HOME", None)
    else:
        os.environ["XDG_STATE_HOME"] = old
