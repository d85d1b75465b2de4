"""SecOC-style authenticated frames (lcacc_ecu.can.secoc): layout, verification, the bus."""

from __future__ import annotations

import can
import pytest
from cantools.autosar.secoc import apply_authenticator

from lcacc_ecu.can import secoc
from lcacc_ecu.can.contract import Contract, message_id
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.secoc import SecOc, SecuredBus
from lcacc_ecu.core.types import RadarObject, Role

KEY = bytes(range(16))
OTHER_KEY = bytes(range(1, 17))


def _obj_lo(gap: float = 40.0) -> can.Message:
    return Contract().encode_radar(Role.LO, RadarObject(present=True, valid=True, gap_m=gap))


def test_every_e2e_message_is_secured_with_its_data_id_and_nothing_else() -> None:
    db = load_database()
    for message in db.messages:
        props = message.autosar.secoc if message.autosar is not None else None
        protected = message.autosar is not None and message.autosar.e2e is not None
        assert (props is not None) == protected, message.name
        if props is not None:
            assert props.data_id == message.autosar.e2e.data_ids[0]
            assert secoc.secured_length(message) == 16


def test_a_signed_frame_is_payload_then_freshness_then_mac_as_cantools_lays_it() -> None:
    signer = SecOc(KEY, load_database())
    classic = _obj_lo()
    first, second = signer.sign(classic), signer.sign(classic)
    assert first.is_fd and first.dlc == 16 and first.arbitration_id == classic.arbitration_id
    assert bytes(first.data[:8]) == bytes(classic.data)
    assert int.from_bytes(first.data[8:12], "big") == 1  # freshness counts frames sent
    assert int.from_bytes(second.data[8:12], "big") == 2
    assert first.data[12:] != second.data[12:]  # the same payload, a different MAC
    message = load_database().get_message_by_frame_id(classic.arbitration_id)
    expected = apply_authenticator(bytes(classic.data) + bytes(8), message,
                                   signer.authenticator, 1)
    assert bytes(first.data) == bytes(expected)


def test_an_authentic_frame_opens_to_the_classic_frame_once() -> None:
    db = load_database()
    signer, receiver = SecOc(KEY, db), SecOc(KEY, db)
    classic = _obj_lo()
    frame = signer.sign(classic)
    opened = receiver.open(frame)
    assert opened is not None and not opened.is_fd and bytes(opened.data) == bytes(classic.data)
    assert receiver.open(frame) is None  # the same frame again: a replay
    assert receiver.totals() == {"auth": 0, "freshness": 1}
    assert receiver.report()["by_message"] == {"OBJ_LO": {"auth": 0, "freshness": 1}}


@pytest.mark.parametrize("forgery", ["classic frame", "flipped payload bit", "flipped MAC bit",
                                     "raised freshness", "other key", "short FD frame"])
def test_a_forged_or_unauthenticated_frame_is_dropped_and_counted_as_auth(forgery: str) -> None:
    db = load_database()
    receiver = SecOc(KEY, db)
    classic = _obj_lo()
    good = SecOc(KEY, db).sign(classic)
    data = bytearray(good.data)
    if forgery == "classic frame":
        frame = classic  # the public CRC and counter right, no MAC
    elif forgery == "other key":
        frame = SecOc(OTHER_KEY, db).sign(classic)
    else:
        if forgery == "flipped payload bit":
            data[3] ^= 0x01
        elif forgery == "flipped MAC bit":
            data[15] ^= 0x80
        elif forgery == "raised freshness":
            data[11] += 5  # a later freshness value without the MAC that goes with it
        elif forgery == "short FD frame":
            data = data[:12]
        frame = can.Message(arbitration_id=good.arbitration_id, is_extended_id=False,
                            data=bytes(data), is_fd=True)
    assert receiver.open(frame) is None
    assert receiver.totals() == {"auth": 1, "freshness": 0}
    assert receiver.open(good) is not None  # the authentic stream still passes


def test_an_older_authentic_frame_is_a_replay_even_after_newer_ones() -> None:
    db = load_database()
    signer, receiver = SecOc(KEY, db), SecOc(KEY, db)
    recorded = [signer.sign(_obj_lo(40.0 + k)) for k in range(5)]
    assert all(receiver.open(f) is not None for f in recorded[:3])
    assert receiver.open(recorded[1]) is None  # recorded earlier, played back now
    assert receiver.open(recorded[4]) is not None  # a lost frame or two: still fresh
    assert receiver.totals() == {"auth": 0, "freshness": 1}


def test_frames_outside_the_secured_contract_pass_untouched() -> None:
    db = load_database()
    node = SecOc(KEY, db)
    uds = can.Message(arbitration_id=0x7E0, is_extended_id=False, data=b"\x02\x10\x03")
    extended = can.Message(arbitration_id=message_id("OBJ_LO"), is_extended_id=True, data=b"1")
    for frame in (uds, extended):
        assert node.sign(frame) is frame and node.open(frame) is frame
    assert node.totals() == {"auth": 0, "freshness": 0}


def test_the_secured_bus_drops_forgeries_and_keeps_reading_until_the_next_good_frame() -> None:
    db = load_database()
    channel = "secoc-unit"
    raw_tx = can.Bus(interface="virtual", channel=channel)
    raw_rx = can.Bus(interface="virtual", channel=channel)
    sender, receiver = SecuredBus(raw_tx, SecOc(KEY, db)), SecuredBus(raw_rx, SecOc(KEY, db))
    try:
        raw_tx.send(_obj_lo(10.0))  # forged: classic
        raw_tx.send(_obj_lo(11.0))
        sender.send(_obj_lo(50.0))
        got = receiver.recv(timeout=1.0)
        assert got is not None and bytes(got.data) == bytes(_obj_lo(50.0).data)
        raw_tx.send(_obj_lo(12.0))
        assert receiver.recv(timeout=0.0) is None  # only a forgery queued: nothing to read
        assert receiver.secoc.totals()["auth"] == 3
    finally:
        raw_tx.shutdown()
        raw_rx.shutdown()


@pytest.mark.parametrize(("text", "problem"), [("zz" * 16, "hex digits"),
                                               ("00" * 15, "16 bytes"),
                                               ("00" * 17, "16 bytes")])
def test_a_bad_key_is_refused_naming_its_source(text: str, problem: str) -> None:
    with pytest.raises(ValueError, match=f"{secoc.KEY_ENV}: .*{problem}"):
        secoc.key_from_env({secoc.KEY_ENV: text})
    assert secoc.key_from_env({}) is None
    assert secoc.key_from_env({secoc.KEY_ENV: KEY.hex()}) == KEY
