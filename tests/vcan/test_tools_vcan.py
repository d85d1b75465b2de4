"""The panel and an external ECU on a real SocketCAN vcan0 (the path an adapter takes).

- `lcacc run s1 --panel` on vcan0: a websocket client (the page's protocol) gets every sample
  of the run, numbered without a gap.
- `lcacc ecu` started on its own on vcan0 and judged with `lcacc run --ecu external`: the same
  trace as our own lock-step run on the embedded bus (the golden s1).
"""

from __future__ import annotations

import asyncio
import csv
import gzip
import json
import subprocess
import sys
from pathlib import Path

import tornado.httpclient
import tornado.websocket

from hil.trace import first_difference

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden"


async def _collect(url: str) -> list[dict]:
    origin = url.split("/", 3)
    req = tornado.httpclient.HTTPRequest(url.replace("http", "ws") + "ws",
                                         headers={"Origin": f"{origin[0]}//{origin[2]}"})
    conn = await tornado.websocket.websocket_connect(req)
    await conn.write_message(json.dumps({"type": "from", "seq": 0}))
    rows: list[dict] = []
    while (text := await asyncio.wait_for(conn.read_message(), 120)) is not None:
        msg = json.loads(text)
        if msg["type"] == "samples":
            rows += msg["rows"]
    return rows


def test_the_panel_on_vcan0_gets_every_sample_of_a_run(tmp_path, vcan0):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "hil", "run", "s1", "-i", "socketcan", "-c",
                             vcan0, "--panel", "--quiet", "--no-report", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        while not line.startswith("panel: "):
            line = proc.stderr.readline()
            assert line or proc.poll() is None, "no panel URL"
        samples = asyncio.run(_collect(line.split(" ", 1)[1].strip()))
        proc.wait(180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, proc.stderr.read()
    rows = list(csv.DictReader((out / "trace.csv").open()))
    seqs = [s["seq"] for s in samples]
    assert seqs == list(range(len(seqs)))  # in order, none missing
    assert len(samples) >= len(rows) - 2  # one per plant step
    last = len(samples) - 1
    assert abs(samples[last]["t_s"] - float(rows[last]["t_s"])) < 2e-3  # on simulated time


def test_our_ecu_on_vcan0_judged_as_an_external_device(tmp_path, vcan0):
    ecu = subprocess.Popen([sys.executable, "-m", "lcacc_ecu", "ecu", "-i", "socketcan", "-c",
                            vcan0, "--clock", "lockstep", "--state-dir", str(tmp_path)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        proc = subprocess.run([sys.executable, "-m", "hil", "run", "s1", "--ecu", "external",
                               "--clock", "lockstep", "-i", "socketcan", "-c", vcan0,
                               "--quiet", "--no-report", "--out", str(tmp_path / "out")],
                              capture_output=True, text=True, timeout=300, check=False)
    finally:
        ecu.terminate()
        ecu.wait(10)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    want = gzip.decompress((GOLDEN / "s1.trace.csv.gz").read_bytes()).decode()
    got = (tmp_path / "out" / "trace.csv").read_text()
    assert first_difference(got, want) is None
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["device"]["identification"]["answered"]
    assert all(c["passed"] for c in summary["checks"] if c["name"].startswith("device."))
