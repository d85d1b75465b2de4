"""Faults over a real bus between real processes: fault scenarios, 100k random frames at the
ECU, an ECU killed and restarted under the plant watchdog, live fault injection and a flood."""

from __future__ import annotations

import csv
import itertools
import json
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest
from node_procs import start_node, stop_nodes

from hil.bus.server import EmbeddedBus
from hil.third_node.injector import flood_plan
from lcacc_ecu.can import e2e
from lcacc_ecu.can.contract import ECU_CONSUMED, ECU_TRANSMITTED, message_id
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.supervision import WINDOW_ERRORS, WINDOW_FRAMES
from lcacc_ecu.core.params import Params

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)

FAULT_SCENARIOS = ("fault_tour", "fault_lo_lost", "fault_host_loss", "fault_camera_lost")


@pytest.fixture(scope="module")
def fault_runs(tmp_path_factory) -> dict[str, dict]:
    """The four fault scenarios, run concurrently (each its own bus and processes)."""
    root = tmp_path_factory.mktemp("faults")
    procs = {n: subprocess.Popen([sys.executable, "-m", "hil", "run", n, "--quiet", "--out",
                                  str(root / n)], stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True) for n in FAULT_SCENARIOS}
    for p in procs.values():
        p.wait(240)
    return {n: json.loads((root / n / "summary.json").read_text()) for n in FAULT_SCENARIOS}


@pytest.mark.parametrize("name", FAULT_SCENARIOS)
def test_fault_scenario_detected_and_degraded_as_documented(fault_runs, name: str) -> None:
    s = fault_runs[name]
    failed = [c for c in s["checks"] if not c["passed"]]
    assert s["completed"] and not failed, failed
    assert all(f["frames_affected"] > 0 for f in s["faults"]), s["faults"]
    # (no assertion on watchdog trips: four concurrent runs on a loaded machine can delay one
    # answer beyond the 0.3 s lock-step wait; the watchdog has its own test below)


def test_fault_tour_detects_every_kind_but_stuck(fault_runs) -> None:
    checks = {c["name"]: c["value"] for c in fault_runs["fault_tour"]["checks"]}
    kinds = [f["kind"] for f in fault_runs["fault_tour"]["faults"]]
    assert {f"detected_{k}" for k in kinds if k != "stuck"} <= set(checks)
    # the tour no longer spoofs: a spoof now locks out (docs/security.md, test_attacks_live.py)
    assert fault_runs["fault_tour"]["spoofed"]["count"] == 0


def test_host_loss_is_held_then_faults_then_recovers(fault_runs) -> None:
    modes = fault_runs["fault_host_loss"]["modes"]
    # engaged from the first row: it holds the status of the ECU's answer to step 0
    assert [m for _, m in modes] == ["ACC", "FAULT", "ACC"]
    p = Params().modes
    fault_at, back_at = modes[1][0], modes[2][0]
    # crc from 12.0 s: invalid at the first bad frame, held hold_cycles, then FAULT
    assert fault_at == pytest.approx(12.0 + p.hold_cycles * 0.05, abs=0.026)
    # good again at 14.0 s; 2 s of bad CRCs filled the E2E window (docs/security.md): valid
    # once fewer than WINDOW_ERRORS of the last WINDOW_FRAMES are bad, then
    # fault_recover_cycles good cycles (the first of them the cycle that clears the window)
    clear = WINDOW_FRAMES - WINDOW_ERRORS + 1  # good frames until the window clears
    assert back_at == pytest.approx(14.0 + (clear - 1 + p.fault_recover_cycles - 1) * 0.05,
                                    abs=0.026)


def _random_frame(rng: random.Random, messages: list) -> can.Message:
    """A frame on a consumed ID: random length/payload, or right length with a valid CRC and
    random signal bits (reaches the range and decode checks)."""
    m = rng.choice(messages)
    if rng.random() < 0.5:
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
    else:
        body = bytearray(rng.randrange(256) for _ in range(m.length))
        data = e2e.protect(bytes(body), m) if e2e.is_protected(m) else bytes(body)
    return can.Message(arbitration_id=m.frame_id, is_extended_id=False, data=data,
                       dlc=len(data))


def _received(stats: Path) -> int:
    """Frames the ECU had read at its last periodic stats flush (0 before the first)."""
    try:
        return json.loads(stats.read_text())["frames"]["received"]
    except (OSError, ValueError, KeyError):
        return 0


def test_ecu_keeps_cycling_and_within_limits_under_100k_random_frames(tmp_path) -> None:
    db = load_database()
    consumed = [db.get_message_by_name(n) for n in ECU_CONSUMED if n != "HIL_SYNC"]
    cmd = db.get_message_by_name("ECU_CMD")
    stats = tmp_path / "ecu.json"
    n_frames = 100_000
    with EmbeddedBus() as eb:
        tx, rx = eb.local_bus(), eb.local_bus()
        commands: list[dict] = []
        done = threading.Event()

        def listen() -> None:
            while not done.is_set():
                msg = rx.recv(0.1)
                if msg is not None and msg.arbitration_id == cmd.frame_id:
                    commands.append(cmd.decode(bytes(msg.data), decode_choices=False))

        listener = threading.Thread(target=listen, daemon=True)
        ecu = start_node("lcacc_ecu", "ecu", "-i", "remote", "-c", eb.url, "--stats-out",
                         str(stats), log=tmp_path / "ecu.log")
        try:
            listener.start()
            end = time.monotonic() + 30
            while not commands and time.monotonic() < end:  # the ECU is up
                time.sleep(0.05)
            assert commands, "the ECU never sent a command"
            rng = random.Random(8)
            for _ in range(n_frames):
                tx.send(_random_frame(rng, consumed))
            # still cycling after the flood: 20 more commands (1 s of cycles, by when the
            # backlog is drained); a generous deadline, since a loaded machine drains slowly
            before = len(commands)
            end = time.monotonic() + 30
            while len(commands) < before + 20 and time.monotonic() < end:
                time.sleep(0.05)
            assert len(commands) >= before + 20
            assert ecu.poll() is None
            # the whole flood reaches the ECU before it is stopped: on a loaded machine the
            # backlog outlasts those 20 cycles (97,669 of 100,000 read once); the periodic
            # --stats-out flush (every 2 s) says when all have been read
            end = time.monotonic() + 60
            while _received(stats) < n_frames and time.monotonic() < end:
                time.sleep(0.2)
        finally:
            stop_nodes(ecu)
            done.set()
            listener.join(2)
            tx.shutdown()
            rx.shutdown()
    s = json.loads(stats.read_text())
    log = (tmp_path / "ecu.log").read_text(errors="replace").splitlines()
    notes = [line for line in log if "WARNING" in line or "ERROR" in line or "bus" in line]
    # 97,669 of 100,000 twice in full-suite runs, never alone or under 3 busy loops: the
    # ECU's own account of its bus, to tell a lost connection from a slow drain next time
    assert s["frames"]["received"] >= n_frames, (s["frames"], notes[-15:])
    assert sum(s["rejected_by_kind"].values()) > 0.5 * n_frames
    v = Params().vehicle
    both = [c for c in commands if c["THROTTLE_ANGLE"] > 0 and c["BRAKE_PRESSURE"] > 0]
    beyond = [c for c in commands if not (0 <= c["THROTTLE_ANGLE"] <= v.throttle_max_deg
                                          and 0 <= c["BRAKE_PRESSURE"] <= v.brake_max_pa)]
    assert not both and not beyond
    print(f"\n100k fuzz: {s['frames']['received']} frames, rejected {s['rejected_by_kind']}, "
          f"{len(commands)} commands, {s['cycles']} cycles")


def _read_trace(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")  # see
# test_node_failures: the bus server's sender thread of a SIGKILLed client hits a broken pipe
def test_ecu_killed_and_restarted_trips_the_plant_watchdog_then_the_loop_resumes(tmp_path):
    result, trace = tmp_path / "plant.json", tmp_path / "trace.csv"
    with EmbeddedBus() as eb:
        join = ("-i", "remote", "-c", eb.url, "--clock", "lockstep")
        watch = eb.local_bus()
        ecu = start_node("lcacc_ecu", "ecu", *join)
        plant = start_node("hil", "plant", "fault_lo_lost", *join, "--result", str(result),
                           "--trace", str(trace), log=tmp_path / "plant.log")
        restarted = None
        try:
            sync = load_database().get_message_by_name("HIL_SYNC")
            end = time.monotonic() + 60
            sim = 0.0
            while sim < 3.0 and time.monotonic() < end:
                msg = watch.recv(0.5)
                if msg is not None and msg.arbitration_id == sync.frame_id:
                    sim = sync.decode(bytes(msg.data))["SIM_TIME"]
            assert sim >= 3.0
            ecu.send_signal(signal.SIGKILL)
            ecu.wait(5)
            restarted = start_node("lcacc_ecu", "ecu", *join)
            assert plant.wait(120) == 0
        finally:
            stop_nodes(*(p for p in (plant, ecu, restarted) if p is not None))
            watch.shutdown()
    wd = json.loads(result.read_text())["watchdog"]
    assert wd["trips"] >= 1 and wd["recoveries"] >= 1 and wd["steps_without_command"] >= 1
    assert 3.0 <= wd["first_trip_s"] <= 4.0
    rows = _read_trace(trace)
    tripped = [float(r["t_s"]) for r in rows if r["watchdog"] == "1"]
    # a row's truth shows what the previous step applied: after a tripped step, no throttle
    applied = [b["throttle_applied_deg"] for a, b in itertools.pairwise(rows)
               if a["watchdog"] == "1"]
    assert applied and all(float(x) == 0.0 for x in applied)
    after = [r for r in rows if float(r["t_s"]) > max(tripped) + 1.0]
    assert after and all(r["watchdog"] == "0" for r in after)
    assert {r["mode"] for r in after} & {"ACC", "CC"}  # the new ECU engaged again


def test_live_fault_injection_and_flood_reach_the_ecu(cli, tmp_path) -> None:
    result, stats = tmp_path / "plant.json", tmp_path / "ecu.json"
    with EmbeddedBus() as eb:
        join = ("-i", "remote", "-c", eb.url)
        ecu = start_node("lcacc_ecu", "ecu", *join, "--stats-out", str(stats))
        plant = start_node("hil", "plant", "cruise", *join, "--result", str(result))
        try:
            time.sleep(4.0)  # both up, ECU engaged
            proc = cli("inject", *join, "fault", "crc", "OBJ_RD", "--duration", "0.5")
            assert proc.returncode == 0, proc.stderr
            proc = cli("inject", *join, "flood", "5000", "--duration", "1", "--seed", "2")
            assert proc.returncode == 0 and "flooded 5000 frames" in proc.stderr, proc.stderr
            time.sleep(1.0)
        finally:
            stop_nodes(plant, ecu)
    plant_result = json.loads(result.read_text())
    (fault,) = plant_result["faults"]
    assert (fault["message"], fault["kind"], fault["duration_s"]) == ("OBJ_RD", "crc", 0.5)
    assert fault["frames_affected"] >= 8  # 0.5 s at 20 Hz, give or take a boundary frame
    ecu_stats = json.loads(stats.read_text())
    assert ecu_stats["rejected_by_message"]["OBJ_RD"]["crc"] >= 8
    # the flood is seeded: its frames on the ECU's own IDs are all reported as spoofed, its
    # frames on consumed IDs are (but for a 1/256 CRC fluke each) rejected; the receive
    # filter keeps every other ID away from the ECU
    plan = flood_plan(5000.0, 1.0, seed=2)
    own = {message_id(n) for n in ECU_TRANSMITTED}
    consumed = {message_id(n) for n in ECU_CONSUMED}
    n_own = sum(m.arbitration_id in own for _, m in plan)
    n_consumed = sum(m.arbitration_id in consumed for _, m in plan)
    assert n_own > 0 and ecu_stats["spoofed"]["count"] == n_own
    rejected = sum(ecu_stats["rejected_by_kind"].values())
    assert rejected >= ecu_stats["rejected_by_message"]["OBJ_RD"]["crc"] + n_consumed - 3
    assert ecu_stats["rejected_by_kind"]["unknown"] == 0
