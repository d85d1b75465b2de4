"""Bus logs of `lcacc run`: the run's start plus simulated time in lock-step, channel,
direction, every format, as stock tools read them; `lcacc replay` of those logs through a
fresh ECU."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess

import can
import pytest

from hil.bus.log import RIG_SENT, log_format, open_reader
from hil.logs.replay import ReplayError, replay_log
from hil.trace import read_trace
from lcacc_ecu.can.contract import message_id
from lcacc_ecu.core.params import Params

FORMATS = ["x.asc", "x.log", "x.trc", "x.csv", "x.asc.gz", "x.run.log.gz"]
if importlib.util.find_spec("asammdf") is not None:
    FORMATS.append("x.mf4")
DIRECTION = (".blf", ".asc", ".log", ".trc", ".mf4")  # formats with a Tx/Rx field


@pytest.fixture(scope="module")
def logged(cli, tmp_path_factory):
    """A 20 s lock-step run logged in every format at once."""
    tmp = tmp_path_factory.mktemp("logs")
    logs = [tmp / f for f in FORMATS]
    proc = cli("run", "unsafe_lane_change", "--quiet", "--out", str(tmp / "run"),
               *[a for p in logs for a in ("--log", str(p))])
    assert proc.returncode in (0, 1), proc.stderr
    return tmp / "run", [tmp / "run" / "bus.blf", *logs]


def frames(path):
    with open_reader(path) as reader:
        return list(reader)


def test_lockstep_logs_are_stamped_at_the_run_start_plus_simulated_time(logged):
    run, paths = logged
    rows = read_trace(run / "trace.csv")
    summary = json.loads((run / "summary.json").read_text())
    epoch = summary["bus_log"]["epoch_s"]
    assert summary["bus_log"]["clock"] == "simulated"
    assert abs(epoch - (run / "summary.json").stat().st_mtime) < 600  # today, not 1970
    sync = load_sync()
    for path in paths:
        msgs = frames(path)
        stamps = [m.timestamp for m in msgs]
        assert stamps == sorted(stamps), path.name
        # python-can's ASC reader gives times relative to the file's start (its header holds
        # the date); every other reader the absolute time
        base = 0.0 if log_format(path) == ".asc" else epoch
        syncs = [m for m in msgs if m.arbitration_id == sync.frame_id]
        assert len(syncs) == len(rows)
        for m, row in zip(syncs, rows, strict=True):  # HIL_SYNC at its own SIM_TIME = t_s
            sim = sync.decode(bytes(m.data))["SIM_TIME"]
            assert m.timestamp - base == pytest.approx(sim, abs=1e-3)
            assert sim == pytest.approx(float(row["t_s"]), abs=1e-5)
        # 20 s of drive span 20 s of log (not the 4 s of wall time the run took)
        assert stamps[-1] - stamps[0] == pytest.approx(19.95, abs=1e-3)


def test_headers_show_when_the_run_happened(logged):
    import datetime

    run, paths = logged
    epoch = json.loads((run / "summary.json").read_text())["bus_log"]["epoch_s"]
    start = datetime.datetime.fromtimestamp(epoch)
    asc = next(p for p in paths if p.name == "x.asc").read_text().splitlines()
    assert asc[0].startswith("date ") and start.strftime("%b %d") in asc[0]
    assert any(line.startswith("Begin Triggerblock") and start.strftime("%H:%M:%S") in line
               for line in asc[:6])
    with can.BLFReader(run / "bus.blf") as blf:
        assert abs(blf.start_timestamp - epoch) < 1.0
        assert blf.stop_timestamp - blf.start_timestamp == pytest.approx(19.95, abs=0.01)
    mf4 = next((p for p in paths if p.suffix == ".mf4"), None)
    if mf4 is not None:  # asammdf's time axis: the measurement's start plus 0..19.95 s
        from asammdf import MDF

        mdf = MDF(mf4)
        try:
            assert abs(mdf.start_time.timestamp() - epoch) < 1.0
        finally:
            mdf.close()


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils not installed")
def test_can_utils_convert_the_log_with_one_header_and_the_frames_in_place(logged, tmp_path):
    """can-utils' log2asc repeated its header 310 times and put 10,426 frames 1 s early on
    logs stamped at 1970 + t_s; asc2log takes its output back to the same frames, spaced as
    recorded (asc2log cannot read the date back without an en_US locale: it restarts the log
    at the current time, its own limitation)."""
    _, paths = logged
    log = next(p for p in paths if p.name == "x.log")
    asc = tmp_path / "x.asc"
    subprocess.run(["log2asc", "-I", str(log), "-O", str(asc), "can0"], check=True)
    text = asc.read_text().splitlines()
    assert sum(line.startswith("date ") for line in text) == 1
    original = frames(log)
    rows = [line.split() for line in text if line[:1] == " " and " d " in line]
    assert len(rows) == len(original)
    for row, m in zip(rows, original, strict=True):  # ASC times: seconds since the first frame
        assert float(row[0]) == pytest.approx(m.timestamp - original[0].timestamp, abs=2e-6)
    back = tmp_path / "back.log"
    subprocess.run(["asc2log", "-I", str(asc), "-O", str(back)], check=True,
                   capture_output=True)
    again = [line.split() for line in back.read_text().splitlines()]
    assert [r[2] for r in again] == [f"{m.arbitration_id:03X}#{bytes(m.data).hex().upper()}"
                                     for m in original]
    t = [float(r[0].strip("()")) for r in again]
    assert t[-1] - t[0] == pytest.approx(19.95, abs=1e-3)


def load_sync():
    from lcacc_ecu.can.dbc import load_database

    return load_database().get_message_by_name("HIL_SYNC")


def test_every_format_holds_the_same_frames_with_channel_and_direction(logged):
    _, paths = logged
    ref = [(m.arbitration_id, bytes(m.data)) for m in frames(paths[0])]
    ecu_cmd = message_id("ECU_CMD")
    for path in paths:
        msgs = frames(path)
        assert [(m.arbitration_id, bytes(m.data)) for m in msgs] == ref, path.name
        fmt = log_format(path)
        if fmt in DIRECTION:
            assert all(m.is_rx == (m.arbitration_id not in RIG_SENT) for m in msgs), path.name
            assert any(m.arbitration_id == ecu_cmd and m.is_rx for m in msgs)
        if fmt in (".blf", ".asc", ".trc", ".mf4"):  # CAN 1 in the file; python-can's TRC
            assert {m.channel for m in msgs} == {1 if fmt == ".trc" else 0}, path.name  # reader
            # does not count from 0 as the others do
        if fmt == ".log":
            assert {m.channel for m in msgs} == {"can0"}


def test_replay_of_every_format_is_identical(logged):
    _, paths = logged
    for path in paths:
        result = replay_log(path, Params())
        assert result["lockstep"] and result["identical"], (path.name, result)
        assert result["cycles"] == 400
        assert result["commands_compared"] == result["commands_identical"] == 800
        assert set(result["max_abs_diff"].values()) == {0.0}


def test_replay_reports_where_another_controller_diverges(run_scenario):
    _, _, s1 = run_scenario("s1")
    out = replay_log(s1 / "bus.blf", Params().replace(controller="acc"))
    assert not out["identical"]
    assert out["commands_identical"] < out["commands_compared"] == 1400
    first = out["first_divergence"]
    assert first["signal"].startswith(("ECU_CMD.", "ECU_STATUS."))
    assert first["recorded"] != first["replayed"] and first["t_s"] > 0
    assert out["max_abs_diff"]["ECU_CMD.A_DES"] > 0.1
    # a tolerance above every difference accepts it
    assert replay_log(s1 / "bus.blf", Params().replace(controller="acc"), 1e9)["identical"]


def test_replay_cli_exit_codes(cli, logged, run_scenario, tmp_path):
    _, paths = logged
    proc = cli("replay", str(paths[1]), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["first_divergence"] is None
    _, _, s1 = run_scenario("s1")
    proc = cli("replay", str(s1 / "bus.blf"), "--controller", "acc")
    assert proc.returncode == 1 and "first divergence at t = " in proc.stdout, proc.stdout
    bad = tmp_path / "bad.blf"
    bad.write_bytes(b"not a log at all")
    proc = cli("replay", str(bad))
    assert proc.returncode == 2 and "not a readable CAN log" in proc.stderr, proc.stderr


def test_unusable_logs_are_named(run_scenario, tmp_path):
    _, _, s1 = run_scenario("s1")
    empty = tmp_path / "empty.asc"
    with can.Logger(empty):
        pass
    for path, why in ((tmp_path / "missing.asc", "no such file"),
                      (s1 / "trace.csv", "not a readable CAN log"),
                      (empty, "no ECU_CMD/ECU_STATUS")):
        with pytest.raises(ReplayError, match=why):
            replay_log(path, Params())


def test_run_rejects_an_unknown_log_format(cli, tmp_path):
    proc = cli("run", "s1", "--quiet", "--out", str(tmp_path / "o"), "--log",
               str(tmp_path / "x.pcap"))
    assert proc.returncode == 2 and "unknown log format .pcap" in proc.stderr
    assert not (tmp_path / "o").exists()
