"""Live tools on a running bus: `lcacc inject` reaches the plant's driver, `monitor` decodes."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

from hil.bus.server import EmbeddedBus
from lcacc_ecu.can.supervision import Supervisor

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)


def _start(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)


def test_injected_set_speed_reaches_the_driver_inputs_on_the_bus(cli, tmp_path):
    result = tmp_path / "plant.json"
    with EmbeddedBus() as eb:
        bus = eb.local_bus()
        join = ("-i", "remote", "-c", eb.url)
        ecu = _start("lcacc_ecu", "ecu", *join)
        plant = _start("hil", "plant", "s1", *join, "--result", str(result))
        sup = Supervisor(["DRIVER_INPUTS"])
        try:
            def wait_set_speed_kmh(want: float, wait_s: float) -> float | None:
                """The DRIVER_INPUTS set speed once it reads ``want`` (or the last one read
                when ``wait_s`` runs out): a deadline, not a fixed window, since a loaded
                machine starts the nodes slowly."""
                end = time.monotonic() + wait_s
                value = None
                while time.monotonic() < end:
                    msg = bus.recv(0.2)
                    if msg is not None and sup.feed(msg, time.monotonic()):
                        value = sup.get("DRIVER_INPUTS", time.monotonic()).values["SET_SPEED"]
                        if abs(value * 3.6 - want) < 0.1:
                            break
                return None if value is None else value * 3.6

            # s1 keeps 80 km/h throughout
            assert wait_set_speed_kmh(80.0, 30.0) == pytest.approx(80.0, abs=0.1)
            proc = cli("inject", *join, "set-speed", "110")
            assert proc.returncode == 0, proc.stderr
            assert wait_set_speed_kmh(110.0, 10.0) == pytest.approx(110.0, abs=0.1)
            mon = cli("monitor", *join, "--duration", "1.2", "--interval", "1.0")
            assert mon.returncode == 0
            assert "DRIVER_INPUTS" in mon.stdout and "ECU_CMD" in mon.stdout
        finally:
            plant.send_signal(signal.SIGTERM)
            ecu.send_signal(signal.SIGTERM)
            plant.wait(10)
            ecu.wait(10)
            bus.shutdown()
    injections = json.loads(result.read_text())["injections"]
    # SI on the bus (HIL_INJECT.VALUE in m/s, 0.01 resolution): km/h only at the CLI
    assert [i[1] for i in injections] == ["set_speed"]
    assert injections[0][2] == pytest.approx(110 / 3.6, abs=0.005)


def test_send_puts_raw_frames_on_the_bus_at_the_period(cli):
    with EmbeddedBus() as eb:
        bus = eb.local_bus()
        try:
            proc = cli("send", "-i", "remote", "-c", eb.url, "123#DEADBEEF", "--count", "3",
                       "--period", "20")
            assert proc.returncode == 0, proc.stderr
            got = [bus.recv(2.0) for _ in range(3)]
        finally:
            bus.shutdown()
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x123, b"\xde\xad\xbe\xef")] * 3
    assert got[2].timestamp - got[0].timestamp >= 0.035  # two periods of 20 ms, on deadlines
    bad = cli("send", "-i", "remote", "-c", "ws://127.0.0.1:9/x", "12#00")
    assert bad.returncode == 2 and "3 hex digits" in bad.stderr
