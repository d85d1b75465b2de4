"""`lcacc ecu` alone on a bus of its own (`lcacc bus`), driven by a foreign peer (this test:
plain python-can frames from the s1 reference log, no HIL_SYNC, in real time), and the bus log
of that session replayed (`lcacc replay`, real-time path)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from hil.logs.replay import read_log
from lcacc_ecu.can.contract import ECU_CONSUMED, message_id

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden" / "s1.bus.log.gz"
PEER_S = 3.0


def test_ecu_alone_with_a_foreign_peer_and_the_session_replayed(cli, tmp_path):
    inputs = {message_id(n) for n in ECU_CONSUMED if n != "HIL_SYNC"}
    frames = [m for m in read_log(GOLDEN) if m.arbitration_id in inputs]
    log = tmp_path / "peer.asc"
    bus = subprocess.Popen([sys.executable, "-m", "hil", "bus", "--url-dir", str(tmp_path),
                            "--log", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    ecu = peer = None
    try:
        url = bus.stdout.readline().strip()
        assert url.startswith("ws://127.0.0.1:"), bus.stderr.read()
        assert (tmp_path / "bus.url").read_text().strip() == url
        ecu = subprocess.Popen([sys.executable, "-m", "lcacc_ecu", "ecu", "-i", "remote",
                                "-c", url], stderr=subprocess.DEVNULL)
        peer = can.Bus(interface="remote", channel=url)
        end = time.monotonic() + 30
        while time.monotonic() < end:  # the ECU is up when its first command arrives
            msg = peer.recv(0.5)
            if msg is not None and msg.arbitration_id == message_id("ECU_CMD"):
                break
        else:
            raise AssertionError("the ECU never sent a command")
        t0, first = time.monotonic(), frames[0].timestamp
        for m in frames:
            if m.timestamp - first > PEER_S:
                break
            time.sleep(max(0.0, m.timestamp - first - (time.monotonic() - t0)))
            peer.send(can.Message(arbitration_id=m.arbitration_id, data=m.data,
                                  is_extended_id=False))
    finally:
        if peer is not None:
            peer.shutdown()
        if ecu is not None:
            ecu.send_signal(signal.SIGTERM)
            ecu.wait(10)
        bus.send_signal(signal.SIGINT)
        assert bus.wait(10) == 0
    status = load_status(log)
    assert "ACC" in status  # the peer's frames engaged it
    proc = cli("replay", str(log), "--json")
    assert proc.returncode in (0, 1), proc.stderr
    out = json.loads(proc.stdout)
    assert out["lockstep"] is False
    assert out["cycles"] >= 20  # ~60 on a quiet machine; a loaded one skips deadlines
    assert out["commands_missing"] == 0
    assert out["commands_compared"] == 2 * out["cycles"]
    # how many are identical depends on the machine's load (hil/logs/replay.py: the log's
    # reception times are the logger's, not the ECU's): not asserted


def load_status(log: Path) -> set[str]:
    from lcacc_ecu.can.dbc import load_database

    st = load_database().get_message_by_name("ECU_STATUS")
    return {str(st.decode(bytes(m.data))["MODE"]) for m in read_log(log)
            if m.arbitration_id == st.frame_id}
