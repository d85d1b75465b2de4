"""The UDS (ISO 14229-1) application layer of the ECU: one request payload in, one response
payload (or None) out. Transport-free (ISO-TP is :mod:`lcacc_ecu.diag.service`'s job) and
clock-free (``now_s`` is passed), so every service and NRC is testable on its own.

Requests are parsed with udsoncan's ``Request.from_payload`` and answered with udsoncan's
``Response`` (service classes and response codes from udsoncan). Services (docs/diagnostics.md):
0x10 DiagnosticSessionControl (01 default, 03 extended; S3 timeout 5 s back to default),
0x11 ECUReset (01 hard), 0x3E TesterPresent, 0x22 ReadDataByIdentifier, 0x27 SecurityAccess
(level 1), 0x2E WriteDataByIdentifier (the calibration DID, extended session + unlocked),
0x14 ClearDiagnosticInformation (group 0xFFFFFF), 0x19 ReadDTCInformation (01, 02, 04, 06).
The suppressPosRspMsgIndicationBit is honoured for services with a subfunction; functional
requests get no serviceNotSupported/subFunctionNotSupported/requestOutOfRange answer
(ISO 14229-1 7.5).
"""

from __future__ import annotations

import dataclasses
import os
import struct
from collections.abc import Callable
from typing import Any

from udsoncan import Request, Response
from udsoncan import services as sv

from lcacc_ecu.core.params import ParamError
from lcacc_ecu.core.types import Mode
from lcacc_ecu.diag import dids
from lcacc_ecu.diag.dtc import AVAILABILITY_MASK
from lcacc_ecu.diag.link import DiagLink, Restart
from lcacc_ecu.diag.security import Denied, SecurityAccess

Code = Response.Code
DEFAULT, EXTENDED = 0x01, 0x03
S3_S = 5.0  # S3server: a non-default session without requests falls back to default
P2_MS, P2_STAR_MS = 50, 5000  # announced in the DiagnosticSessionControl response
HARD_RESET = 0x01
DTC_FORMAT_ISO14229 = 0x01
ENGAGED = (Mode.CC, Mode.ACC, Mode.LCACC)
#: Negative codes a functional request never gets (ISO 14229-1 7.5).
_SILENT_FUNCTIONAL = (Code.ServiceNotSupported, Code.SubFunctionNotSupported,
                      Code.RequestOutOfRange, Code.SubFunctionNotSupportedInActiveSession,
                      Code.ServiceNotSupportedInActiveSession)


#: Why this ECU answers (service ID, negative response code): UDS carries no reason text, so
#: `lcacc diag` prints these beside the code. One entry per refusal the services below raise.
REFUSAL_REASONS: dict[tuple[int, int], str] = {
    (0x10, Code.SubFunctionNotSupported): "sessions 01 (default) and 03 (extended) only",
    (0x11, Code.SubFunctionNotSupported): "only ECUReset hard (01) is supported",
    (0x11, Code.ConditionsNotCorrect): "the ECU never restarts while it controls the car: "
    "it must be disengaged (mode OFF or FAULT)",
    (0x22, Code.RequestOutOfRange): "the ECU has no such data identifier (`lcacc diag read "
    "--help` lists them)",
    (0x22, Code.IncorrectMessageLengthOrInvalidFormat): "a read names whole 2-byte DIDs",
    (0x27, Code.ServiceNotSupportedInActiveSession): "SecurityAccess needs the extended "
    "session: lcacc diag session extended",
    (0x27, Code.RequestSequenceError): "a key needs a seed requested first",
    (0x27, Code.ConditionsNotCorrect): "no SecurityAccess secret on this ECU: start it with "
    "LCACC_UDS_SECRET (hex, >= 16 bytes); lcacc run makes one per run (RUN/uds.key)",
    (0x27, Code.InvalidKey): "wrong key for the seed",
    (0x27, Code.ExceedNumberOfAttempts): "too many wrong keys: SecurityAccess is locked for a "
    "while",
    (0x27, Code.RequiredTimeDelayNotExpired): "SecurityAccess is locked after wrong keys: wait "
    "and request a seed again",
    (0x2E, Code.RequestOutOfRange): "only the calibration time gap (cal_time_gap, 0x0110) is "
    "writable, in the extended session, within following.tau_min_s..tau_max_s",
    (0x2E, Code.SecurityAccessDenied): "a write needs SecurityAccess: lcacc diag unlock",
    (0x2E, Code.ConditionsNotCorrect): "calibration is written only while the ECU is "
    "disengaged (mode OFF or FAULT)",
    (0x14, Code.RequestOutOfRange): "only the group of all DTCs (FFFFFF) can be cleared",
    (0x19, Code.RequestOutOfRange): "no such DTC or record number",
    (0x19, Code.SubFunctionNotSupported): "report types 01, 02, 04 and 06 only",
}


class Nrc(Exception):
    def __init__(self, code: int) -> None:
        super().__init__(f"NRC 0x{code:02X}")
        self.code = code


class UdsServer:
    """Session, security and the services over a :class:`DiagLink`.

    ``build_controller(params)`` makes the controller a calibration write restarts with;
    ``save_calibration(tau_s)`` persists the written default time gap.
    """

    def __init__(self, link: DiagLink, build_controller: Callable[[Any], Any],
                 save_calibration: Callable[[float], None] | None = None,
                 random_bytes: Callable[[int], bytes] = os.urandom,
                 secret: bytes | None = None) -> None:
        self.link = link
        self.security = SecurityAccess(random_bytes, secret)
        self.session = DEFAULT
        self._last_request_s = 0.0
        self._build = build_controller
        self._pending: Restart | None = None  # a calibration restart to build after replying
        self._save_calibration = save_calibration or (lambda tau: None)
        self._handlers: dict[type, Callable[[Request, float], bytes]] = {
            sv.DiagnosticSessionControl: self._session,
            sv.ECUReset: self._reset,
            sv.TesterPresent: self._tester_present,
            sv.ReadDataByIdentifier: self._read_did,
            sv.SecurityAccess: self._security_access,
            sv.WriteDataByIdentifier: self._write_did,
            sv.ClearDiagnosticInformation: self._clear,
            sv.ReadDTCInformation: self._read_dtc,
        }

    # -- entry points --------------------------------------------------------------------------

    def tick(self, now_s: float) -> None:
        """S3 timer: back to the default session (and locked) after :data:`S3_S` of silence."""
        if self.session != DEFAULT and now_s - self._last_request_s > S3_S:
            self._to_default()

    def handle(self, payload: bytes, now_s: float, functional: bool = False) -> bytes | None:
        """The response to one request (None: no response, e.g. suppressed)."""
        if not payload:
            return None
        self.link.counters["requests"] += 1
        self._last_request_s = now_s
        req = Request.from_payload(bytes(payload))
        if req.service is None:
            return self._negative_raw(payload[0], Code.ServiceNotSupported, functional)
        handler = self._handlers.get(req.service)
        if handler is None:
            return self._negative_raw(payload[0], Code.ServiceNotSupported, functional)
        try:
            data = handler(req, now_s)
        except Nrc as exc:
            return self._negative(req, exc.code, functional)
        except Denied as exc:
            return self._negative(req, exc.nrc, functional)
        if req.suppress_positive_response:
            return None
        return Response(req.service, Code.PositiveResponse, data).get_payload()

    def _negative(self, req: Request, code: int, functional: bool) -> bytes | None:
        assert req.service is not None
        return self._negative_raw(req.service.request_id(), code, functional)

    def _negative_raw(self, sid: int, code: int, functional: bool) -> bytes | None:
        self.link.counters["negative"] += 1
        if functional and code in _SILENT_FUNCTIONAL:
            return None
        return bytes([0x7F, sid, code])

    # -- helpers -------------------------------------------------------------------------------

    @staticmethod
    def _length(req: Request, n: int, exact: bool = True) -> bytes:
        """The request's data after the subfunction, of length ``n`` (or at least ``n``)."""
        if req.service is not None and req.service.use_subfunction() and req.subfunction is None:
            raise Nrc(Code.IncorrectMessageLengthOrInvalidFormat)
        data = req.data or b""
        if (len(data) != n) if exact else (len(data) < n):
            raise Nrc(Code.IncorrectMessageLengthOrInvalidFormat)
        return data

    def _to_default(self) -> None:
        self.session = DEFAULT
        self.security.lock()

    def _engaged(self) -> bool:
        return self.link.live.mode in ENGAGED

    # -- services ------------------------------------------------------------------------------

    def _session(self, req: Request, now_s: float) -> bytes:
        self._length(req, 0)
        if req.subfunction not in (DEFAULT, EXTENDED):
            raise Nrc(Code.SubFunctionNotSupported)
        self.security.lock()  # every session (re)start relocks (ISO 14229-1 9.2)
        self.session = req.subfunction
        return bytes([req.subfunction]) + struct.pack(">HH", P2_MS, P2_STAR_MS // 10)

    def _reset(self, req: Request, now_s: float) -> bytes:
        self._length(req, 0)
        if req.subfunction != HARD_RESET:
            raise Nrc(Code.SubFunctionNotSupported)
        if self._engaged():
            raise Nrc(Code.ConditionsNotCorrect)  # never restart while controlling the car
        self.link.request_restart(Restart(self.link.params))
        self.link.counters["resets"] += 1
        self._to_default()
        return bytes([HARD_RESET])

    def _tester_present(self, req: Request, now_s: float) -> bytes:
        self._length(req, 0)
        if req.subfunction != 0x00:
            raise Nrc(Code.SubFunctionNotSupported)
        return b"\x00"

    def _read_did(self, req: Request, now_s: float) -> bytes:
        data = req.data or b""
        if not data or len(data) % 2:
            raise Nrc(Code.IncorrectMessageLengthOrInvalidFormat)
        out = b""
        for (did,) in struct.iter_unpack(">H", data):
            out += struct.pack(">H", did) + self._did_value(did)
        return out

    def _did_value(self, did: int) -> bytes:
        d = dids.TABLE.get(did)
        if d is None:
            raise Nrc(Code.RequestOutOfRange)
        link, live = self.link, self.link.live
        value: Any = {
            dids.VIN: link.identity.vin,
            dids.SOFTWARE_VERSION: link.identity.software_version,
            dids.SERIAL: link.identity.serial,
            dids.PARAMS_HASH: link.params_hash,
            dids.MODE: live.mode,
            dids.A_DES: live.a_des_mps2,
            dids.TIME_GAP: live.time_gap_s,
            dids.INPUT_VALID: live.input_valid,
            dids.SPEED: live.speed_mps,
            dids.ECU_TIME: live.t_s,
            dids.CAL_TIME_GAP: link.params.following.tau,
        }[did]
        return d.encode(value)

    def _security_access(self, req: Request, now_s: float) -> bytes:
        if self.session != EXTENDED:
            raise Nrc(Code.ServiceNotSupportedInActiveSession)
        if req.subfunction == 0x01:
            self._length(req, 0)
            return b"\x01" + self.security.request_seed(now_s)
        if req.subfunction == 0x02:
            key = self._length(req, 4)
            self.security.send_key(key, now_s)
            return b"\x02"
        self._length(req, 0, exact=False)
        raise Nrc(Code.SubFunctionNotSupported)

    def _write_did(self, req: Request, now_s: float) -> bytes:
        data = self._length(req, 3, exact=False)
        (did,) = struct.unpack(">H", data[:2])
        if did != dids.CAL_TIME_GAP or self.session != EXTENDED:
            raise Nrc(Code.RequestOutOfRange)  # not writable (in this session)
        d = dids.TABLE[did]
        if len(data) != 2 + d.size:
            raise Nrc(Code.IncorrectMessageLengthOrInvalidFormat)
        if not self.security.unlocked:
            raise Nrc(Code.SecurityAccessDenied)
        tau = d.decode(data[2:])
        old = self.link.params
        try:
            params = old.replace(following=dataclasses.replace(old.following, tau=tau))
        except (ParamError, ValueError):
            raise Nrc(Code.RequestOutOfRange) from None
        if self._engaged():
            raise Nrc(Code.ConditionsNotCorrect)
        # building the controller takes longer than P2 (50 ms) on a loaded machine: reply
        # first, build in after_response(), the node swaps it in after that
        with self.link.lock:  # handed to the writer thread (after_response)
            self._pending = Restart(params, new_operation_cycle=False)
        self.link.set_params(params)  # what DIDs 0100/0110 show from now on
        self.link.counters["calibration_writes"] += 1
        return data[:2]

    def has_pending_work(self) -> bool:
        return self._pending is not None

    def after_response(self) -> None:
        """Work a response must not wait for: build and hand over a calibrated controller,
        persist the calibration (called by the transport after sending the response)."""
        with self.link.lock:
            restart, self._pending = self._pending, None
        if restart is None:
            return
        restart.controller = self._build(restart.params)
        self.link.request_restart(restart)
        self._save_calibration(restart.params.following.tau)

    def _clear(self, req: Request, now_s: float) -> bytes:
        data = self._length(req, 3)
        if data != b"\xff\xff\xff":
            raise Nrc(Code.RequestOutOfRange)
        with self.link.lock:
            self.link.memory.clear()
        return b""

    def _read_dtc(self, req: Request, now_s: float) -> bytes:
        sub = req.subfunction
        mem = self.link.memory
        if sub in (0x01, 0x02):
            (mask,) = self._length(req, 1)
            with self.link.lock:
                found = mem.matching(mask)
            if sub == 0x01:
                return struct.pack(">BBBH", sub, AVAILABILITY_MASK, DTC_FORMAT_ISO14229,
                                   len(found))
            return bytes([sub, AVAILABILITY_MASK]) + b"".join(
                n.to_bytes(3, "big") + bytes([st]) for n, st in found)
        if sub in (0x04, 0x06):
            data = self._length(req, 4)
            number, record = int.from_bytes(data[:3], "big"), data[3]
            if number not in mem.by_number:
                raise Nrc(Code.RequestOutOfRange)
            with self.link.lock:
                state = mem.states[number]
                status, occurrences, snap = state.status, state.occurrences, state.snapshot
            head = bytes([sub]) + data[:3] + bytes([status])
            if sub == 0x04:
                if record not in (dids.SNAPSHOT_RECORD, 0xFF):
                    raise Nrc(Code.RequestOutOfRange)
                if snap is None:
                    return head
                return head + bytes([dids.SNAPSHOT_RECORD, len(dids.SNAPSHOT_DIDS)]) + b"".join(
                    struct.pack(">H", did) + dids.TABLE[did].encode(snap[dids.TABLE[did].name])
                    for did in dids.SNAPSHOT_DIDS)
            if record not in (dids.OCCURRENCE_RECORD, 0xFF):
                raise Nrc(Code.RequestOutOfRange)
            return head + bytes([dids.OCCURRENCE_RECORD, occurrences])
        self._length(req, 0, exact=False)
        raise Nrc(Code.SubFunctionNotSupported)
