"""Fail-safe perception (issue 25): a vehicle that was there and went silent is unverified,
never absent, until evidence says its zone is empty."""

from __future__ import annotations

import csv
from pathlib import Path

from hil.rig.inproc import run_inproc
from hil.rig.launcher import RunConfig
from hil.scenario.schema import load_scenario
from lcacc_ecu.core.types import Degraded, Role

SCENARIO = Path(__file__).resolve().parents[1] / "data" / "security" / "blind_spot_v2v_lost.toml"


def test_a_blind_spot_car_whose_v2v_drops_blocks_the_lane_change(tmp_path):
    """Rd beside the host, seen by V2V alone, V2V_RD dropped from 3 s, signal left at 4 s.
    Before: Rd absent, no warning, LCACC into the left lane beside it (warning 2.5 s late,
    lane changed). Now: REAR lost from the V2V timeout on, the warning at the signal, the
    driver aborts, the lane is kept."""
    result = run_inproc(RunConfig(load_scenario(str(SCENARIO)), str(SCENARIO),
                                  out_dir=tmp_path / "out"))
    s = result.summary
    assert s["passed"], [c for c in s["checks"] if not c["passed"]]
    with (tmp_path / "out" / "trace.csv").open() as f:
        rows = list(csv.DictReader(f))
    rd_radar = 1 << (2 * Role.RD)  # ECU_DIAG SOURCES: the radar reports Rd
    after = [r for r in rows if float(r["t_s"]) >= 3.4]  # V2V_RD timed out (0.25 s)
    # never "absent": REAR lost until the corner radar takes Rd over (the gap grows to its view)
    # (SOURCES rides on ECU_DIAG, every second cycle: up to two rows behind ECU_STATUS)
    seen = next(i for i, r in enumerate(after) if int(r["sources"]) & rd_radar)
    # (it comes within the radar's view at ~5.3 s as the gap grows; the signal is at 4 s)
    assert float(after[seen]["t_s"]) > 4.5
    assert all(int(r["degraded"]) & Degraded.REAR for r in after[:seen - 2])
    assert all(r["mode"] != "LCACC" for r in rows)
    assert any(r["warning"] == "1" for r in rows if 4.0 <= float(r["t_s"]) <= 4.5)
