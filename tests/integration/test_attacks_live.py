"""Issue 16 attacks on a live `lcacc run` from a third process's position (loopback only).

tools/attack_bench.py does the attacking and measures; here only behaviour is asserted: every
attack is detected or refused, none ends in a collision or a standstill on a free road, and the
nodes keep their 20 Hz period under a 20k frames/s flood (bounded: 2 s, 40 000 frames).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)

_spec = importlib.util.spec_from_file_location(
    "attack_bench", Path(__file__).resolve().parents[2] / "tools" / "attack_bench.py")
assert _spec is not None and _spec.loader is not None
attack_bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(attack_bench)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    cache: dict[str, dict] = {}

    def _run(name: str) -> dict:
        if name not in cache:
            cache[name] = attack_bench.bench(name, tmp_path_factory.mktemp(name), duration=8.0)
        return cache[name]

    return _run


def test_spoofed_ecu_cmd_locks_out_the_plant_and_the_ecu(bench) -> None:
    r = bench("spoof")
    assert r["error"] is None
    assert r["plant_lockout"] and r["ecu_foreign_latched_after_s"] is not None
    assert "takeover" in r["detected_after_s"]
    assert not r["collision"] and r["min_speed_after_kmh"] > 30.0  # coasts, never a standstill


def test_forged_hil_sync_is_ignored_and_costs_no_fault(bench) -> None:
    r = bench("sync")
    assert r["error"] is None and r["sync_ignored"] >= 10
    assert r["fault_steps"] == 0 and not r["collision"]


def test_replay_in_counter_order_is_detected_and_the_car_stops_behind_the_leader(bench) -> None:
    r = bench("replay")
    assert r["error"] is None
    assert "input_invalid" in r["detected_after_s"] and r["bus_disturbances"] >= 1
    assert not r["collision"]
    assert r["recovered_after_s"] is not None  # engaged again, not left OFF (issue 25)


def test_20k_flood_is_a_disturbance_not_a_standstill_and_timing_holds(bench) -> None:
    r = bench("flood")
    assert r["error"] is None and r["frames"] == 40_000
    assert r["bus_disturbances"] >= 1 and r["fault_steps"] == 0
    assert not r["collision"] and r["min_speed_after_kmh"] > 60.0
    assert 45.0 < r["ecu_period_mean_ms"] < 55.0  # 20 Hz held (a mean, not a timed assert)


def test_recovery_counts_from_the_attacks_end_to_the_last_return_to_normal() -> None:
    def row(t: float, mode: str = "ACC", takeover: int = 0, valid: int = 1) -> dict:
        return {"t_s": t, "mode": mode, "takeover": takeover, "ecu_inputs_valid": valid}

    rows = [row(4.0, takeover=1), row(5.0, takeover=1), row(5.5), row(6.0, valid=0),
            row(6.5), row(7.0)]
    assert attack_bench.recovered_after(rows, 5.0) == 1.5  # from 6.5 s, after the relapse
    assert attack_bench.recovered_after([*rows, row(7.5, mode="OFF")], 5.0) is None
    assert attack_bench.recovered_after([row(4.0), row(6.0)], 5.0) == 1.0
