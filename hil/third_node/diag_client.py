"""The diagnostic tester behind `lcacc diag`: udsoncan's Client on a can-isotp connection.

The ISO-TP stack is can-isotp's ``NotifierBasedCanStack`` (physical 0x7E0 -> 0x7E8) on a
python-can bus; udsoncan's ``PythonIsoTpConnection`` carries the requests; DID codecs and the
SecurityAccess key come from the ECU's own tables (``lcacc_ecu.diag``), so tester and server
cannot disagree. Every function returns plain JSON-ready data for ``--json``.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from typing import Any, cast

import can
import isotp
import udsoncan
from udsoncan.client import Client
from udsoncan.connections import PythonIsoTpConnection
from udsoncan.services import DiagnosticSessionControl, ECUReset
from udsoncan.typing import ClientConfig

from lcacc_ecu.core.types import Mode
from lcacc_ecu.diag import dids
from lcacc_ecu.diag.addressing import (
    FUNCTIONAL_REQUEST,
    ISOTP_PARAMS,
    PHYSICAL_REQUEST,
    RESPONSE,
)
from lcacc_ecu.diag.dtc import Status
from lcacc_ecu.diag.monitor import dtc_text, ecu_dtc_table
from lcacc_ecu.diag.security import key_for

SESSIONS = {"default": DiagnosticSessionControl.Session.defaultSession,
            "extended": DiagnosticSessionControl.Session.extendedDiagnosticSession}
STATUS_NAMES = {int(s): (s.name or str(int(s))).lower() for s in Status}


class NoSecret(RuntimeError):
    """SecurityAccess asked for without the ECU's secret."""


def _key_algorithm(secret: bytes | None) -> Any:
    def key(level: int, seed: bytes, params: Any = None) -> bytes:
        if secret is None:
            raise NoSecret("SecurityAccess needs the ECU's secret: --uds-secret-file RUN/uds.key "
                           "or LCACC_UDS_SECRET")
        return key_for(bytes(seed), secret)
    return key


def client_config(timeout_s: float, secret: bytes | None = None) -> ClientConfig:
    """udsoncan configuration: our DIDs, snapshot/extended data layout, the key algorithm
    under the ECU's SecurityAccess ``secret`` (lcacc_ecu/diag/security.py)."""
    config = dict(udsoncan.configs.default_client_config)
    config.update({
        "data_identifiers": dids.codecs(),
        "request_timeout": timeout_s,
        "p2_timeout": timeout_s,
        # the ECU announces P2 = 50 ms; a HIL machine without a real-time kernel misses that
        # under load (docs/diagnostics.md), so the tester waits for its own timeout instead
        "use_server_timing": False,
        "extended_data_size": 1,
        "dtc_snapshot_did_size": 2,
        "security_algo": _key_algorithm(secret),
        "exception_on_unexpected_response": True,
    })
    return cast(ClientConfig, config)


@contextlib.contextmanager
def uds_client(bus: can.BusABC, timeout_s: float = 1.0,
           functional: bool = False, secret: bytes | None = None) -> Iterator[Client]:
    """A connected udsoncan client on ``bus`` (``functional``: requests to 0x7DF; ``secret``:
    the ECU's SecurityAccess secret, for unlocking)."""
    # udsoncan logs every failed request; the CLI reports them itself (no "last resort" echo)
    logging.getLogger().addHandler(logging.NullHandler())
    notifier = can.Notifier(bus, [], timeout=0.05)
    address = isotp.Address(isotp.AddressingMode.Normal_11bits,
                            txid=FUNCTIONAL_REQUEST if functional else PHYSICAL_REQUEST,
                            rxid=RESPONSE)
    stack = isotp.NotifierBasedCanStack(bus, notifier, address=address,
                                        params=dict(ISOTP_PARAMS))
    try:
        with Client(PythonIsoTpConnection(stack),
                    config=client_config(timeout_s, secret)) as client:
            yield client
    finally:
        notifier.stop()


def status_bits(status: int) -> list[str]:
    return [name for bit, name in STATUS_NAMES.items() if status & bit]


def service_data(response: Any) -> Any:
    """The decoded data of a positive response (udsoncan returns None only when the positive
    response was suppressed, which this tester never asks for)."""
    if response is None:
        raise udsoncan.exceptions.TimeoutException("the ECU sent no response data")
    return response.service_data


def read_dtcs(client: Client, mask: int) -> list[dict[str, Any]]:
    """Every DTC matching ``mask`` with its status, snapshot and occurrence counter."""
    names = {d.number: d.name for d in ecu_dtc_table()}
    found = service_data(client.get_dtc_by_status_mask(mask)).dtcs
    out = []
    for dtc in found:
        status = dtc.status.get_byte_as_int()
        snap_resp = client.get_dtc_snapshot_by_dtc_number(dtc.id, dids.SNAPSHOT_RECORD)
        snapshot: dict[str, Any] = {}
        for d in service_data(snap_resp).dtcs:
            for s in d.snapshots:
                snapshot[dids.TABLE[s.did].name] = s.data
        ext = client.get_dtc_extended_data_by_dtc_number(dtc.id, dids.OCCURRENCE_RECORD,
                                                         data_size=1)
        occurrences = None
        for d in service_data(ext).dtcs:
            for e in d.extended_data:
                occurrences = e.raw_data[0]
        if "mode" in snapshot:
            snapshot["mode"] = _mode_name(snapshot["mode"])
        out.append({"dtc": f"{dtc.id:06X}", "code": dtc_text(dtc.id),
                    "name": names.get(dtc.id, "unknown"), "status": status,
                    "status_bits": status_bits(status), "occurrences": occurrences,
                    "snapshot": snapshot or None})
    return out


def _mode_name(value: int) -> str:
    try:
        return Mode(value).name
    except ValueError:
        return str(value)


def read_dids(client: Client, numbers: list[int]) -> dict[str, Any]:
    values = client.read_data_by_identifier(numbers).service_data.values
    out: dict[str, Any] = {}
    for did in numbers:
        d = dids.TABLE.get(did)
        value = values[did]
        if did == dids.MODE:
            value = _mode_name(value)
        out[d.name if d else f"{did:04X}"] = value
    return out


def unlock(client: Client) -> None:
    """Extended session, then SecurityAccess level 1."""
    client.change_session(SESSIONS["extended"])
    client.unlock_security_access(1)


def write_did(client: Client, did: int, value: Any) -> None:
    """Extended session, unlock, WriteDataByIdentifier: one tester sequence."""
    unlock(client)
    client.write_data_by_identifier(did, value)


def session(client: Client, name: str) -> dict[str, Any]:
    data = client.change_session(SESSIONS[name]).service_data
    p2, p2_star = getattr(data, "p2_server_max", None), getattr(data, "p2_star_server_max", None)
    return {"session": name, "p2_ms": None if p2 is None else round(p2 * 1e3),
            "p2_star_ms": None if p2_star is None else round(p2_star * 1e3)}


def hard_reset(client: Client) -> None:
    client.ecu_reset(ECUReset.ResetType.hardReset)


def tester_present(client: Client) -> None:
    """TesterPresent with the suppress-positive-response bit (no answer expected)."""
    with client.suppress_positive_response(wait_nrc=False):
        client.tester_present()
