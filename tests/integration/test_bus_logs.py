"""Bus logs of `lcacc run`: simulated time in lock-step, channel, direction, every format;
`lcacc replay` of those logs through a fresh ECU."""

from __future__ import annotations

import importlib.util
import json

import can
import pytest

from hil.rig.bus_log import RIG_SENT, log_format, open_reader
from hil.rig.replay import ReplayError, replay_log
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


def test_lockstep_logs_are_stamped_in_simulated_time(logged):
    run, paths = logged
    rows = read_trace(run / "trace.csv")
    sync = load_sync()
    for path in paths:
        msgs = frames(path)
        stamps = [m.timestamp for m in msgs]
        assert stamps == sorted(stamps), path.name
        syncs = [m for m in msgs if m.arbitration_id == sync.frame_id]
        assert len(syncs) == len(rows)
        for m, row in zip(syncs, rows, strict=True):  # HIL_SYNC at its own SIM_TIME = t_s
            sim = sync.decode(bytes(m.data))["SIM_TIME"]
            assert m.timestamp == pytest.approx(sim, abs=1e-5) == float(row["t_s"])
        # 20 s of drive span 20 s of log (not the 4 s of wall time the run took)
        assert stamps[-1] - stamps[0] == pytest.approx(19.95, abs=1e-3)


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
