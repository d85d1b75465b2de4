"""A node that dies: the ECU degrades to its safe state; the launcher names the dead node."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.bus.server import EmbeddedBus
from lcacc_ecu.can.contract import command_from, diagnostics_from, sync_decoder
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.core.types import Mode

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)


def _node(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


# Killing the plant leaves the in-process bus server's sender thread for that client with a
# BrokenPipeError inside python-can-remote: the expected consequence, not a failure.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_ecu_times_out_inputs_and_drops_throttle_when_the_plant_dies():
    with EmbeddedBus() as eb:
        bus = eb.local_bus()
        ecu = _node("lcacc_ecu", "ecu", "-i", "remote", "-c", eb.url, "--clock", "lockstep",
                    "--lockstep-timeout", "0.5")  # past it: safe state (default 10 s)
        plant = _node("hil", "plant", "s1", "-i", "remote", "-c", eb.url, "--clock", "lockstep")
        sup = Supervisor(["ECU_CMD", "ECU_STATUS", "ECU_DIAG"])
        decode_sync = sync_decoder()
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:  # let the loop run 10 s of simulated time
                msg = bus.recv(0.5)
                if msg is None:
                    continue
                sup.feed(msg, time.monotonic())
                sync = decode_sync(msg)
                if sync is not None and sync[1] >= 10.0:
                    break
            before = command_from(sup, time.monotonic())
            assert before.valid and before.mode in (Mode.CC, Mode.ACC, Mode.LCACC)
            plant.send_signal(signal.SIGKILL)
            killed = time.monotonic()
            fault_at = None
            while time.monotonic() < killed + 5.0:
                msg = bus.recv(0.2)
                if msg is None:
                    continue
                now = time.monotonic()
                sup.feed(msg, now)
                cmd = command_from(sup, now)
                if cmd.valid and cmd.mode == Mode.FAULT and fault_at is None:
                    fault_at = now
                    assert cmd.throttle_deg == 0.0
                    assert not cmd.inputs_valid
                if fault_at is not None and now - fault_at > 0.5:
                    break
            assert fault_at is not None, "ECU never reported FAULT after the plant died"
            # silence detection (0.5 s) + supervision timeout (2.5 cycles) + the 0.3 s hold of
            # docs/faults.md + one diag period: ~1.0 s; the rest is margin for a busy machine
            assert fault_at - killed < 2.5
            cmd = command_from(sup, time.monotonic())
            assert cmd.throttle_deg == 0.0 and cmd.brake_pressure_pa > 0.0  # FAULT brake ramp
            diag = diagnostics_from(sup, time.monotonic())
            assert diag.rejected["timeout"] > 0
            assert ecu.poll() is None  # degraded, still cycling
        finally:
            for p in (plant, ecu):
                if p.poll() is None:
                    p.terminate()
                p.wait(10)
            bus.shutdown()


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(x) for x in path.read_text().split()] if path.exists() else []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_launcher_names_a_dead_plant_and_leaves_no_orphan(tmp_path):
    launcher = subprocess.Popen(
        [sys.executable, "-m", "hil", "run", "s2", "--quiet", "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        plant = ecu = None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and plant is None:
            for child in _children(launcher.pid):
                cmdline = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
                if b"plant" in cmdline:
                    plant = child
                elif b"ecu" in cmdline:
                    ecu = child
            time.sleep(0.1)
        assert plant is not None and ecu is not None
        time.sleep(3.0)
        os.kill(plant, signal.SIGKILL)
        _, err = launcher.communicate(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 1
    assert "plant died (killed by SIGKILL)" in err
    time.sleep(0.5)
    assert not Path(f"/proc/{ecu}").exists() or \
        Path(f"/proc/{ecu}/status").read_text().find("State:\tZ") >= 0
