"""`lcacc run --secoc`: authenticated frames on CAN FD between the two node processes.

The secured run drives exactly as the classic one (the golden trace), its log replays only
with its key, and a consistent forgery with the real sender silenced (issue 25, defect 6:
undetectable in the classic 8-byte contract) is dropped frame by frame: the ECU sees the loss
of its leader input, not the fake leader, and the car stops behind the real one.
"""

from __future__ import annotations

import gzip
import importlib.util
import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from hil.trace import first_difference

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "tests" / "data" / "golden"

_spec = importlib.util.spec_from_file_location("attack_bench", REPO / "tools" / "attack_bench.py")
assert _spec is not None and _spec.loader is not None
attack_bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(attack_bench)


@pytest.fixture(scope="module")
def secured_s1(tmp_path_factory):
    out = tmp_path_factory.mktemp("s1-secoc")
    proc = subprocess.run([sys.executable, "-m", "hil", "run", "s1", "--secoc", "--quiet",
                           "--no-report", "--out", str(out)], capture_output=True, text=True,
                          timeout=240, check=False)
    return proc, json.loads((out / "summary.json").read_text()), out


def test_a_secured_run_drives_as_the_golden_classic_run_and_rejects_nothing(secured_s1):
    proc, summary, out = secured_s1
    assert proc.returncode == 0, proc.stderr
    want = gzip.decompress((GOLDEN / "s1.trace.csv.gz").read_bytes()).decode()
    assert first_difference((out / "trace.csv").read_text(), want) is None
    for node in ("ecu", "plant"):
        assert summary["security"]["secoc"][node]["rejected"] == {"auth": 0, "freshness": 0}
    assert stat.S_IMODE((out / "secoc.key").stat().st_mode) == 0o600
    assert "SecOC" in (out / "ecu.log").read_text()


def test_the_secured_log_replays_with_its_key_and_is_refused_without_it(secured_s1, cli):
    _, _, out = secured_s1
    log = str(out / "bus.blf")
    refused = cli("replay", log)
    assert refused.returncode == 2 and "LCACC_SECOC_KEY" in refused.stderr
    env = {**os.environ, "LCACC_SECOC_KEY": (out / "secoc.key").read_text().strip()}
    ok = subprocess.run([sys.executable, "-m", "hil", "replay", log], capture_output=True,
                        text=True, timeout=240, check=False, env=env)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "1400/1400 commands identical" in ok.stdout
    wrong = subprocess.run([sys.executable, "-m", "hil", "replay", log], capture_output=True,
                           text=True, timeout=240, check=False,
                           env={**env, "LCACC_SECOC_KEY": "ab" * 16})
    assert wrong.returncode == 2 and "not this log's run's key" in wrong.stderr


def test_a_bad_key_in_the_environment_is_a_one_line_error(cli, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hil", "monitor", "-i", "virtual", "-c", "x",
                           "--duration", "0.1"], capture_output=True, text=True, timeout=60,
                          check=False, env={**os.environ, "LCACC_SECOC_KEY": "123"})
    assert proc.returncode == 2
    assert "LCACC_SECOC_KEY" in proc.stderr and "Traceback" not in proc.stderr


def test_on_classic_frames_the_same_forgery_is_accepted_and_ends_in_a_collision(tmp_path):
    """The defect as it stands on the default contract (docs/security.md, Limits): the fake
    leader is taken for the real one, which brakes unseen."""
    r = attack_bench.bench("forge", tmp_path / "forge", duration=attack_bench.AT_S + 4.0 + 4.0,
                           attack_s=4.0, secured=False)
    assert r["error"] is None and r["frames"] > 0
    assert r["collision"]


def test_a_consistent_forgery_with_the_sender_silenced_is_dropped_and_the_car_stops(tmp_path):
    r = attack_bench.bench("forge", tmp_path / "forge", duration=attack_bench.AT_S + 4.0 + 4.0,
                           attack_s=4.0, secured=True)
    assert r["error"] is None
    assert r["frames"] > 0 and r["secoc_rejected"]["auth"] == r["frames"]  # every forged frame
    assert r["secoc_rejected"]["freshness"] == 0
    assert r["detected_after_s"]["input_invalid"] <= 0.25  # the leader's input times out
    assert not r["collision"]
    assert r["recovered_after_s"] is not None  # the real leader is seen again after the attack
