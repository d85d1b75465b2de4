"""Every UDS service and NRC of the ECU's server, from a udsoncan client (no bus: the client's
connection hands each request to the server directly; time is a value)."""

from __future__ import annotations

import collections
import hashlib
import hmac
import struct

import pytest
import udsoncan
from udsoncan.client import Client
from udsoncan.connections import BaseConnection
from udsoncan.exceptions import NegativeResponseException, TimeoutException
from udsoncan.services import DiagnosticSessionControl, ECUReset

from hil.third_node.diag_client import client_config, read_dids, read_dtcs, unlock
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Mode
from lcacc_ecu.diag import dids, security
from lcacc_ecu.diag.dtc import DtcMemory
from lcacc_ecu.diag.link import DiagLink, Identity, Live
from lcacc_ecu.diag.monitor import DtcMonitor, ecu_dtc_table
from lcacc_ecu.diag.server import UdsServer

NRC = udsoncan.Response.Code
EXTENDED = DiagnosticSessionControl.Session.extendedDiagnosticSession
OBJ_LO_TIMEOUT = 0xD10087


class Direct(BaseConnection):
    """A udsoncan connection whose other end is the server itself."""

    def __init__(self, server: UdsServer, clock: list[float]) -> None:
        super().__init__("direct")
        self.server, self.clock = server, clock
        self.answers: collections.deque[bytes] = collections.deque()
        self.opened = False

    def open(self):
        self.opened = True
        return self

    def close(self) -> None:
        self.opened = False

    def is_open(self) -> bool:
        return self.opened

    def empty_rxqueue(self) -> None:
        self.answers.clear()

    def specific_send(self, payload: bytes, timeout=None) -> None:
        answer = self.server.handle(payload, self.clock[0])
        if answer is not None:
            self.answers.append(answer)

    def specific_wait_frame(self, timeout=None):
        if not self.answers:
            raise TimeoutException("no answer")
        return self.answers.popleft()


SECRET = bytes(range(16))  # this test ECU's SecurityAccess secret


class Ecu:
    """A server over a link with a DTC memory; ``built`` records calibrated controllers."""

    def __init__(self, secret: bytes | None = SECRET) -> None:
        defs = ecu_dtc_table()
        self.memory = DtcMemory(defs)
        self.memory.start_operation_cycle()
        monitor = DtcMonitor(self.memory, (), (), {})
        self.link = DiagLink(self.memory, monitor, Identity("WLCACC00000000001", "SN-7", "9.9.9"),
                             Params())
        self.built: list[Params] = []
        self.saved: list[float] = []
        self.seeds = iter(bytes([i, 2, 3, 4]) for i in range(1, 100))
        self.server = UdsServer(self.link, self._build, self.saved.append,
                                random_bytes=lambda n: next(self.seeds), secret=secret)
        self.clock = [100.0]
        self.conn = Direct(self.server, self.clock)

    def _build(self, params: Params) -> str:
        self.built.append(params)
        return "controller"

    def raw(self, payload: bytes, functional: bool = False) -> bytes | None:
        return self.server.handle(payload, self.clock[0], functional)


@pytest.fixture
def ecu():
    return Ecu()


@pytest.fixture
def client(ecu):
    with Client(ecu.conn, config=client_config(0.1, SECRET)) as c:
        yield c


def nrc_of(call) -> int:
    with pytest.raises(NegativeResponseException) as exc:
        call()
    return exc.value.response.code


def test_session_control_announces_p2_and_falls_back_after_s3(ecu, client) -> None:
    resp = client.change_session(EXTENDED)
    assert resp.service_data.p2_server_max == 0.05  # announced (the tester keeps its own)
    assert resp.service_data.p2_star_server_max == 5.0
    assert ecu.server.session == 0x03
    ecu.server.tick(ecu.clock[0] + 4.9)
    assert ecu.server.session == 0x03
    ecu.server.tick(ecu.clock[0] + 5.1)  # S3: 5 s without a request
    assert ecu.server.session == 0x01
    assert nrc_of(lambda: client.change_session(0x02)) == NRC.SubFunctionNotSupported
    assert ecu.raw(b"\x10\x03\x00") == bytes([0x7F, 0x10,
                                             NRC.IncorrectMessageLengthOrInvalidFormat])
    assert ecu.raw(b"\x10") == bytes([0x7F, 0x10, NRC.IncorrectMessageLengthOrInvalidFormat])


def test_ecu_reset_restarts_the_controller_unless_engaged(ecu, client) -> None:
    client.change_session(EXTENDED)
    client.ecu_reset(ECUReset.ResetType.hardReset)
    restart = ecu.link.take_restart()
    assert restart is not None and restart.controller is None and restart.new_operation_cycle
    assert ecu.server.session == 0x01  # a reset ends the session
    assert nrc_of(lambda: client.ecu_reset(ECUReset.ResetType.softReset)) == \
        NRC.SubFunctionNotSupported
    ecu.link.live = Live(mode=int(Mode.ACC))
    assert nrc_of(lambda: client.ecu_reset(1)) == NRC.ConditionsNotCorrect
    assert ecu.link.take_restart() is None


def test_tester_present_with_and_without_suppress_bit(ecu, client) -> None:
    assert client.tester_present().positive
    assert ecu.raw(b"\x3e\x80") is None  # suppressPosRspMsgIndicationBit
    assert ecu.raw(b"\x3e\x01") == bytes([0x7F, 0x3E, NRC.SubFunctionNotSupported])
    assert ecu.raw(b"\x3e\x00\x00") == bytes([0x7F, 0x3E,
                                             NRC.IncorrectMessageLengthOrInvalidFormat])


def test_read_data_by_identifier(ecu, client) -> None:
    ecu.link.live = Live(mode=int(Mode.ACC), a_des_mps2=-1.234, time_gap_s=1.8,
                         input_valid=0xFFE, speed_mps=25.42, t_s=8.35)
    values = read_dids(client, [dids.VIN, dids.SOFTWARE_VERSION, dids.SERIAL, dids.MODE,
                                dids.A_DES, dids.TIME_GAP, dids.INPUT_VALID, dids.PARAMS_HASH,
                                dids.CAL_TIME_GAP])
    assert values == {"vin": "WLCACC00000000001", "software_version": "9.9.9",
                      "serial": "SN-7", "mode": "ACC", "a_des": -1.234, "time_gap": 1.8,
                      "input_valid": 0xFFE, "params_hash": ecu.link.params_hash.hex(),
                      "cal_time_gap": 1.5}
    assert ecu.raw(b"\x22\x12\x34") == bytes([0x7F, 0x22, NRC.RequestOutOfRange])
    assert ecu.raw(b"\x22\xf1") == bytes([0x7F, 0x22, NRC.IncorrectMessageLengthOrInvalidFormat])
    assert ecu.raw(b"\x22") == bytes([0x7F, 0x22, NRC.IncorrectMessageLengthOrInvalidFormat])


def test_security_access_unlock_and_the_key_algorithm(ecu, client) -> None:
    assert nrc_of(lambda: client.request_seed(1)) == NRC.ServiceNotSupportedInActiveSession
    client.change_session(EXTENDED)
    # HMAC-SHA256(secret, seed), first 4 bytes (the stdlib's HMAC is the definition)
    seed = b"\x01\x02\x03\x04"
    assert security.key_for(seed, SECRET) == hmac.new(SECRET, seed, hashlib.sha256).digest()[:4]
    assert security.key_for(seed, SECRET) == bytes.fromhex("dacde259")
    assert security.key_for(seed, SECRET[::-1]) != security.key_for(seed, SECRET)
    assert nrc_of(lambda: client.send_key(2, b"\x00" * 4)) == NRC.RequestSequenceError
    client.unlock_security_access(1)
    assert ecu.server.security.unlocked
    assert client.request_seed(1).service_data.seed == b"\x00" * 4  # already unlocked
    assert nrc_of(lambda: client.request_seed(3)) == NRC.SubFunctionNotSupported
    assert ecu.raw(b"\x27\x02\x01") == bytes([0x7F, 0x27,
                                             NRC.IncorrectMessageLengthOrInvalidFormat])
    client.change_session(EXTENDED)  # a session (re)start locks again
    assert not ecu.server.security.unlocked


def test_an_ecu_without_a_secret_cannot_be_unlocked_and_another_secret_is_a_wrong_key():
    bare = Ecu(secret=None)
    with Client(bare.conn, config=client_config(0.1, SECRET)) as c:
        c.change_session(EXTENDED)
        assert nrc_of(lambda: c.request_seed(1)) == NRC.ConditionsNotCorrect
    other = Ecu()
    with Client(other.conn, config=client_config(0.1, SECRET[::-1])) as c:
        c.change_session(EXTENDED)
        assert nrc_of(lambda: c.unlock_security_access(1)) == NRC.InvalidKey
        assert not other.server.security.unlocked
    with pytest.raises(ValueError, match="at least 16 bytes"):
        security.parse_secret("00ff", "LCACC_UDS_SECRET")
    with pytest.raises(ValueError, match="hex digits"):
        security.secret_from_env({"LCACC_UDS_SECRET": "not hex"})
    assert security.secret_from_env({}) is None
    assert security.secret_from_env({"LCACC_UDS_SECRET": SECRET.hex()}) == SECRET


def test_security_lockout_after_wrong_keys_and_the_delay(ecu, client) -> None:
    client.change_session(EXTENDED)
    for expected in (NRC.InvalidKey, NRC.InvalidKey, NRC.ExceedNumberOfAttempts):
        client.request_seed(1)
        assert nrc_of(lambda: client.send_key(2, b"\xde\xad\xbe\xef")) == expected
    assert nrc_of(lambda: client.request_seed(1)) == NRC.RequiredTimeDelayNotExpired
    ecu.clock[0] += security.DELAY_S - 0.1
    client.tester_present()
    assert nrc_of(lambda: client.request_seed(1)) == NRC.RequiredTimeDelayNotExpired
    ecu.clock[0] += 0.2
    client.unlock_security_access(1)  # the delay is over: the right key unlocks
    assert ecu.server.security.unlocked


def test_write_calibration_needs_extended_session_security_and_a_parked_ecu(ecu,
                                                                            client) -> None:
    write = lambda v: client.write_data_by_identifier(dids.CAL_TIME_GAP, v)  # noqa: E731
    assert nrc_of(lambda: write(1.8)) == NRC.RequestOutOfRange  # default session
    client.change_session(EXTENDED)
    assert nrc_of(lambda: write(1.8)) == NRC.SecurityAccessDenied
    client.unlock_security_access(1)
    assert nrc_of(lambda: write(3.0)) == NRC.RequestOutOfRange  # beyond tau_max_s 2.2
    assert nrc_of(lambda: client.write_data_by_identifier(dids.VIN, "X" * 17)) == \
        NRC.RequestOutOfRange  # read-only
    assert ecu.raw(b"\x2e\x01\x10\x07") == bytes([0x7F, 0x2E,
                                                 NRC.IncorrectMessageLengthOrInvalidFormat])
    ecu.link.live = Live(mode=int(Mode.LCACC))
    assert nrc_of(lambda: write(1.8)) == NRC.ConditionsNotCorrect
    ecu.link.live = Live(mode=int(Mode.OFF))
    write(1.8)
    assert ecu.built == [] and ecu.link.take_restart() is None  # built after the response
    assert read_dids(client, [dids.CAL_TIME_GAP]) == {"cal_time_gap": 1.8}  # stored already
    ecu.server.after_response()
    restart = ecu.link.take_restart()
    assert restart.controller == "controller" and restart.params.following.tau == 1.8
    assert not restart.new_operation_cycle and ecu.saved == [1.8]
    assert read_dids(client, [dids.CAL_TIME_GAP]) == {"cal_time_gap": 1.8}


def _fail_obj_lo(ecu: Ecu) -> None:
    snap = {"speed": 25.42, "mode": int(Mode.CC), "ecu_time": 8.35, "input_valid": 0xFFE}
    for _ in range(3):
        ecu.memory.report(OBJ_LO_TIMEOUT, True, lambda: snap)


def test_read_dtc_information_subfunctions(ecu, client) -> None:
    _fail_obj_lo(ecu)
    count = client.get_number_of_dtc_by_status_mask(0x08).service_data
    assert count.dtc_count == 1 and count.dtc_format == 0x01
    assert client.get_number_of_dtc_by_status_mask(0xFF).service_data.dtc_count == \
        len(ecu_dtc_table())
    (d,) = client.get_dtc_by_status_mask(0x08).service_data.dtcs
    assert d.id == OBJ_LO_TIMEOUT and d.status.get_byte_as_int() == 0x2F
    (listed,) = read_dtcs(client, 0x08)
    assert listed == {"dtc": "D10087", "code": "U1100-87", "name": "OBJ_LO timeout",
                      "status": 0x2F, "status_bits": [
                          "test_failed", "test_failed_this_operation_cycle", "pending",
                          "confirmed", "test_failed_since_last_clear"],
                      "occurrences": 1, "snapshot": {"speed": 25.42, "mode": "CC",
                                                     "ecu_time": 8.35, "input_valid": 0xFFE}}
    # a DTC without a snapshot answers with its status only
    (nosnap,) = client.get_dtc_snapshot_by_dtc_number(0xD20047, 1).service_data.dtcs
    assert nosnap.snapshots == []
    assert nrc_of(lambda: client.get_dtc_snapshot_by_dtc_number(0x123456, 1)) == \
        NRC.RequestOutOfRange
    assert nrc_of(lambda: client.get_dtc_snapshot_by_dtc_number(OBJ_LO_TIMEOUT, 2)) == \
        NRC.RequestOutOfRange
    assert nrc_of(lambda: client.get_dtc_extended_data_by_dtc_number(
        OBJ_LO_TIMEOUT, 7, data_size=1)) == NRC.RequestOutOfRange
    assert ecu.raw(b"\x19\x0a") == bytes([0x7F, 0x19, NRC.SubFunctionNotSupported])
    assert ecu.raw(b"\x19\x02") == bytes([0x7F, 0x19, NRC.IncorrectMessageLengthOrInvalidFormat])
    assert ecu.raw(b"\x19\x04\xd1\x00\x87") == bytes(
        [0x7F, 0x19, NRC.IncorrectMessageLengthOrInvalidFormat])


def test_clear_diagnostic_information(ecu, client) -> None:
    _fail_obj_lo(ecu)
    assert nrc_of(lambda: client.clear_dtc(0x000100)) == NRC.RequestOutOfRange
    assert ecu.raw(b"\x14\xff\xff") == bytes([0x7F, 0x14,
                                             NRC.IncorrectMessageLengthOrInvalidFormat])
    client.clear_dtc(0xFFFFFF)
    assert client.get_number_of_dtc_by_status_mask(0x2F).service_data.dtc_count == 0
    assert ecu.memory.status(OBJ_LO_TIMEOUT) == 0x50


def test_unknown_services_and_functional_requests(ecu) -> None:
    assert ecu.raw(b"\x31\x01\x02\x03") == bytes([0x7F, 0x31, NRC.ServiceNotSupported])
    assert ecu.raw(b"\xba\x01") == bytes([0x7F, 0xBA, NRC.ServiceNotSupported])
    # functional: no serviceNotSupported / subFunctionNotSupported / requestOutOfRange answers
    assert ecu.raw(b"\x31\x01\x02\x03", functional=True) is None
    assert ecu.raw(b"\x22\x12\x34", functional=True) is None
    assert ecu.raw(b"\x3e\x00", functional=True) == b"\x7e\x00"
    assert ecu.raw(b"\x22\xf1\x90", functional=True)[:3] == b"\x62\xf1\x90"
    assert ecu.raw(b"") is None


def test_unlock_helper_and_counters(ecu, client) -> None:
    unlock(client)
    assert ecu.server.security.unlocked
    assert ecu.link.counters["requests"] >= 3
    assert struct.unpack(">H", dids.TABLE[dids.CAL_TIME_GAP].encode(1.5)) == (1500,)
