"""Interruption is a result (issue 17): SIGINT/SIGTERM, once or twice, to the launcher or its
process group, stop every node with no orphan and leave an interrupted summary; a full disk is
exit 1 with "disk full". `tools/signal_soak.py --repeat 20` is the longer soak."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
from signal_soak import WAYS, interrupt_once

pytestmark = [pytest.mark.serial,  # timing-sensitive: run alone (Makefile)
              pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")]


@pytest.mark.parametrize(("target", "sig", "times"), WAYS,
                         ids=[f"{t}-{s}-x{n}" for t, s, n in WAYS])
def test_interrupted_run_stops_every_node_and_says_so(tmp_path, target, sig, times):
    # stops, not how fast: the 3 s stop time is the soak's to report (a timed assertion would
    # flake on a shared machine); 10 s still catches a node that never exits
    assert interrupt_once(tmp_path / "out", target, sig, times, max_stop_s=10.0) is None


def test_disk_full_is_exit_1_and_says_so(tmp_path):
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root to mount a small tmpfs")
    mnt = tmp_path / "small"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                          capture_output=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        proc = subprocess.run([sys.executable, "-m", "hil", "run", "s2", "-q", "--out",
                               str(mnt / "out")], capture_output=True, text=True, timeout=120,
                              check=False)
        assert "Traceback" not in proc.stderr, proc.stderr
        assert proc.returncode == 1, proc.stderr
        assert "disk full" in proc.stderr
        trace = next(mnt.glob("**/trace.csv"))
        data = trace.read_bytes()
        assert data.endswith(b"\r\n")  # whole rows only
        lines = data.splitlines()
        assert len(lines) > 1 and all(ln.count(b",") == lines[0].count(b",") for ln in lines)
        summary = next(mnt.glob("**/summary.json"), None)
        if summary is not None:
            assert json.loads(summary.read_text())["completed"] is False
        else:  # the verdict line never points at a summary that is not there
            assert "summary.json NOT WRITTEN" in proc.stdout + proc.stderr, proc.stdout
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("delay_s", [0.12, 0.3, 0.6])  # after the interpreter's own ~20 ms
def test_a_signal_during_start_up_exits_with_its_status_and_no_traceback(tmp_path, sig, delay_s):
    """Issue 25 item 7: a signal in the first ~0.4 s (the CLI still importing, before the run's
    own handler) left a KeyboardInterrupt traceback, click's "Aborted!" with status 1, or a
    process killed by SIGTERM. Now 130 / 143 with one line, as later in the run. (A signal in
    the interpreter's own first ~20 ms, before any of our code, is CPython's to report.)"""
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "hil", "run", "s1", "--quiet", "--no-report",
                             "--out", str(tmp_path / "out")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    time.sleep(delay_s)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + getattr(signal, sig), err
    assert "Traceback" not in err and "Aborted" not in err
