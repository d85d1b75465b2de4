"""UDS on a real SocketCAN vcan0: the ECU process's server answers a udsoncan client over
can-isotp (single and multi-frame, flow control through the kernel), and its second socket
keeps the diagnostic IDs out of the node's receive filter."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from udsoncan.exceptions import TimeoutException
from udsoncan.services import DiagnosticSessionControl

from hil.third_node.diag_client import read_dids, uds_client, unlock
from lcacc_ecu.can.bus import BusOptions, open_bus
from lcacc_ecu.diag import dids
from lcacc_ecu.diag.addressing import RESPONSE
from lcacc_ecu.diag.security import SECRET_ENV

SECRET = bytes.fromhex("0123456789abcdef0123456789abcdef")  # this ECU's SecurityAccess secret


def test_uds_services_on_vcan0(vcan0, tmp_path) -> None:
    stats = tmp_path / "ecu.json"
    ecu = subprocess.Popen([sys.executable, "-m", "lcacc_ecu", "ecu", "-i", "socketcan", "-c",
                            vcan0, "--state-dir", str(tmp_path), "--stats-out", str(stats)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           env={**os.environ, SECRET_ENV: SECRET.hex()})
    bus = open_bus(BusOptions("socketcan", vcan0), ids=[RESPONSE])
    try:
        with uds_client(bus, 2.0, secret=SECRET) as client:
            end = time.monotonic() + 90
            while True:  # until the ECU is up (its first cycles are slow in the UML guest)
                try:
                    client.tester_present()
                    break
                except TimeoutException:
                    assert time.monotonic() < end and ecu.poll() is None
            time.sleep(0.5)
            client.conn.empty_rxqueue()  # a late answer to an earlier probe
            # VIN: a 20-byte response, first frame + flow control + consecutive frames
            values = read_dids(client, [dids.VIN, dids.MODE])
            assert values["vin"] == "WLCACC00000000001" and values["mode"] in ("OFF", "FAULT")
            # every DTC not yet tested-and-passed (mask 0xFF): 60+ DTCs, 240+ bytes, multi-frame
            assert len(client.get_dtc_by_status_mask(0xFF).service_data.dtcs) >= 60
            client.change_session(DiagnosticSessionControl.Session.extendedDiagnosticSession)
            unlock(client)
            client.write_data_by_identifier(dids.CAL_TIME_GAP, 2.0)
            assert read_dids(client, [dids.CAL_TIME_GAP]) == {"cal_time_gap": 2.0}
            client.conn.send(b"\x22\x12\x34")  # an unknown DID: requestOutOfRange
            assert client.conn.wait_frame(1.0, exception=True) == b"\x7f\x22\x31"
            client.conn.send(b"\x31\x01\xff\x00")  # RoutineControl: serviceNotSupported
            assert client.conn.wait_frame(1.0, exception=True) == b"\x7f\x31\x11"
    finally:
        bus.shutdown()
        ecu.send_signal(signal.SIGTERM)
        ecu.wait(15)
    s = json.loads(stats.read_text())
    assert s["rejected_by_kind"]["unknown"] == 0 and s["diag"]["requests"] >= 8
    assert json.loads((tmp_path / "calibration.json").read_text()) == {"time_gap_s": 2.0}
