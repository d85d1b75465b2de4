"""`lcacc run --hold`: the verdict is the scenario's, then the rig stays up for a tester (a UDS
read answered after the scenario) until SIGINT, which ends the hold without failing the run."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)


def test_the_rig_stays_up_after_the_scenario_for_a_uds_tester(tmp_path):
    out = tmp_path / "run"
    run = subprocess.Popen([sys.executable, "-m", "hil", "run", "s1", "--hold", "--quiet",
                            "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    try:
        line, end = "", time.monotonic() + 120
        while "the rig stays up" not in line and time.monotonic() < end:
            line = run.stderr.readline()
            assert line or run.poll() is None, "lcacc run ended before holding"
        assert "s1: scenario over at 35.0 s, PASSED" in line, line
        url_file = Path(re.search(r"--channel-file (\S+) read vin", line).group(1))
        time.sleep(1.0)  # well into the hold: the scenario's 35 s are long over
        diag = subprocess.run([sys.executable, "-m", "hil", "diag", "-i", "remote",
                               "--channel-file", str(url_file), "--json", "read", "vin"],
                              capture_output=True, text=True, timeout=60)
        assert diag.returncode == 0, diag.stderr
        assert "LCACC" in diag.stdout.upper()
        # SecurityAccess needs this run's secret (issue 25): the run folder's uds.key, 0600
        key = url_file.parent / "uds.key"
        assert key.stat().st_mode & 0o777 == 0o600
        tester = [sys.executable, "-m", "hil", "diag", "-i", "remote", "--channel-file",
                  str(url_file)]
        env = {k: v for k, v in os.environ.items() if k != "LCACC_UDS_SECRET"}
        bare = subprocess.run([*tester, "unlock"], capture_output=True, text=True, timeout=60,
                              env=env)
        assert bare.returncode == 2 and "secret" in bare.stderr
        unlocked = subprocess.run([*tester, "--uds-secret-file", str(key), "unlock"],
                                  capture_output=True, text=True, timeout=60, env=env)
        assert unlocked.returncode == 0, unlocked.stderr
        assert run.poll() is None  # still holding
    finally:
        run.send_signal(signal.SIGINT)
        stdout, stderr = run.communicate(timeout=60)
    assert run.returncode == 0, stdout + stderr  # the hold's end is no interruption
    assert "held " in stdout and "ended by SIGINT" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["passed"] and summary["interrupted"] is None
    assert summary["sim_time_s"] == 35.0  # judged on the scenario, not the hold
    assert summary["hold"]["held_s"] >= 1.0 and summary["hold"]["error"] is None
    with (out / "trace.csv").open() as f:
        last = list(csv.DictReader(f))[-1]
    assert float(last["t_s"]) < 35.0  # no rows from the hold
