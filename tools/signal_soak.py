"""Interrupt `lcacc run` repeatedly and check every run stops cleanly (issue 17).

For each repetition and each way of stopping (SIGINT/SIGTERM, once or twice, to the launcher
or to its whole process group) it starts a run, signals it mid-run, and checks: exit status
128 + signal, summary.json with completed false and interrupted set, every node gone within
3 s, no orphan. Prints one line per case and a total; exit 1 on any failure.

    python tools/signal_soak.py --repeat 20
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WAYS = [("launcher", "SIGINT", 1), ("launcher", "SIGTERM", 1), ("launcher", "SIGTERM", 2),
        ("group", "SIGINT", 1), ("group", "SIGTERM", 1), ("group", "SIGTERM", 2)]


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    try:
        return [int(x) for x in path.read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def interrupt_once(out: Path, target: str, sig_name: str, times: int,
                   scenario: str = "s2", max_stop_s: float = 3.0) -> str | None:
    """One interrupted run; returns a problem or None. ``max_stop_s``: the stop time this
    soak holds the launcher to (nodes SIGKILLed after STOP_TIMEOUT_S 2.5 s); the test suite
    passes a hang bound instead, since a loaded machine stretches every stop."""
    sig = getattr(signal, sig_name)
    proc = subprocess.Popen([sys.executable, "-m", "hil", "run", scenario, "-q", "--out",
                             str(out)], start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    nodes: list[int] = []
    end = time.monotonic() + 60
    while time.monotonic() < end and len(nodes) < 2:  # both nodes started ...
        nodes = _children(proc.pid)
        time.sleep(0.05)
    trace = next(out.parent.glob(f".{out.name}.partial-*/trace.csv"), None)
    while time.monotonic() < end and (trace is None or trace.stat().st_size < 20_000):
        time.sleep(0.05)  # ... and the run is under way
        trace = trace or next(out.parent.glob(f".{out.name}.partial-*/trace.csv"), None)
    sent = time.monotonic()
    for _ in range(times):
        if target == "group":
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        time.sleep(0.05)
    try:
        _, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return "launcher did not exit within 10 s"
    took = time.monotonic() - sent
    left = [n for n in nodes if _alive(n)]
    if left:
        for n in left:
            os.kill(n, signal.SIGKILL)
        return f"orphan node(s) {left}"
    if proc.returncode != 128 + sig:
        return f"exit {proc.returncode}, not {128 + sig}: {err.strip()[-300:]}"
    if took > max_stop_s:
        return f"took {took:.1f} s to stop"
    summary = json.loads((out / "summary.json").read_text())
    if summary["completed"] or summary["interrupted"] != sig_name or summary["passed"]:
        return f"summary says completed={summary['completed']} interrupted={summary['interrupted']}"
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args(argv)
    failures = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            for target, sig, times in WAYS:
                problem = interrupt_once(Path(tmp) / f"r{i}", target, sig, times)
                failures += problem is not None
                print(f"{i:3d} {target:8s} {sig} x{times}: {problem or 'ok'}", flush=True)
    total = args.repeat * len(WAYS)
    print(f"{total - failures}/{total} interrupted runs stopped cleanly")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
