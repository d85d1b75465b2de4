"""`lcacc run` on the embedded bus in lock-step: mode sequences, warnings, determinism."""

from __future__ import annotations

import csv
import math

import can

REQUIRED_KEYS = {
    "scenario", "controller", "clock", "interface", "channel", "sim_time_s", "wall_time_s",
    "ecu_cycles", "collision", "min_gap_m", "max_accel_mps2", "min_accel_mps2",
    "max_abs_jerk_step_mps3", "min_speed_kmh", "lane_change", "modes", "ecu_compute_us",
    "deadline_misses", "frames", "checks", "passed", "iso15622", "comfort", "time_gap",
    "opted_out",
}


def modes_of(summary: dict) -> list[str]:
    return [m for _, m in summary["modes"]]


def test_s1_changes_lane_under_lcacc_and_hands_over_to_acc(run_scenario):
    proc, s, out = run_scenario("s1")
    assert s.keys() >= REQUIRED_KEYS
    assert s["clock"] == "lockstep" and s["channel"] == "embedded"
    assert s["sim_time_s"] == 35.0 and s["ecu_cycles"] >= 700
    assert not s["collision"]
    modes = modes_of(s)
    i = modes.index("LCACC")
    assert "ACC" in modes[:i] and "ACC" in modes[i:]  # follow Lo, dual target, then new Lo
    lc = s["lane_change"]
    assert lc["intent_s"] < lc["start_s"] < lc["cross_s"] < lc["done_s"]
    assert lc["warning"] is False
    assert s["frames"]["rejected"] == 0 and s["frames"]["received"] > 0
    assert (out / "bus.blf").stat().st_size > 0
    # the run's page: its verdict and plots, named in the summary and the output
    assert s["report"] == "report.html" and "<svg" in (out / "report.html").read_text()
    assert f"report: {out / 'report.html'}" in proc.stdout
    rows = list(csv.DictReader((out / "trace.csv").open()))
    assert len(rows) == 700
    # never throttle and brake at once, as the plant received them
    assert not any(float(r["throttle_deg"]) > 0 and float(r["brake_pa"]) > 0 for r in rows)
    assert proc.returncode == (0 if s["passed"] else 1)
    # s1 never follows steadily (it changes lane 4 s in, then cruises at its set speed behind
    # a far Ld): the steady time gap says it judged nothing instead of passing; the chatter
    # over all driving and the steady cruise are judged
    checks = {c["name"]: c for c in s["checks"]}
    assert s["time_gap"]["following_windows"] == [] and s["comfort"]["steady_windows"]
    assert not checks["time_gap.steady_actual"]["judged"]
    assert ("--   time_gap.steady_actual: not judged (no steady following window)"
            in proc.stdout)
    assert checks["comfort.a_des_std_steady_mps2"]["judged"]
    assert checks["comfort.throttle_brake_switches_10s"]["judged"]
    assert "PASS comfort.throttle_brake_switches_10s: most throttle/brake switches in 10 s" \
        in proc.stdout


def test_s1_lockstep_trace_is_bit_identical_across_runs(cli, run_scenario, tmp_path):
    _, _, out = run_scenario("s1")
    again = tmp_path / "again"
    cli("run", "s1", "--quiet", "--out", str(again))
    assert (again / "trace.csv").read_bytes() == (out / "trace.csv").read_bytes()


def test_bus_log_holds_the_frames_of_both_nodes(run_scenario):
    _, s, out = run_scenario("s1")
    ids = set()
    n = 0
    with can.BLFReader(out / "bus.blf") as reader:
        for msg in reader:
            ids.add(msg.arbitration_id)
            n += 1
    from lcacc_ecu.can.contract import message_id

    for name in ("ECU_CMD", "ECU_STATUS", "OBJ_LO", "HOST_STATE", "HIL_SYNC", "ECU_DIAG"):
        assert message_id(name) in ids
    assert n == s["frames"]["on_bus"]


def test_unsafe_lane_change_warns_and_never_enters_lcacc(run_scenario):
    proc, s, out = run_scenario("unsafe_lane_change")
    assert "LCACC" not in modes_of(s)
    assert s["lane_change"]["warning"] is True
    rows = list(csv.DictReader((out / "trace.csv").open()))
    intent = s["lane_change"]["intent_s"]
    first_warning = min(float(r["t_s"]) for r in rows if r["warning"] == "1")
    assert 0 <= first_warning - intent <= 0.25  # within a few ECU cycles of the signal
    rd_bit = 1 << 3
    assert any(int(r["warning_mask"]) & rd_bit for r in rows)
    assert not s["collision"] and not math.isnan(s["min_speed_kmh"])
    assert proc.returncode == (0 if s["passed"] else 1)


def test_acc_baseline_uses_binary_weights(run_scenario):
    _, s, out = run_scenario("s1", "--controller", "acc")
    assert s["controller"] == "acc"
    rows = list(csv.DictReader((out / "trace.csv").open()))
    assert {float(r["lambda_lo"]) for r in rows} <= {0.0, 1.0}
    assert {float(r["lambda_ld"]) for r in rows} <= {0.0, 1.0}
