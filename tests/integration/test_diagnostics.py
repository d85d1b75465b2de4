"""UDS diagnostics of the real ECU process on the embedded bus: every service from a udsoncan
client over can-isotp, a DTC set by a fault scenario that survives a kill and restart, the
security lockout, and a 100 Hz tester that leaves the lock-step loop's result unchanged."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from node_procs import start_node, stop_nodes
from udsoncan.exceptions import NegativeResponseException, TimeoutException
from udsoncan.services import DiagnosticSessionControl, ECUReset

from hil.bus.server import EmbeddedBus
from hil.third_node.diag_client import read_dids, read_dtcs, uds_client, unlock
from lcacc_ecu.can.bus import BusOptions, open_bus
from lcacc_ecu.diag import dids
from lcacc_ecu.diag.addressing import RESPONSE
from lcacc_ecu.diag.dtc import Status
from lcacc_ecu.diag.security import SECRET_ENV

pytestmark = [pytest.mark.serial,  # timing-sensitive: run alone (Makefile)
              pytest.mark.filterwarnings(  # a SIGKILLed client's broken pipe
                  "ignore::pytest.PytestUnhandledThreadExceptionWarning")]
EXTENDED = DiagnosticSessionControl.Session.extendedDiagnosticSession
POLLER = Path(__file__).resolve().parent / "uds_poller.py"
SECRET = bytes.fromhex("00112233445566778899aabbccddeeff")  # the test ECU's SecurityAccess secret
OBJ_LO_TIMEOUT = 0xD10087


def _tester_bus(url: str):
    return open_bus(BusOptions("remote", url), ids=[RESPONSE])


def _wait_ready(url: str, timeout_s: float = 60.0) -> None:
    """Until the ECU answers a TesterPresent (it imports numpy/scipy/osqp first)."""
    end = time.monotonic() + timeout_s
    bus = _tester_bus(url)
    try:
        with uds_client(bus, 1.0) as client:
            while True:
                try:
                    client.tester_present()
                    return
                except TimeoutException:
                    if time.monotonic() > end:
                        raise
    finally:
        bus.shutdown()


def _read_dtcs(url: str, mask: int) -> list[dict]:
    bus = _tester_bus(url)
    try:
        with uds_client(bus, 1.0) as client:
            return read_dtcs(client, mask)
    finally:
        bus.shutdown()


def _plant_steps(result: dict) -> int:
    return result["steps"]


def _nrc(call) -> int:
    with pytest.raises(NegativeResponseException) as exc:
        call()
    return exc.value.response.code


@pytest.fixture
def ecu_on_bus(tmp_path, monkeypatch):
    """A standalone ECU (real time) on an embedded bus: (url, state dir, stats file). Its
    SecurityAccess secret is :data:`SECRET`, in the environment of every tester started here."""
    monkeypatch.setenv(SECRET_ENV, SECRET.hex())
    state, stats = tmp_path / "state", tmp_path / "ecu.json"
    with EmbeddedBus() as eb:
        ecu = start_node("lcacc_ecu", "ecu", "-i", "remote", "-c", eb.url, "--state-dir",
                         str(state), "--stats-out", str(stats), "--serial", "SN-TEST",
                         log=tmp_path / "ecu.log")
        try:
            _wait_ready(eb.url)
            yield eb.url, state, stats
        finally:
            stop_nodes(ecu)


def test_lcacc_diag_names_why_the_ecu_refused(ecu_on_bus, cli) -> None:
    """UDS carries a code, not a reason: the CLI prints this ECU's reason beside it."""
    url, _, _ = ecu_on_bus
    res = cli("diag", "-i", "remote", "-c", url, "write", "cal_time_gap", "0.5")
    assert res.returncode == 1
    assert "RequestOutOfRange (0x31): only the calibration time gap" in res.stderr
    res = cli("diag", "-i", "remote", "-c", url, "--json", "write", "cal_time_gap", "0.5")
    doc = json.loads(res.stdout)
    assert doc["nrc"] == 0x31 and "tau_min_s" in doc["reason"]


def test_every_refusal_reason_names_a_real_service_and_code() -> None:
    from udsoncan import Response

    from lcacc_ecu.diag.server import REFUSAL_REASONS

    services = {0x10, 0x11, 0x14, 0x19, 0x22, 0x27, 0x2E, 0x3E}
    for (sid, code), text in REFUSAL_REASONS.items():
        assert sid in services and Response.Code.get_name(code) and text


def test_every_service_over_isotp_on_the_embedded_bus(ecu_on_bus) -> None:
    url, state, stats = ecu_on_bus
    bus = _tester_bus(url)
    try:
        with uds_client(bus, 1.0, secret=SECRET) as client:
            values = read_dids(client, [dids.VIN, dids.SOFTWARE_VERSION, dids.SERIAL,
                                        dids.MODE, dids.INPUT_VALID, dids.PARAMS_HASH])
            assert values["vin"] == "WLCACC00000000001" and values["serial"] == "SN-TEST"
            assert values["mode"] in ("OFF", "FAULT") and values["input_valid"] == 0
            assert len(values["params_hash"]) == 16
            resp = client.change_session(EXTENDED)
            assert resp.service_data.p2_server_max == 0.05
            unlock(client)
            client.write_data_by_identifier(dids.CAL_TIME_GAP, 1.8)
            time.sleep(0.3)  # the calibrated controller is built after the response
            assert read_dids(client, [dids.CAL_TIME_GAP]) == {"cal_time_gap": 1.8}
            assert _nrc(lambda: client.write_data_by_identifier(dids.CAL_TIME_GAP, 0.5)) == 0x31
            client.tester_present()
            client.ecu_reset(ECUReset.ResetType.hardReset)
            assert _nrc(lambda: client.ecu_reset(ECUReset.ResetType.keyOffOnReset)) == 0x12
            # a multi-frame response (flow control from the tester): every DTC, mask 0xFF
            listed = client.get_dtc_by_status_mask(0xFF).service_data.dtcs
            assert len(listed) >= 60
            client.clear_dtc(0xFFFFFF)
            assert _nrc(lambda: client.clear_dtc(0x000001)) == 0x31
            assert _nrc(lambda: client.request_seed(1)) == 0x7F  # default session after reset
            client.change_session(EXTENDED)
            for expected in (0x35, 0x35, 0x36):  # wrong keys: lockout
                client.request_seed(1)
                assert _nrc(lambda: client.send_key(2, b"\x00\x00\x00\x01")) == expected
            assert _nrc(lambda: client.request_seed(1)) == 0x37
            # raw requests the client library would not build
            for raw, nrc in ((b"\x22\x12\x34", 0x31), (b"\x22\xf1", 0x13), (b"\x31\x01", 0x11),
                             (b"\x19\x0a", 0x12)):
                client.conn.send(raw)
                assert client.conn.wait_frame(1.0, exception=True) == bytes([0x7F, raw[0], nrc])
        # functional 0x7DF, answers on 0x7E8 (single frames: can-isotp would send the flow
        # control of a longer answer to 0x7DF, ISO 15765-4 wants it on 0x7E0)
        with uds_client(bus, 1.0, functional=True) as functional:
            assert read_dids(functional, [dids.MODE])["mode"] in ("OFF", "FAULT")
            functional.tester_present()
            functional.conn.send(b"\x22\x12\x34")  # functional: no requestOutOfRange answer
            assert functional.conn.wait_frame(0.3) is None
    finally:
        bus.shutdown()
    assert json.loads((state / "calibration.json").read_text()) == {"time_gap_s": 1.8}
    # flushed every 2 s while running: wait for a flush taken after the session (one taken
    # during it counted 8 requests on a loaded machine)
    end, s = time.monotonic() + 10, {}
    while time.monotonic() < end:
        if stats.exists():
            s = json.loads(stats.read_text())
            if s["diag"]["requests"] >= 20:
                break
        time.sleep(0.1)
    assert s, "the ECU wrote no statistics"
    assert s["rejected_by_kind"]["unknown"] == 0  # the tester's frames never reached supervision
    assert s["diag"]["requests"] >= 20 and s["diag"]["frames"] >= 20


def test_dtc_from_fault_lo_lost_persists_across_a_kill_and_restart_and_clears(
        run_scenario, cli, tmp_path) -> None:
    proc, summary, out = run_scenario("fault_lo_lost")
    assert summary["passed"], proc.stderr
    stored = json.loads((out / "dtc.json").read_text())["dtcs"]["D10087"]
    assert stored["status"] & Status.CONFIRMED and stored["occurrences"] == 1
    assert stored["snapshot"]["ecu_time"] == pytest.approx(8.1, abs=0.5)  # dropped at 8 s
    assert stored["snapshot"]["input_valid"] & 1 == 0  # OBJ_LO (bit 0) invalid then
    state = tmp_path / "state"
    state.mkdir()
    (state / "dtc.json").write_bytes((out / "dtc.json").read_bytes())
    with EmbeddedBus() as eb:
        join = ("-i", "remote", "-c", eb.url)
        ecu = start_node("lcacc_ecu", "ecu", *join, "--state-dir", str(state))
        restarted = None
        try:
            _wait_ready(eb.url)
            (lo,) = [d for d in _read_dtcs(eb.url, 0x08) if d["dtc"] == "D10087"]
            assert lo["code"] == "U1100-87" and lo["name"] == "OBJ_LO timeout"
            # a new operation cycle: still pending and confirmed, not failed this cycle
            assert set(lo["status_bits"]) >= {"pending", "confirmed",
                                              "test_failed_since_last_clear"}
            assert "test_failed_this_operation_cycle" not in lo["status_bits"]
            assert lo["occurrences"] == 1 and lo["snapshot"]["mode"] in ("CC", "ACC")
            text = cli("diag", *join, "read-dtc", "--mask", "0x08")
            assert "U1100-87 (D10087) OBJ_LO timeout" in text.stdout and "confirmed" in text.stdout
            listed = json.loads(cli("diag", *join, "--json", "read-dtc", "--mask", "0x08").stdout)
            assert lo in listed  # --json prints what the library returns
            assert cli("diag", *join, "clear-dtc").returncode == 0
            time.sleep(1.0)  # written within FLUSH_S of the change
            ecu.send_signal(signal.SIGKILL)
            ecu.wait(5)
            restarted = start_node("lcacc_ecu", "ecu", *join, "--state-dir", str(state))
            _wait_ready(eb.url)
            assert "D10087" not in [d["dtc"] for d in _read_dtcs(eb.url, 0x08)]
        finally:
            stop_nodes(*(p for p in (ecu, restarted) if p is not None))
    assert "D10087" not in json.loads((state / "dtc.json").read_text())["dtcs"]


def test_a_100hz_tester_leaves_the_lockstep_loop_unchanged(run_scenario, tmp_path) -> None:
    """The same fault_lo_lost run as `lcacc run` but polled at 100 Hz (ReadDataByIdentifier,
    and an ECUReset the engaged ECU must refuse) by a tester process: the same trace, byte for
    byte, every plant step answered, no unknown frame."""
    _, _, ref_dir = run_scenario("fault_lo_lost")
    result, trace, stats = tmp_path / "plant.json", tmp_path / "trace.csv", tmp_path / "ecu.json"
    seen = tmp_path / "poller.json"
    with EmbeddedBus() as eb:
        join = ("-i", "remote", "-c", eb.url, "--clock", "lockstep")
        ecu = start_node("lcacc_ecu", "ecu", *join, "--stats-out", str(stats), "--state-dir",
                         str(tmp_path))
        _wait_ready(eb.url)
        poller = subprocess.Popen([sys.executable, str(POLLER), eb.url, "100", str(seen)],
                                  stdout=subprocess.PIPE, text=True)
        assert poller.stdout is not None and poller.stdout.readline().strip() == "ready"
        plant = start_node("hil", "plant", "fault_lo_lost", *join, "--result", str(result),
                           "--trace", str(trace), log=tmp_path / "plant.log")
        try:
            assert plant.wait(120) == 0
        finally:
            stop_nodes(poller, plant, ecu)
    assert json.loads(result.read_text())["watchdog"]["trips"] == 0
    assert trace.read_bytes() == (ref_dir / "trace.csv").read_bytes()
    s = json.loads(stats.read_text())
    assert s["lockstep_cycles"] == _plant_steps(json.loads(result.read_text())) > 0
    assert s["deadline_misses"] == 0 and s["diag"]["restarts"] == 0
    assert s["rejected_by_kind"]["unknown"] == 0
    polled = json.loads(seen.read_text())
    assert s["diag"]["requests"] >= len(polled["answers"]) >= 100
    assert "ACC" in polled["answers"] and polled["refused"] == [0x22]  # conditionsNotCorrect
