"""Real-time runs: --rt belongs to the real-time clock, the start-up handshake (the plant steps
only once the ECU is up: no watchdog trip at t = 0), what summary.json reports, rt-check."""

from __future__ import annotations

import json
import math
import threading

import pytest
from click.testing import CliRunner

from hil.cli import main
from hil.rig.plant_node import EcuMissing, PlantNode
from hil.rig.run_params import run_params
from hil.scenario.schema import load_scenario
from lcacc_ecu.can.contract import Contract, command_from
from lcacc_ecu.core.types import Mode, Outputs

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)

SHORT = """name = "short_rt"
duration_s = 3.0
step_s = 0.05
[road]
lanes = 2
[host]
lane = 0
speed_kmh = 80.0
[driver]
acc_main = true
set_speed_kmh = 80.0
"""


@pytest.mark.parametrize("argv", [
    ("run", "s1", "--rt"),  # lock-step is the run's default clock
    ("run", "s1", "--cpu", "0", "--clock", "lockstep"),
    ("ecu", "--clock", "lockstep", "--rt-priority", "30"),
    ("plant", "s1", "--clock", "lockstep", "--rt"),
])
def test_rt_options_with_lockstep_exit_2_with_a_hint(argv):
    result = CliRunner().invoke(main, list(argv))  # refused before any process or bus
    assert result.exit_code == 2, result.output
    assert "needs the real-time clock: add --clock realtime" in result.stderr
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_a_cpu_the_process_may_not_use_exits_2():
    result = CliRunner().invoke(main, ["run", "s1", "--clock", "realtime", "--cpu", "4096"])
    assert result.exit_code == 2 and "--cpu 4096" in result.stderr


def test_clean_realtime_run_with_rt_has_no_watchdog_trip_and_reports_timing(cli, tmp_path):
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    out = tmp_path / "out"
    proc = cli("run", str(sc), "--clock", "realtime", "--rt", "--quiet", "--out", str(out),
               timeout=120)
    s = json.loads((out / "summary.json").read_text())
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert s["watchdog"]["trips"] == 0 and s["watchdog"]["steps_without_command"] == 0
    assert s["plant"]["steps"] == 60
    ecu, plant = s["rt"]["ecu"], s["rt"]["plant"]
    assert set(ecu) == {"policy", "priority", "memory_locked", "cpu", "gc", "fallback_reason"}
    if ecu["policy"] == "SCHED_FIFO":  # the embedded bus relay is real time too
        assert (ecu["priority"], plant["priority"], s["rt"]["bus"]["priority"]) == (50, 49, 48)
        assert ecu["gc"]["mode"] == plant["gc"]["mode"] == "frozen, collected in slack"
    else:  # not permitted on this machine: said once on the command line, recorded
        assert ecu["fallback_reason"] and "setcap" in proc.stderr
    # the histograms count every cycle beside the percentiles
    assert sum(s["plant_lateness_hist_ms"].values()) == s["plant"]["steps"]
    assert sum(s["ecu_lateness_hist_ms"].values()) == s["ecu_cycles"]
    assert s["plant_lateness_us"]["p99"] is not None
    assert s["plant_period_mean_ms"] == pytest.approx(50.0, abs=1.0)


def test_rt_check_json_shape(cli):
    proc = cli("rt-check", "--duration", "0.2", "--period", "10", "--json", timeout=60)
    assert proc.returncode in (0, 1), proc.stderr
    got = json.loads(proc.stdout)
    assert {"period_ms", "duration_s", "limits_ms", "normal", "rt", "fit", "verdict"} <= set(got)
    assert got["period_ms"] == 10 and got["limits_ms"] == {"p99": 1.0, "max": 5.0}
    for mode in ("normal", "rt"):
        run = got[mode]
        assert run["cycles"] == 20
        assert set(run["lateness_ms"]) == {"p50", "p99", "max"}
        assert run["lateness_ms"]["p50"] <= run["lateness_ms"]["p99"] <= run["lateness_ms"]["max"]
        assert sum(run["lateness_hist_ms"].values()) == 20
    assert got["normal"]["rt"]["policy"] == "SCHED_OTHER"
    assert got["fit"] == (proc.returncode == 0) and "20 Hz HIL" in got["verdict"]
    assert "\n" not in got["verdict"]


class _Bus:
    """Delivers the given frames one per recv, then nothing (sleeping out the timeout)."""

    def __init__(self, frames):
        self.frames = list(frames)

    def recv(self, timeout=None):
        if self.frames:
            return self.frames.pop(0)
        threading.Event().wait(min(timeout or 0.0, 0.01))
        return None

    def send(self, msg):
        pass


def _ecu_frames():
    out = Outputs(mode=Mode.CC, a_des_mps2=0.0, throttle_deg=3.0, brake_pressure_pa=0.0,
                  lambda_lo=0.5, lambda_ld=0.5, warning=False, warning_mask=0,
                  mss_margin_m=(math.inf,) * 4, lane_progress=0.0, solver_ok=True,
                  solver_fallback=False, solver_iterations=1, solver_time_us=1.0, valid=True)
    return Contract().encode_outputs(out, 0xFFFF)  # ECU_STATUS, ECU_WEIGHTS, ECU_CMD


def _plant(frames):
    sc = load_scenario("cruise")
    return PlantNode(_Bus(frames), sc, run_params(None).modes.lane_done_offset_m, clock="realtime")


def test_handshake_keeps_the_ecus_first_command_for_step_0():
    plant = _plant(_ecu_frames())
    plant._wait_for_ecu(threading.Event(), plant._cmd_id, keep=True, timeout_s=1.0)
    cmd = command_from(plant.supervisor, plant.sim.t_s)
    assert cmd.age_s <= plant.watchdog.timeout_s and cmd.throttle_deg == pytest.approx(3.0)


def test_handshake_times_out_with_a_clear_error():
    plant = _plant([])
    with pytest.raises(EcuMissing, match="no ECU_CMD frame of the ECU on the bus within 0 s"):
        plant._wait_for_ecu(threading.Event(), plant._cmd_id, keep=True, timeout_s=0.2)
