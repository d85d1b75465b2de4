"""The ECU and the plant as separate processes on a real SocketCAN vcan0.

s1 in lock-step must give the same result as on the embedded bus, with a bit-identical trace;
s1 runs in real time too (a lane change under the wall clock; s2's 95 s were 60 s more of the
CI's 15 minutes for the same path); the kernel filters what each node receives; the bus log is
complete.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
from pathlib import Path

import can
import pytest

from lcacc_ecu.can.bus import BusOptions, open_bus
from lcacc_ecu.can.contract import ECU_CONSUMED, PLANT_CONSUMED, message_id

# Facts of a run that do not depend on the transport (wall-clock measures do).
TRANSPORT_FREE = ("scenario", "controller", "clock", "sim_time_s", "ecu_cycles", "collision",
                  "min_gap_m", "max_accel_mps2", "min_accel_mps2", "max_abs_jerk_step_mps3",
                  "min_speed_kmh", "lane_change", "modes", "iso15622", "comfort", "time_gap",
                  "checks", "passed")


def lcacc_run(scenario: str, out: Path, *args: str) -> dict:
    proc = subprocess.run([sys.executable, "-m", "hil", "run", scenario, "--quiet",
                           "--out", str(out), *args],
                          capture_output=True, text=True, timeout=300, check=False)
    assert (out / "summary.json").exists(), proc.stderr
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def s1_runs(tmp_path_factory, vcan0):
    vcan = tmp_path_factory.mktemp("s1-vcan")
    embedded = tmp_path_factory.mktemp("s1-embedded")
    return (lcacc_run("s1", vcan, "--interface", "socketcan", "--channel", vcan0), vcan,
            lcacc_run("s1", embedded), embedded)


def test_s1_lockstep_on_vcan0_matches_the_embedded_bus(s1_runs):
    on_vcan, vcan_dir, embedded, embedded_dir = s1_runs
    assert on_vcan["interface"] == "socketcan" and on_vcan["channel"] == "vcan0"
    assert on_vcan["error"] is None
    assert {k: on_vcan[k] for k in TRANSPORT_FREE} == {k: embedded[k] for k in TRANSPORT_FREE}
    assert (vcan_dir / "trace.csv").read_bytes() == (embedded_dir / "trace.csv").read_bytes()
    assert on_vcan["frames"]["rejected"] == 0


def test_bus_log_on_vcan0_is_complete(s1_runs):
    on_vcan, vcan_dir, _, _ = s1_runs
    with can.BLFReader(vcan_dir / "bus.blf") as reader:
        logged = sum(1 for _ in reader)
    plant_sent = on_vcan["plant"]["frames_sent"]
    ecu_sent = on_vcan["frames"]["sent"]
    assert logged == plant_sent + ecu_sent == on_vcan["frames"]["on_bus"]


def test_s1_in_real_time_on_vcan0(tmp_path, vcan0):
    s = lcacc_run("s1", tmp_path, "--interface", "socketcan", "--channel", vcan0,
                  "--clock", "realtime")
    assert s["clock"] == "realtime" and s["error"] is None
    assert s["sim_time_s"] == pytest.approx(35.0)
    assert s["wall_time_s"] >= 35.0  # paced by absolute deadlines: never faster than real time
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
