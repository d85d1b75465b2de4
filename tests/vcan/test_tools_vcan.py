"""The live panel on a real SocketCAN vcan0 (the path an adapter takes): `lcacc run s1 --panel`
on vcan0, and a websocket client speaking the page's protocol gets every sample of the run,
numbered without a gap. (`--ecu external` is bus-agnostic: tests/integration/test_external_ecu.py
judges a separate ECU process on a bus of its own.)"""

from __future__ import annotations

import asyncio
import csv
import json
import subprocess
import sys

import tornado.httpclient
import tornado.websocket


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
