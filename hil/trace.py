"""The run trace: one row per ECU cycle, the one definition of its columns (trace.csv).

The plant writes it (:data:`TRUTH_COLUMNS` from the simulation's truth, :data:`ECU_COLUMNS`
as the plant decoded the ECU's frames), the judge and the analysis read it back with
:func:`read_trace`. Numbers are floats, :data:`STRING_COLUMNS` stay strings.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

#: The plant's truth at each step (hil.plant.simulation.Simulation.truth).
TRUTH_COLUMNS = (
    "t_s", "v_host_mps", "a_host_mps2", "lat_pos_m", "lane_index", "lane_progress",
    "turn_signal", "gap_lo_m", "gap_ld_m", "gap_ro_m", "gap_rd_m", "v_lo_mps", "v_ld_mps",
    "v_ro_mps", "v_rd_mps", "throttle_applied_deg", "brake_applied_pa", "engine_rpm", "gear",
    "collision", "lc_phase",
    # additions beyond the agreed set
    "x_host_m", "lat_vel_mps", "origin_lane", "dest_lane", "a_lo_mps2", "throttle_actual_deg",
    "brake_actual_pa", "set_speed_mps", "acc_main", "pedal_brake", "pedal_gas", "time_gap_set_s",
)
#: The ECU's outputs as the plant received them, its diagnostics, and the plant's watchdog.
ECU_COLUMNS = ("mode", "a_des_mps2", "throttle_deg", "brake_pa", "lambda_lo", "lambda_ld",
               "warning", "warning_mask", "ecu_valid", "ecu_inputs_valid", "degraded",
               "ecu_rejects", "ecu_input_valid", "ecu_spoofed", "watchdog", "takeover",
               "time_gap_eff_s", "cmd_lockout",  # cmd_lockout: second ECU_CMD sender, obeyed nobody
               # ECU_WEIGHTS: the applied plan (0 none, 1 following, 2 cruising) and the
               # tracking weights the MPC used for Lo, Ld and the set speed
               "mpc_plan", "w_lo_eff", "w_ld_eff", "w_cc_eff",
               # radar/V2V fusion (docs/v2v.md): ECU_STATUS.COOP, ECU_DIAG page V2V
               "coop", "sources", "v2v_age_lo_s", "v2v_loss")
TRACE_COLUMNS = (*TRUTH_COLUMNS, *ECU_COLUMNS)
STRING_COLUMNS = frozenset({"mode", "lc_phase"})


def read_trace(path: Path) -> list[dict[str, Any]]:
    """trace.csv back into rows with floats (strings for mode/phase)."""
    rows: list[dict[str, Any]] = []
    with path.open(newline="") as fh:
        for raw in csv.DictReader(fh):
            rows.append({k: (v if k in STRING_COLUMNS else float(v)) for k, v in raw.items()})
    return rows
