"""The bus server goes away under a running ECU: safe state, reconnect, never a traceback.

Against python-can-remote's own stock server (``python -m can_remote``), as a user who shares a
bus that way would run it, and against the rig's embedded server. Before the fix an ECU that
was stopped while its bus was still gone died with ``AttributeError: '_NoBus' object has no
attribute 'shutdown'`` (reported as an internal error).
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from node_procs import start_node, stop_nodes

# The stock server's handler threads end with a BrokenPipe when their client vanishes.
pytestmark = [pytest.mark.serial,  # timing-sensitive: run alone (Makefile)
              pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stock_server(port: int, log: Path) -> subprocess.Popen[bytes]:
    """python-can-remote's own server on loopback, serving a virtual channel."""
    with log.open("ab") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", f"loss-{port}",
             "-H", "127.0.0.1", "-p", str(port)], stdout=out, stderr=subprocess.STDOUT)


def _wait_for(log: Path, text: str, timeout_s: float = 30.0, count: int = 1) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log.exists() and log.read_text(errors="replace").count(text) >= count:
            return
        time.sleep(0.05)
    pytest.fail(f"{text!r} not seen {count}x within {timeout_s} s; log:\n"
                f"{log.read_text(errors='replace')[-2000:] if log.exists() else '(none)'}")


def _ecu(url: str, tmp: Path) -> tuple[subprocess.Popen[bytes], Path, Path]:
    log, stats = tmp / "ecu.log", tmp / "ecu_stats.json"
    proc = start_node("lcacc_ecu", "ecu", "-i", "remote", "-c", url, "--clock", "realtime",
                      "--state-dir", str(tmp / "state"), "--stats-out", str(stats), log=log)
    return proc, log, stats


def _assert_clean_exit(proc: subprocess.Popen[bytes], log: Path) -> None:
    proc.send_signal(signal.SIGINT)
    code = proc.wait(15)
    text = log.read_text(errors="replace")
    assert "Traceback" not in text and "internal error" not in text, text[-3000:]
    assert code in (0, 130), f"exit {code}:\n{text[-2000:]}"


@pytest.fixture
def procs() -> Iterator[list[subprocess.Popen[bytes]]]:
    running: list[subprocess.Popen[bytes]] = []
    yield running
    stop_nodes(*running)


def test_stock_server_goes_away_and_comes_back(tmp_path: Path, procs) -> None:
    port = _free_port()
    server = _stock_server(port, tmp_path / "server.log")
    procs.append(server)
    time.sleep(1.0)  # the server binds its port
    ecu, log, stats = _ecu(f"ws://127.0.0.1:{port}/", tmp_path)
    procs.append(ecu)
    _wait_for(log, "ecu: lcacc on")
    time.sleep(1.0)  # cycling on the bus
    server.kill()
    server.wait(10)
    _wait_for(log, "bus lost")
    time.sleep(1.0)  # offline: the ECU cycles its safe state, retrying with backoff
    assert ecu.poll() is None, log.read_text()
    procs.append(_stock_server(port, tmp_path / "server.log"))
    _wait_for(log, "bus reconnected")
    time.sleep(0.5)
    _assert_clean_exit(ecu, log)
    doc = json.loads(stats.read_text())
    assert doc["bus"]["losses"] >= 1 and doc["bus"]["reconnects"] >= 1
    assert doc["bus"]["offline_cycles"] > 0


def test_stopped_while_the_stock_server_is_still_gone(tmp_path: Path, procs) -> None:
    port = _free_port()
    server = _stock_server(port, tmp_path / "server.log")
    procs.append(server)
    time.sleep(1.0)
    ecu, log, stats = _ecu(f"ws://127.0.0.1:{port}/", tmp_path)
    procs.append(ecu)
    _wait_for(log, "ecu: lcacc on")
    server.kill()
    server.wait(10)
    _wait_for(log, "bus lost")
    time.sleep(0.5)
    _assert_clean_exit(ecu, log)  # the '_NoBus' AttributeError was here
    doc = json.loads(stats.read_text())
    assert doc["bus"]["losses"] >= 1 and doc["bus"]["reconnects"] == 0


def test_embedded_server_killed_under_the_ecu(tmp_path: Path, procs) -> None:
    """`lcacc bus` (the rig's hardened server in its own process) killed: the ECU's
    connection dies with it."""
    bus = start_node("hil", "bus", "--url-dir", str(tmp_path), log=tmp_path / "bus.log")
    procs.append(bus)
    url_file = tmp_path / "bus.url"
    deadline = time.monotonic() + 30
    while not (url_file.exists() and url_file.read_text().strip()):
        assert time.monotonic() < deadline and bus.poll() is None, "lcacc bus did not start"
        time.sleep(0.05)
    ecu, log, stats = _ecu(url_file.read_text().strip(), tmp_path)
    procs.append(ecu)
    _wait_for(log, "ecu: lcacc on")
    time.sleep(0.5)
    bus.kill()
    bus.wait(10)
    _wait_for(log, "bus lost")
    time.sleep(0.5)
    assert ecu.poll() is None, log.read_text()
    _assert_clean_exit(ecu, log)
    assert json.loads(stats.read_text())["bus"]["losses"] >= 1
