"""The ECU and the plant as separate processes on a real SocketCAN vcan0.

s1 in lock-step must give the same result as on the embedded bus (its golden trace), and the
same run with --secoc (CAN FD, authenticated) a bit-identical trace; a lane change runs in
real time too (fault_camera_lost, 20 s: s2's 95 s and s1's 35 s were more of the CI's 15
minutes for the same path); the kernel filters what each node receives; the bus log is
complete.
"""

from __future__ import annotations

import gzip
import json
import socket
import struct
import subprocess
import sys
from pathlib import Path

import can
import pytest

from hil.trace import first_difference
from lcacc_ecu.can.bus import BusOptions, open_bus
from lcacc_ecu.can.contract import ECU_CONSUMED, PLANT_CONSUMED, message_id

# Facts of a run that do not depend on the transport (wall-clock measures do). Not
# ``ecu_cycles``: it counts the cycles the ECU free-ran before the plant's first sync too
# (one every period after 0.5 s of silence), so it moves with how fast the plant starts -
# 702 against 701 in one CI run on the 1-CPU guest. The lock-step cycles are the trace's rows.
TRANSPORT_FREE = ("scenario", "controller", "clock", "sim_time_s", "collision",
                  "min_gap_m", "max_accel_mps2", "min_accel_mps2", "max_abs_jerk_step_mps3",
                  "min_speed_kmh", "lane_change", "modes", "iso15622", "comfort", "time_gap",
                  "checks", "passed")


GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden"


def lcacc_run(scenario: str, out: Path, *args: str) -> dict:
    proc = subprocess.run([sys.executable, "-m", "hil", "run", scenario, "--quiet",
                           "--out", str(out), *args],
                          capture_output=True, text=True, timeout=300, check=False)
    assert (out / "summary.json").exists(), proc.stderr
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def s1_runs(tmp_path_factory, vcan0):
    """s1 lock-step on vcan0 with the classic frames and with --secoc (CAN FD). The embedded
    bus's s1 is the golden trace (tests/integration/test_golden_traces.py pins it): comparing
    with it costs no third run inside the guest."""
    vcan = tmp_path_factory.mktemp("s1-vcan")
    secured = tmp_path_factory.mktemp("s1-vcan-secoc")
    return (lcacc_run("s1", vcan, "--interface", "socketcan", "--channel", vcan0), vcan,
            lcacc_run("s1", secured, "--interface", "socketcan", "--channel", vcan0,
                      "--secoc", "--no-report"), secured)


def test_s1_lockstep_on_vcan0_matches_the_embedded_bus(s1_runs):
    on_vcan, vcan_dir, _, _ = s1_runs
    assert on_vcan["interface"] == "socketcan" and on_vcan["channel"] == "vcan0"
    assert on_vcan["error"] is None and on_vcan["passed"]
    want = gzip.decompress((GOLDEN / "s1.trace.csv.gz").read_bytes()).decode()
    assert first_difference((vcan_dir / "trace.csv").read_text(), want) is None
    assert on_vcan["frames"]["rejected"] == 0


def test_s1_with_secoc_on_vcan0_sends_fd_frames_and_drives_identically(s1_runs):
    """--secoc on a real vcan0 (MTU 72): every contract frame on the wire is a 16-byte CAN FD
    frame, the log has them all, and the run is the classic one, trace bit for bit."""
    on_vcan, vcan_dir, secured, secured_dir = s1_runs
    assert secured["error"] is None and secured["passed"]
    assert secured["security"]["secoc"]["ecu"]["rejected"] == {"auth": 0, "freshness": 0}
    assert {k: secured[k] for k in TRANSPORT_FREE} == {k: on_vcan[k] for k in TRANSPORT_FREE}
    assert (secured_dir / "trace.csv").read_bytes() == (vcan_dir / "trace.csv").read_bytes()
    with can.BLFReader(secured_dir / "bus.blf") as reader:
        frames = list(reader)
    contract = {message_id(n) for n in (*ECU_CONSUMED, *PLANT_CONSUMED)}
    on_wire = [f for f in frames if f.arbitration_id in contract]
    assert on_wire and all(f.is_fd and len(f.data) == 16 for f in on_wire)
    assert len(frames) == secured["frames"]["on_bus"]


def test_bus_log_on_vcan0_is_complete(s1_runs):
    on_vcan, vcan_dir, _, _ = s1_runs
    with can.BLFReader(vcan_dir / "bus.blf") as reader:
        logged = sum(1 for _ in reader)
    plant_sent = on_vcan["plant"]["frames_sent"]
    ecu_sent = on_vcan["frames"]["sent"]
    assert logged == plant_sent + ecu_sent == on_vcan["frames"]["on_bus"]


def test_a_lane_change_in_real_time_on_vcan0(tmp_path, vcan0):
    """fault_camera_lost: s1's lane change in 20 s, the lane camera dropped for 1.5 s in the
    middle of it (s1 itself took 15 s more of the CI's budget for the same path)."""
    s = lcacc_run("fault_camera_lost", tmp_path, "--interface", "socketcan", "--channel",
                  vcan0, "--clock", "realtime", "--no-report")
    assert s["clock"] == "realtime" and s["error"] is None
    assert s["sim_time_s"] == pytest.approx(20.0)
    assert s["wall_time_s"] >= 20.0  # paced by absolute deadlines: never faster than real time
    # (its period and lateness are measured and reported, not asserted: they are the machine's)
    assert s["ecu_period_mean_ms"] is not None and s["ecu_cycles"] > 0
    assert not s["collision"]
    assert "LCACC" in [m for _, m in s["modes"]]


def _kernel_filters(bus: can.BusABC) -> set[tuple[int, int]]:
    """The CAN_RAW_FILTER list installed in the kernel for the bus's socket."""
    sock: socket.socket = bus.socket  # type: ignore[attr-defined]
    raw = sock.getsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, 512)
    return {struct.unpack_from("=II", raw, i) for i in range(0, len(raw), 8)}


def test_kernel_receive_filters_pass_exactly_the_consumed_ids(vcan0):
    opts = BusOptions(interface="socketcan", channel=vcan0, bitrate=None)
    ecu = open_bus(opts, consumed=ECU_CONSUMED)
    sender = can.Bus(interface="socketcan", channel=vcan0)
    try:
        installed = {can_id & socket.CAN_EFF_MASK for can_id, _mask in _kernel_filters(ecu)}
        assert installed == {message_id(n) for n in ECU_CONSUMED}
        not_consumed = message_id(PLANT_CONSUMED[0])  # ECU_CMD: the ECU's own output
        consumed = message_id("OBJ_LO")
        for frame_id in (not_consumed, consumed):
            sender.send(can.Message(arbitration_id=frame_id, data=bytes(8),
                                    is_extended_id=False))
        # read the raw socket: only what the kernel let through can arrive
        sock: socket.socket = ecu.socket  # type: ignore[attr-defined]
        sock.settimeout(1.0)
        can_id = struct.unpack_from("=I", sock.recv(16))[0] & socket.CAN_EFF_MASK
        assert can_id == consumed
        sock.settimeout(0.2)
        with pytest.raises(TimeoutError):
            sock.recv(16)
    finally:
        sender.shutdown()
        ecu.shutdown()
