"""Issue 16 attacks, refused or detected at the unit level (loopback only, no timed asserts)."""

from __future__ import annotations

import http.client
import os
import stat

import can
import pytest

from hil.bus.server import EmbeddedBus
from hil.rig.cmd_guard import CommandGuard
from lcacc_ecu import guard
from lcacc_ecu.can.codec import Encoder, message_specs
from lcacc_ecu.can.contract import Contract, SyncGuard
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.core.types import HostState, Inputs, ObjectTrack, RadarObject, Role, Source

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)


@pytest.fixture
def bus_server():
    with EmbeddedBus() as eb:
        yield eb


def _get(eb: EmbeddedBus, path: str, **headers: str) -> int:
    conn = http.client.HTTPConnection("127.0.0.1", eb.port, timeout=5)
    conn.request("GET", path, headers=headers)
    res = conn.getresponse()
    body = res.read()
    assert body == b""  # nothing but the status, ever
    return res.status


def test_no_file_serving_by_path_traversal_or_otherwise(bus_server) -> None:
    for path in ("/../../../../etc/hostname", "/proc/self/environ", "/", "/index.html",
                 "/..%2f..%2fetc/passwd"):
        assert _get(bus_server, path) == 404


def test_websocket_only_on_the_secret_path_and_never_with_an_origin(bus_server) -> None:
    ws = {"Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Key": "dGhlIHNhbXBsZQ=="}
    secret = bus_server.url.split(str(bus_server.port), 1)[1]
    assert len(secret) > 1 + 128 // 6  # >= 128 bits of token_urlsafe
    assert _get(bus_server, "/", **ws) == 404  # missing token
    wrong = secret[:-1] + ("y" if secret[-1] == "x" else "x")  # differs in its last character
    assert _get(bus_server, wrong, **ws) == 404  # wrong token
    assert _get(bus_server, secret, Origin="http://evil.example", **ws) == 403
    with pytest.raises(Exception):  # noqa: B017 (the client asserts on the status)
        can.Bus(interface="remote", channel=f"ws://127.0.0.1:{bus_server.port}/")
    bus = can.Bus(interface="remote", channel=bus_server.url)
    bus.shutdown()


def test_server_side_periodic_tasks_are_refused(bus_server) -> None:
    a = can.Bus(interface="remote", channel=bus_server.url)
    b = can.Bus(interface="remote", channel=bus_server.url)
    try:
        a.send_periodic(can.Message(arbitration_id=0x130, data=bytes(8), is_extended_id=False),
                        0.001, duration=0.2)
        with pytest.raises(Exception, match="refused"):
            for _ in range(20):
                a.recv(0.1)
        assert b.recv(0.3) is None  # nothing flooded the bus for the client
        assert bus_server.stats["refused_events"] == 1
    finally:
        a.shutdown()
        b.shutdown()


def test_client_cap() -> None:
    with EmbeddedBus(max_clients=2) as eb:
        buses = [can.Bus(interface="remote", channel=eb.url) for _ in range(2)]
        with pytest.raises(Exception):  # noqa: B017
            can.Bus(interface="remote", channel=eb.url)
        assert eb.stats["refused_full"] == 1
        for b in buses:
            b.shutdown()


def test_url_file_is_private(tmp_path, bus_server) -> None:
    path = bus_server.write_url(tmp_path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert path.read_text().strip() == bus_server.url


def test_replay_in_counter_order_interleaved_trips_the_e2e_window() -> None:
    sup = Supervisor(["OBJ_LO"])
    real, old = Contract(), Contract()
    recorded = [old.encode_track(Role.LO, ObjectTrack(True, True, 0, 40.0, 0.0, 25.0))[0]
                for _ in range(40)]
    real_frames = [real.encode_track(Role.LO, ObjectTrack(True, True, 0, 30.0, -3.0, 22.0))[0]
                   for _ in range(40)]
    t = 0.0
    for k in range(20):  # both streams in counter order; the replay offset by 7 counts
        sup.feed(real_frames[k], t)
        sup.feed(recorded[(k + 7) % 40], t + 0.01)
        t += 0.05
    assert sup.e2e_trips["OBJ_LO"] >= 1 and not sup.valid("OBJ_LO", t)


def test_isolated_errors_do_not_trip_the_window() -> None:
    sup, c = Supervisor(["HOST_STATE"]), Contract()
    t = 0.0
    for k in range(40):
        f = c.encode_host(HostState(True, 0, 25.0, 0.0, 2000.0, 5))
        if k in (10, 25):  # two isolated corrupted frames, 0.75 s apart
            f = can.Message(arbitration_id=f.arbitration_id, data=bytes([f.data[0] ^ 1,
                            *f.data[1:]]), is_extended_id=False)
        sup.feed(f, t)
        t += 0.05
    assert sup.e2e_trips["HOST_STATE"] == 0 and sup.valid("HOST_STATE", t)


def test_forged_sync_is_ignored_and_a_sequence_resyncs_only_once_the_master_is_silent() -> None:
    wall = [0.0]
    guard_, c = SyncGuard(now=lambda: wall[0]), Contract()
    assert guard_(c.encode_sync(0, 0.0)) == (0, 0.0)
    assert guard_(c.encode_sync(1, 0.05)) == (1, 0.05)
    forged = Contract()  # a CRC-valid forgery with a jump in time
    assert guard_(forged.encode_sync(500, 400.0)) is None
    no_crc = c.encode_sync(2, 0.1)
    tampered = can.Message(arbitration_id=no_crc.arbitration_id, is_extended_id=False,
                           data=bytes([no_crc.data[0] ^ 0x55, *no_crc.data[1:]]))
    assert guard_(tampered) is None
    assert guard_(c.encode_sync(2, 0.1)) == (2, 0.1)
    assert guard_(c.encode_sync(2, 0.1)) is None  # repeated step
    assert guard_.ignored == 3
    forgeries = [guard_(forged.encode_sync(k, k * 0.05)) for k in (100, 101, 102, 103)]
    assert forgeries == [None] * 4  # in sequence among themselves, but the master is alive
    wall[0] = 1.0  # the master fell silent (restarted): a new sequence is followed
    restart = [guard_(c.encode_sync(k, k * 0.05)) for k in (200, 201, 202)]
    assert restart[:2] == [None, None] and restart[2] == (202, pytest.approx(10.1))


def _inputs(t: float, v_host: float, gap: float, rel: float, v_lead: float, a_lead: float):
    lo = ObjectTrack(True, True, 0.0, gap, rel, v_lead, a_lead, object_id=1)
    return Inputs(t_s=t, host=HostState(True, 0.0, v_host, 0.0, 2000.0, 5), lo=lo)


def test_forged_but_valid_track_is_implausible_relative_speed() -> None:
    p = guard.Plausibility()
    for k in range(30):  # radar says closing at 8 m/s, V2V says the leader drives our speed
        p.update(_inputs(k * 0.05, 22.0, 40.0 - 0.4 * k, -8.0, 22.0, 0.0), k * 0.05,
                 {Role.LO: True})
    assert p.flags(Role.LO) & guard.Implausible.REL
    assert not p.apply(_inputs(2.0, 22.0, 30.0, -8.0, 22.0, 0.0)).lo.valid


def test_consistent_track_stays_plausible_and_gap_or_accel_lies_are_caught() -> None:
    ok, gap_lie, acc_lie = guard.Plausibility(), guard.Plausibility(), guard.Plausibility()
    for k in range(40):
        t = k * 0.05
        v_l = 20.0 - 1.0 * t  # leader braking at 1 m/s^2, host at 22 m/s
        gap = 40.0 + (v_l - 22.0) * t
        ok.update(_inputs(t, 22.0, gap, v_l - 22.0, v_l, -1.0), t, {Role.LO: True})
        gap_lie.update(_inputs(t, 22.0, 40.0, v_l - 22.0, v_l, -1.0), t, {Role.LO: True})
        acc_lie.update(_inputs(t, 22.0, gap, v_l - 22.0, v_l, 3.0), t, {Role.LO: True})
    assert not ok.flags(Role.LO)
    assert gap_lie.flags(Role.LO) & guard.Implausible.GAP_RATE
    assert acc_lie.flags(Role.LO) & guard.Implausible.ACCEL


def test_stuck_payload_while_the_gap_must_move_is_implausible() -> None:
    p, c = guard.Plausibility(), Contract()
    frame = c.encode_track(Role.LO, ObjectTrack(True, True, 0, 40.0, -2.0, 20.0))[0]
    for k in range(25):
        p.payload(Role.LO, bytes(frame.data))
        p.update(_inputs(k * 0.05, 22.0, 40.0, -2.0, 20.0, 0.0), k * 0.05, {Role.LO: True})
    assert p.flags(Role.LO) & guard.Implausible.STUCK


def test_a_v2v_only_track_is_not_stuck_on_the_radars_constant_no_object_frame() -> None:
    """Issue 30: a leader 230 m ahead (beyond the front radar) known by V2V, closing at 3 m/s:
    the radar's OBJ_LO says "no object" every frame, identical bytes by design. STUCK read
    that as a frozen sensor and threw the leader away."""
    p, c = guard.Plausibility(), Contract()
    nobody = c.encode_radar(Role.LO, RadarObject())
    for k in range(60):
        t = k * 0.05
        p.payload(Role.LO, bytes(nobody.data))
        lo = ObjectTrack(True, True, 0.0, 230.0 - 3.0 * t, -3.0, 22.0, 0.0, object_id=4,
                         source=Source.V2V, v2v_age_s=0.1)
        p.update(Inputs(t_s=t, host=HostState(True, 0.0, 25.0, 0.0, 2000.0, 5), lo=lo), t,
                 {Role.LO: True})
    assert not p.flags(Role.LO)


def test_ecu_latches_on_a_crc_valid_foreign_sender_only() -> None:
    db = load_database()
    specs = message_specs(db)
    cmd = db.get_message_by_name("ECU_CMD").frame_id
    fs = guard.ForeignSender({cmd: specs[cmd]})
    for k in range(50):  # random garbage on the ID (a flood): a disturbance, not a sender
        fs.frame(cmd, bytes([k, 0, 0, 0, 0, 0, 0, 0]) if k % 7 else bytes(7), k * 0.01)
    forged = Encoder().encode("ECU_CMD", {"THROTTLE_ANGLE": 90.0, "BRAKE_PRESSURE": 0.0,
                                          "A_DES": 0.0, "STEP": 0})
    valid_in_garbage = fs.valid_frames
    fs.frame(cmd, bytes(forged.data), 1.0)
    fs.frame(cmd, bytes(forged.data), 1.05)
    assert fs.latched and fs.latched_at_s == 1.05 and valid_in_garbage <= 1


def test_plant_guard_latches_on_one_spoofed_lockstep_answer() -> None:
    g = CommandGuard()
    for k in range(10):
        g.command_frame(True, True, k * 0.05)
        g.status_frame(True)
    assert not g.latched
    g.extra_answer(0.5)  # the spoof answered the step too ...
    g.command_frame(True, False, 0.5)  # ... and the real command's counter repeats
    assert g.latched and g.report()["latched_at_s"] == 0.5


def test_plant_guard_ignores_corrupt_frames_but_not_unpaired_commands() -> None:
    g = CommandGuard()
    for k in range(100):
        g.command_frame(False, True, k * 0.01)  # bad CRC: commands nothing
    assert not g.latched
    for k in range(10):  # CRC-valid commands without the ECU's status: the ECU is silent
        g.command_frame(True, True, 2.0 + k * 0.05)
    assert g.latched and g.reason == "unpaired"


def test_safe_reaction_coasts_on_a_free_road_and_brakes_for_a_braking_leader() -> None:
    from lcacc_ecu.core.params import Params

    free, behind = guard.SafeReaction(Params()), guard.SafeReaction(Params())
    free.observe(Inputs(t_s=0.0, host=HostState(True, 0, 22.0, 0, 2000, 5),
                        lo=ObjectTrack(present=False, valid=True)), True, None)
    behind.observe(_inputs(0.0, 22.0, 30.0, -2.0, 20.0, -5.0), True, None)
    free.start(0.05)
    behind.start(0.05)
    a_free = [free.command(Inputs(t_s=0.05 * k), False)[0] for k in range(1, 40)]
    a_behind = [behind.command(Inputs(t_s=0.05 * k), False)[0] for k in range(1, 40)]
    assert max(abs(a) for a in a_free) == 0.0
    # leader from 20 m/s at -5 m/s^2 stops after 40 m; 22 m/s in 68 m needs ~3.6 m/s^2
    assert -7.0 <= min(a_behind) < -3.4  # brakes as far as the last valid situation requires


def test_a_malformed_frame_is_refused_and_every_relay_goes_on(bus_server) -> None:
    """An ID over 32 bits, a DLC over 255, 300 data bytes, a short binary frame: each used to
    stop every other client's relay for good (their encoder raised); now each is refused,
    counted and answered, and the next good frame still reaches everyone."""
    attacker = can.Bus(interface="remote", channel=bus_server.url)
    node = can.Bus(interface="remote", channel=bus_server.url)
    good = can.Message(arbitration_id=0x130, data=bytes(range(8)), is_extended_id=False)
    base = {"timestamp": 0.0, "is_extended_id": False, "is_remote_frame": False,
            "is_error_frame": False}
    bad = [
        {**base, "arbitration_id": 2**33, "dlc": 8, "data": [0] * 8},
        {**base, "arbitration_id": 0x130, "dlc": 300, "data": [0] * 8},
        {**base, "arbitration_id": 0x130, "dlc": 8, "data": [0] * 300},
        {**base, "arbitration_id": 0x900, "dlc": 1, "data": [0]},  # 12 bits on an 11-bit ID
        {**base, "arbitration_id": 0x130, "dlc": 1, "data": [300]},  # no byte
    ]
    try:
        for payload in bad:
            attacker.remote_protocol.send("message", payload)
        attacker.remote_protocol._ws.send(bytearray([1, 0, 0]))  # a binary frame cut short
        attacker.send(good)
        got = node.recv(2.0)
        assert got is not None and got.arbitration_id == 0x130 and bytes(got.data) == good.data
        assert node.recv(0.3) is None  # nothing bad was relayed
        for _ in range(20):  # the refusals reach the server's counter in order
            if bus_server.stats["refused_frames"] == len(bad) + 1:
                break
            node.recv(0.05)
        assert bus_server.stats["refused_frames"] == len(bad) + 1
        node.send(good)  # and the attacker's own relay still works
        with pytest.raises(Exception, match="refused"):
            for _ in range(20):
                attacker.recv(0.1)
    finally:
        attacker.shutdown()
        node.shutdown()


def test_frame_problem_is_python_cans_own_check() -> None:
    from hil.bus.server import frame_problem

    assert frame_problem(can.Message(arbitration_id=0x7FF, data=bytes(8),
                                     is_extended_id=False)) is None
    assert frame_problem(can.Message(arbitration_id=0x1FFFFFFF, data=bytes(64), is_fd=True,
                                     is_extended_id=True)) is None
    assert "2^11" in frame_problem(can.Message(arbitration_id=0x800, is_extended_id=False))
    assert frame_problem(can.Message(arbitration_id=1, data=bytes(9),
                                     is_extended_id=False)) is not None


# ---------------------------------------------------------------------------- resource limits
def _until(pred, limit_s: float = 20.0) -> bool:
    """Poll ``pred`` until it holds (a hang guard, not a timing assertion)."""
    import time

    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def _frame(payload: bytes, opcode: int = 0x1) -> bytes:
    """An unmasked websocket frame (the server accepts both)."""
    import struct

    n = len(payload)
    head = bytes([0x80 | opcode])
    head += bytes([n]) if n < 126 else bytes([126]) + struct.pack(">H", n)
    return head + payload


def _raw_client(eb: EmbeddedBus, bus_request: bool = True, rcvbuf: int | None = None):
    """A websocket client on a plain socket: upgraded, and with ``bus_request`` joined."""
    import json
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf is not None:  # before connecting: the window is negotiated with it
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.settimeout(10)
    sock.connect(("127.0.0.1", eb.port))
    path = eb.url.split(str(eb.port), 1)[1]
    sock.sendall((f"GET {path} HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n"
                  "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZQ==\r\n"
                  "Sec-WebSocket-Protocol: can.json.v1\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += sock.recv(1)
    assert head.startswith(b"HTTP/1.0 101") or head.startswith(b"HTTP/1.1 101"), head
    if bus_request:
        req = {"type": "bus_request", "payload": {"config": {}}}
        sock.sendall(_frame(json.dumps(req).encode()))
    return sock


def _closed_by_server(sock) -> bool:
    """Read until the server hangs up (True) or the hang guard's timeout (False)."""
    try:
        while sock.recv(65536):
            pass
    except TimeoutError:
        return False
    except OSError:
        return True
    return True


def test_a_message_header_announcing_256_mib_is_refused_before_any_allocation() -> None:
    import struct

    with EmbeddedBus() as eb:
        for joined in (False, True):  # as the bus request, and later in the session
            sock = _raw_client(eb, bus_request=joined)
            sock.sendall(bytes([0x82, 0x80 | 127]) + struct.pack(">Q", 256 << 20) + bytes(4))
            assert _closed_by_server(sock)
            sock.close()
        assert _until(lambda: eb.stats["refused_oversize"] == 2), eb.stats
        bus = can.Bus(interface="remote", channel=eb.url)  # the server serves on
        bus.shutdown()


def test_a_client_that_stops_reading_is_dropped_and_the_bus_goes_on(monkeypatch) -> None:

    from hil.bus import server

    monkeypatch.setattr(server, "SEND_TIMEOUT_S", 0.5)
    with EmbeddedBus() as eb:
        deaf = _raw_client(eb, rcvbuf=4096)  # and it never reads again
        sender = can.Bus(interface="remote", channel=eb.url)
        listener = can.Bus(interface="remote", channel=eb.url)
        try:
            frame = can.Message(arbitration_id=0x130, data=bytes(8), is_extended_id=False)

            def flooded() -> bool:  # ~30 KB as JSON a round: far beyond both buffers
                for _ in range(200):
                    sender.send(frame)
                while listener.recv(0) is not None:
                    pass
                return eb.stats["dropped_slow"] == 1

            assert _until(flooded, 30.0), eb.stats
            sender.send(can.Message(arbitration_id=0x131, data=bytes(8), is_extended_id=False))

            def marker_arrived() -> bool:  # drain the listener's backlog of the flood first
                while (m := listener.recv(0.1)) is not None:
                    if m.arbitration_id == 0x131:
                        return True
                return False

            assert _until(marker_arrived, 30.0)
        finally:
            sender.shutdown()
            listener.shutdown()
            deaf.close()


def test_an_upgraded_client_without_a_bus_request_frees_its_slot(monkeypatch) -> None:
    from hil.bus import server

    monkeypatch.setattr(server, "HANDSHAKE_TIMEOUT_S", 0.3)
    with EmbeddedBus(max_clients=1) as eb:
        silent = _raw_client(eb, bus_request=False)
        assert _closed_by_server(silent)
        assert _until(lambda: eb.stats["refused_handshake"] == 1), eb.stats
        bus = can.Bus(interface="remote", channel=eb.url)  # the one slot is free again
        bus.shutdown()
        silent.close()


def test_a_slow_loris_is_capped_before_the_handshake_and_cut_at_its_deadline(monkeypatch) -> None:
    import socket

    from hil.bus import server

    monkeypatch.setattr(server, "MAX_PENDING", 4)
    monkeypatch.setattr(server, "HANDSHAKE_TIMEOUT_S", 0.3)
    with EmbeddedBus() as eb:
        socks = []
        for _ in range(6):  # no secret needed: one header line, then silence
            s = socket.create_connection(("127.0.0.1", eb.port), timeout=10)
            s.sendall(b"GET / HTTP/1.1\r\n")
            socks.append(s)
        assert all(_closed_by_server(s) for s in socks)  # 2 at once, 4 at their deadline
        assert eb.stats["refused_pending"] == 2 and eb.stats["timed_out"] == 4, eb.stats
        bus = can.Bus(interface="remote", channel=eb.url)
        bus.shutdown()
        for s in socks:
            s.close()
