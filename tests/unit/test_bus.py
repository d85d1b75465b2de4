"""Bus construction from options, environment and config file; receive filters."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import can
import can_remote
import pytest

from lcacc_ecu.can.bus import BusError, BusOptions, filters_for, open_bus, resolve_config
from lcacc_ecu.can.codec import Encoder
from lcacc_ecu.can.dbc import load_database

HOST = {"SPEED": 20.0, "ACCEL": 0.0, "ENGINE_SPEED": 2000.0, "GEAR": 4}
OBJ = {"PRESENT": 0, "LANE": 0, "GAP": 0.0, "REL_SPEED": 0.0, "OBJECT_ID": 0}


@pytest.fixture(autouse=True)
def clean_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """No user config file, no CAN_* variables: every test states its own configuration."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(can, "rc", {})


def recv_all(bus: can.BusABC, timeout: float = 0.05) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout)) is not None:
        out.append(msg)
    return out


def test_filters_for_exact_ids() -> None:
    db = load_database()
    assert filters_for(["HOST_STATE", "OBJ_LO"]) == [
        {"can_id": db.get_message_by_name("HOST_STATE").frame_id, "can_mask": 0x7FF,
         "extended": False},
        {"can_id": db.get_message_by_name("OBJ_LO").frame_id, "can_mask": 0x7FF,
         "extended": False},
    ]
    with pytest.raises(BusError, match="NOPE"):
        filters_for(["NOPE"])


def test_virtual_bus_with_filters_delivers_only_consumed_ids() -> None:
    enc = Encoder()
    rx = open_bus(BusOptions("virtual", "t-filter", None), consumed=["HOST_STATE"])
    tx = open_bus(BusOptions("virtual", "t-filter", None))
    try:
        tx.send(enc.encode("OBJ_LO", OBJ))
        tx.send(enc.encode("HOST_STATE", HOST))
        tx.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b""))
        got = recv_all(rx)
        assert [m.arbitration_id for m in got] == [0x110]
        assert recv_all(tx) == []  # receive_own_messages defaults to False
    finally:
        rx.shutdown()
        tx.shutdown()


def test_empty_consumed_receives_nothing_of_the_contract() -> None:
    rx = open_bus(BusOptions("virtual", "t-empty", None), consumed=[])
    tx = open_bus(BusOptions("virtual", "t-empty", None))
    try:
        tx.send(Encoder().encode("HOST_STATE", HOST))
        assert recv_all(rx) == []
    finally:
        rx.shutdown()
        tx.shutdown()


def test_receive_own_messages() -> None:
    bus = open_bus(BusOptions("virtual", "t-own", None), consumed=["HOST_STATE"],
                   receive_own_messages=True)
    try:
        bus.send(Encoder().encode("HOST_STATE", HOST))
        assert [m.arbitration_id for m in recv_all(bus)] == [0x110]
    finally:
        bus.shutdown()


def test_environment_variables_configure_the_bus(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "t-env")
    monkeypatch.setenv("CAN_BITRATE", "250000")
    cfg = resolve_config(BusOptions())
    assert (cfg["interface"], cfg["channel"], cfg["bitrate"]) == ("virtual", "t-env", 250_000)
    # explicit options win over the environment, as in python-can
    cfg = resolve_config(BusOptions(channel="t-opt", bitrate=500_000))
    assert (cfg["interface"], cfg["channel"], cfg["bitrate"]) == ("virtual", "t-opt", 500_000)
    bus = open_bus(BusOptions(), consumed=["HOST_STATE"])
    peer = can.Bus(interface="virtual", channel="t-env")
    try:
        peer.send(Encoder().encode("HOST_STATE", HOST))
        assert len(recv_all(bus)) == 1
    finally:
        bus.shutdown()
        peer.shutdown()


def test_config_file_configures_the_bus(tmp_path: Path) -> None:
    path = tmp_path / "can.ini"
    path.write_text("[default]\ninterface = virtual\nchannel = t-file\nbitrate = 125000\n",
                    encoding="utf-8")
    cfg = resolve_config(BusOptions(config=str(path)))
    assert (cfg["interface"], cfg["channel"], cfg["bitrate"]) == ("virtual", "t-file", 125_000)
    bus = open_bus(BusOptions(config=str(path)))
    try:
        assert "t-file" in bus.channel_info
    finally:
        bus.shutdown()


def test_user_config_file_in_home_is_read(tmp_path: Path) -> None:
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = t-home\n",
                                     encoding="utf-8")
    assert resolve_config(BusOptions())["channel"] == "t-home"


@pytest.mark.parametrize(
    ("opts", "env", "match"),
    [
        (BusOptions(), {}, "no CAN interface given"),
        (BusOptions("nosuch", "x", None), {}, "unknown CAN interface 'nosuch'"),
        (BusOptions(), {"CAN_INTERFACE": "nosuch"}, "unknown CAN interface 'nosuch'"),
        (BusOptions("virtual", "x", 0), {}, "bitrate must be a positive integer"),
        (BusOptions("virtual", "x", None), {"CAN_BITRATE": "fast"}, "bitrate"),
        (BusOptions("remote", None, None), {}, "needs a channel"),
        (BusOptions("socketcan", None, None), {}, "needs a channel"),
        (BusOptions("virtual", "x", None, "/nonexistent/can.ini"), {}, "does not exist"),
    ],
)
def test_bad_options_raise_bus_error(
    monkeypatch: pytest.MonkeyPatch, opts: BusOptions, env: dict[str, str], match: str
) -> None:
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    with pytest.raises(BusError, match=match):
        open_bus(opts)
    assert issubclass(BusError, ValueError)


@pytest.fixture
def remote_server() -> Iterator[tuple[str, str]]:
    """A python-can-remote server on loopback bridging to an in-process virtual channel."""
    channel = "t-remote"
    server = can_remote.RemoteServer("127.0.0.1", 0, channel=channel, interface="virtual")
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"ws://127.0.0.1:{server.server_port}/", channel
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=2)


def test_remote_interface_with_filters(remote_server: tuple[str, str]) -> None:
    url, channel = remote_server
    rx = open_bus(BusOptions("remote", url, None), consumed=["HOST_STATE"])
    local = can.Bus(interface="virtual", channel=channel)
    enc = Encoder()
    try:
        local.send(enc.encode("OBJ_LO", OBJ))
        local.send(enc.encode("HOST_STATE", HOST))
        deadline = time.monotonic() + 2.0  # waiting for delivery, not asserting on time
        got: list[can.Message] = []
        while not got and time.monotonic() < deadline:
            got = recv_all(rx, 0.1)
        assert [m.arbitration_id for m in got] == [0x110]
    finally:
        rx.shutdown()
        local.shutdown()
