"""Start and stop the rig's nodes as OS processes, for the tests that drive them by hand."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path


def start_node(*args: str, log: Path | None = None) -> subprocess.Popen[bytes]:
    """``python -m ARGS`` (e.g. ``lcacc_ecu ecu ...``), its output into ``log`` if given."""
    out = log.open("wb") if log is not None else subprocess.DEVNULL
    return subprocess.Popen([sys.executable, "-m", *args], stdout=out, stderr=subprocess.STDOUT)


def stop_nodes(*procs: subprocess.Popen[bytes], timeout_s: float = 10.0) -> None:
    """SIGTERM every process still running, then wait; SIGKILL what outlives ``timeout_s``."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
