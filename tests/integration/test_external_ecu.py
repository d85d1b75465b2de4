"""`lcacc run --ecu external`: the plant and the judge against whatever ECU is on the bus.

Two devices under test, each a process of its own on a bus of its own (`lcacc bus`): our ECU
started alone (`lcacc ecu`), and a foreign PID ACC written from the DBC alone
(tests/integration/foreign_acc.py). The judge must pass each for the right reasons and fail
each, by name and time, for the faults it is given.
"""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from node_procs import start_node, stop_nodes

from hil.trace import first_difference
from lcacc_ecu.diag.ecu import software_version

ROOT = Path(__file__).resolve().parents[2]
FOREIGN = Path(__file__).with_name("foreign_acc.py")
GOLDEN = ROOT / "tests" / "data" / "golden"

FOLLOW = """
name = "foreign_follow"
description = "A leader at 80 km/h 60 m ahead, H at 90 km/h set to 100 km/h: close in, follow."
duration_s = {duration}
step_s = 0.05
seed = 3

[road]
lanes = 2

[host]
lane = 0
speed_kmh = 90.0

[driver]
set_speed_kmh = 100.0
time_gap_s = 1.8

[[vehicles]]
name = "lo"
lane = 0
gap_m = 60.0
speed_kmh = 80.0

[[expectations]]
kind = "no_collision"

[[expectations]]
kind = "min_gap_m"
role = "lo"
ge_m = 20.0
"""


@pytest.fixture
def bus(tmp_path) -> Iterator[Path]:
    """`lcacc bus` on its own: the URL file both the device and the run join with."""
    proc = start_node("hil", "bus", "--url-dir", str(tmp_path), log=tmp_path / "bus.log")
    url_file = tmp_path / "bus.url"
    end = time.monotonic() + 30
    while not url_file.exists() and time.monotonic() < end and proc.poll() is None:
        time.sleep(0.05)
    assert url_file.exists(), (tmp_path / "bus.log").read_text()
    yield url_file
    stop_nodes(proc)


def foreign(url_file: Path, *flags: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, str(FOREIGN), "--dbc", str(ROOT / "dbc" / "lcacc.dbc"),
                             "-i", "remote", "--channel-file", str(url_file), *flags],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def run_external(cli, url_file: Path, scenario: str, out: Path, *extra: str):
    proc = cli("run", scenario, "--ecu", "external", "-i", "remote", "--channel-file",
               str(url_file), "--quiet", "--out", str(out), *extra)
    summary = json.loads((out / "summary.json").read_text())
    return proc, summary, {c["name"]: c for c in summary["checks"]}


def follow(tmp_path: Path, duration: float) -> str:
    path = tmp_path / "follow.toml"
    path.write_text(FOLLOW.format(duration=duration))
    return str(path)


def test_our_ecu_started_on_its_own_is_judged_as_an_external_device(cli, bus, tmp_path):
    ecu = start_node("lcacc_ecu", "ecu", "-i", "remote", "--channel-file", str(bus),
                     "--clock", "lockstep", "--state-dir", str(tmp_path),
                     log=tmp_path / "ecu.log")
    try:
        proc, s, checks = run_external(cli, bus, "s1", tmp_path / "out", "--clock", "lockstep")
    finally:
        stop_nodes(ecu)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # the same device, the same drive: the trace of our own two-process lock-step run
    want = gzip.decompress((GOLDEN / "s1.trace.csv.gz").read_bytes()).decode()
    diff = first_difference((tmp_path / "out" / "trace.csv").read_text(), want)
    assert diff is None, diff
    assert s["ecu"] == "external" and s["controller"] is None and s["passed"]
    for name in ("device.command_timeout", "device.e2e", "device.engaged"):
        assert checks[name]["passed"] and checks[name]["judged"], checks[name]
    assert not checks["device.cycle_time"]["judged"]  # lock-step: the plant set the pace
    ident = s["device"]["identification"]
    assert ident["answered"] and ident["software_version"] == software_version()
    assert ident["vin"] and ident["serial"]
    assert "device: vin " in proc.stdout and "[external ECU, product, lockstep]" in proc.stdout
    assert not (tmp_path / "out" / "ecu.log").exists()  # nothing of ours ran in the rig


def test_a_foreign_pid_acc_built_from_the_dbc_passes_when_it_drives_well(cli, bus, tmp_path):
    device = foreign(bus, "--lockstep")
    try:
        proc, s, checks = run_external(cli, bus, follow(tmp_path, 40.0), tmp_path / "out",
                                       "--clock", "lockstep")
    finally:
        stop_nodes(device)
    failed = [c["name"] for c in checks.values() if not c["passed"]]
    assert proc.returncode == 0 and s["passed"], failed
    # judged, not waved through: it followed, at its time gap, and engaged at once
    assert checks["time_gap.steady_actual"]["judged"]
    assert checks["comfort.a_des_std_steady_mps2"]["judged"]
    assert checks["device.engaged"]["value"] <= 0.1
    assert s["device"]["identification"]["answered"] is False  # it has no UDS server


def test_a_device_that_never_engages_fails_by_name(cli, bus, tmp_path):
    device = foreign(bus, "--lockstep", "--never-engage")
    try:
        proc, _, checks = run_external(cli, bus, follow(tmp_path, 6.0), tmp_path / "out",
                                       "--clock", "lockstep")
    finally:
        stop_nodes(device)
    assert proc.returncode == 1
    engaged = checks["device.engaged"]
    assert not engaged["passed"] and engaged["value"] is None and engaged["at_s"] == 0.0
    assert "FAIL device.engaged: the device never engaged" in proc.stdout
    assert checks["device.e2e"]["passed"] and checks["device.command_timeout"]["passed"]


def test_lock_step_with_a_device_that_does_not_answer_hil_sync_says_to_run_real_time(
        cli, bus, tmp_path):
    device = foreign(bus)  # its own 20 Hz: the step echo is never the plant's
    try:
        proc, s, _ = run_external(cli, bus, follow(tmp_path, 6.0), tmp_path / "out",
                                  "--clock", "lockstep")
    finally:
        stop_nodes(device)
    assert proc.returncode == 1 and not s["completed"]
    assert "answered none of the first 5 HIL_SYNC steps" in s["error"]
    assert "--clock realtime" in s["error"]


@pytest.mark.serial  # real time
def test_real_time_a_device_with_bad_crcs_then_silence_fails_each_at_its_time(
        cli, bus, tmp_path):
    device = foreign(bus, "--bad-crc-at", "2", "--silent-at", "5")
    try:
        proc, s, checks = run_external(cli, bus, follow(tmp_path, 7.0), tmp_path / "out")
    finally:
        stop_nodes(device)
    assert proc.returncode == 1 and s["clock"] == "realtime"
    e2e, timeout = checks["device.e2e"], checks["device.command_timeout"]
    assert not e2e["passed"] and e2e["value"] >= 15  # ~20 bad frames in its bad second
    assert 1.8 <= e2e["at_s"] <= 2.4, e2e
    assert "ECU_CMD crc" in e2e["what"]
    # the bad second left no valid command (one trip), then the silence (another)
    trips = s["watchdog"]["trips_s"]
    assert not timeout["passed"] and timeout["value"] == 2 and len(trips) == 2, timeout
    assert 2.2 <= trips[0] <= 2.8 and 5.2 <= trips[1] <= 5.8, trips
    assert timeout["at_s"] == trips[0]
    # its cadence was right while it sent: the rate is judged apart from the gaps
    cycle = checks["device.cycle_time"]
    assert cycle["judged"] and cycle["passed"], cycle
    assert checks["device.engaged"]["passed"]


def test_external_needs_a_shared_bus_and_none_of_our_ecus_options(cli, tmp_path):
    proc = cli("run", "s1", "--ecu", "external", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "needs a bus the device is on" in proc.stderr
    proc = cli("run", "s1", "--ecu", "external", "--controller", "acc", "-i", "socketcan",
               "-c", "vcan9", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "--controller" in proc.stderr
    assert not (tmp_path / "o").exists()
