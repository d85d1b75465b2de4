"""The live panel without a browser: samples from frames (hand values), and a server that
serves one page and one websocket behind its secret, to its own origin only."""

from __future__ import annotations

import asyncio
import json
import uuid

import can
import pytest
import tornado.httpclient
import tornado.websocket

from hil.third_node.panel.model import PanelModel
from hil.third_node.panel.server import Panel
from lcacc_ecu.can.contract import Contract, message_id
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import DriverInputs, HostState, RadarObject, Role


def _step(c: Contract, step: int, v: float, lo_gap: float, lo_rel: float) -> list[can.Message]:
    """One plant step's frames: sensors first, then the sync (as the plant sends them)."""
    return [c.encode_host(HostState(True, 0.0, v, 0.1, 2000.0, 6)),
            c.encode_driver(DriverInputs(True, 0.0, acc_main=True, set_speed_mps=30.0,
                                         time_gap_s=1.5)),
            c.encode_radar(Role.LO, RadarObject(True, True, 0.0, lo_gap, lo_rel)),
            c.encode_radar(Role.RO, RadarObject()),  # nobody there
            c.encode_sync(step, 0.05 * step)]


def test_each_step_is_one_sample_at_its_simulated_time_with_eq_11_distances():
    model, c = PanelModel(Params()), Contract()
    for k in range(3):
        for msg in _step(c, k, 25.0, 40.0 - k, -2.0):
            model.on_message_received(msg)
    first, rows = model.since(0)
    assert first == 0 and [r["seq"] for r in rows] == [0, 1, 2]
    assert [r["t_s"] for r in rows] == pytest.approx([0.0, 0.05, 0.10])
    r = rows[2]
    assert r["v_host_kmh"] == pytest.approx(90.0) and r["gap_lo_m"] == pytest.approx(38.0)
    assert r["v_lo_kmh"] == pytest.approx(82.8)  # (25 - 2) m/s
    # eq. 11, Table II CSVA means: max(1.41 s x 25 m/s, 8.41 s x 2 m/s) = 35.25 m
    assert r["safe_lo_m"] == pytest.approx(35.25)
    assert r["gap_ro_m"] is None and r["safe_ro_m"] is None  # absent: a gap in the line
    assert r["set_speed_kmh"] == pytest.approx(108.0) and r["acc_main"] == 1
    assert model.since(2)[1] == [rows[2]] and model.since(3)[1] == []


def test_without_a_rig_clock_each_host_state_is_a_sample_on_wall_time():
    t = [0.0]

    def clock() -> float:
        return t[0]

    model, c = PanelModel(Params(), now=clock), Contract()
    for k in range(3):
        t[0] = 0.05 * k
        model.on_message_received(c.encode_host(HostState(True, 0.0, 20.0)))
    _, rows = model.since(0)
    # each beat once the next shows that no sync came after it, at its own time
    assert [(r["seq"], r["t_s"]) for r in rows] == [(0, 0.0), (1, 0.05)]


@pytest.fixture
def panel():
    channel = f"panel-test-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    peer = can.Bus(interface="virtual", channel=channel)
    p = Panel(bus, "test", Params()).start()
    yield p, peer
    p.close()
    bus.shutdown()
    peer.shutdown()


def _get(url: str) -> tornado.httpclient.HTTPResponse:
    async def go():
        return await tornado.httpclient.AsyncHTTPClient().fetch(url, raise_error=False)
    return asyncio.run(go())


def test_only_the_page_behind_the_secret_is_served(panel):
    p, _ = panel
    ok = _get(p.url)
    assert ok.code == 200 and b"Bokeh" in ok.body and b"turn-left" in ok.body
    assert "connect-src 'self'" in ok.headers["Content-Security-Policy"]
    base = f"http://127.0.0.1:{p.port}"
    # the secret with its last character changed (to another one: a secret ending in "x"
    # with "x" put back was the page itself, 1 run in 64)
    wrong = p.secret[:-1] + ("y" if p.secret.endswith("x") else "x")
    for path in ("/", f"/{wrong}/", "/favicon.ico", f"/{p.secret}/../etc/passwd",
                 f"/{p.secret}/static/x.js"):
        assert _get(base + path).code == 404, path


async def _ws(url: str, origin: str, *commands: dict) -> list[dict]:
    req = tornado.httpclient.HTTPRequest(url.replace("http", "ws") + "ws",
                                         headers={"Origin": origin})
    conn = await tornado.websocket.websocket_connect(req)
    replies = []
    for cmd in commands:
        await conn.write_message(json.dumps(cmd))
        replies.append(json.loads(await asyncio.wait_for(conn.read_message(), 5)))
    conn.close()
    return replies


def test_a_foreign_origin_cannot_open_the_websocket(panel):
    p, _ = panel
    with pytest.raises(tornado.httpclient.HTTPClientError) as err:
        asyncio.run(_ws(p.url, "http://evil.example", {"type": "from", "seq": 0}))
    assert err.value.code == 403


def test_controls_become_hil_inject_frames_and_bad_commands_are_refused(panel):
    p, peer = panel
    replies = asyncio.run(_ws(
        p.url, p.origin,
        {"type": "inject", "what": "turn-signal", "value": "left"},
        {"type": "inject", "what": "set-speed", "value": "900"},
        {"type": "fault", "kind": "drop", "message": "OBJ_LO", "duration": 2},
        {"type": "reboot"}, {"type": "inject", "what": "shell", "value": "rm"}))
    assert replies[0] == {"type": "ack", "text": "sent: turn-signal left"}
    assert replies[1]["type"] == "error" and "km/h" in replies[1]["text"]
    assert replies[2]["type"] == "ack"
    assert replies[3]["type"] == "error" and replies[4]["type"] == "error"
    frames = []
    while (msg := peer.recv(0.5)) is not None:
        frames.append(msg)
    assert [m.arbitration_id for m in frames] == [message_id("HIL_INJECT")] * 2
    assert p.injected == 2
