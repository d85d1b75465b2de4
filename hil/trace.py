"""The run trace: one row per ECU cycle, the one definition of its columns (trace.csv).

The plant writes it (:data:`TRUTH_COLUMNS` from the simulation's truth, :data:`ECU_COLUMNS`
as the plant decoded the ECU's frames), the judge and the analysis read it back with
:func:`read_trace`. Numbers are floats, :data:`STRING_COLUMNS` stay strings.
:func:`first_difference` compares a trace with a reference field by field (the golden tests).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: A trace row as :func:`read_trace` returns it (column -> float, or str for
#: :data:`STRING_COLUMNS`): what the judge and the analysis take.
Row = Mapping[str, Any]



class MissingColumn(KeyError):
    """A check or a report asked a trace row for a column it does not have: a trace of an
    older rig, or a row built by hand. Raised, never read as 0, so nothing is judged on a
    value nobody recorded."""

    def __str__(self) -> str:
        return str(self.args[0])


def _value(row: Row, column: str) -> Any:
    try:
        return row[column]
    except KeyError:
        raise MissingColumn(f"trace row without column {column!r} (t_s = "
                            f"{row.get('t_s', '?')}; the columns: hil.trace.TRACE_COLUMNS)") \
            from None


def number(row: Row, column: str) -> float:
    """``row[column]`` as a float; :class:`MissingColumn` when the row lacks it (the judge's
    per-row read, ~100,000 calls an s1 run: :func:`_value` only when the column is missing)."""
    try:
        return float(row[column])
    except KeyError:
        return float(_value(row, column))


def text(row: Row, column: str) -> str:
    """``row[column]`` as a string (mode, lc_phase, profile); :class:`MissingColumn` when the
    row lacks it."""
    return str(_value(row, column))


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
               "profile",  # ECU_WEIGHTS.PROFILE: the calibration the ECU runs (--profile)
               # radar/V2V fusion (docs/v2v.md): ECU_STATUS.COOP, ECU_DIAG page V2V
               "coop", "sources", "v2v_age_lo_s", "v2v_loss",
               # ECU_AEB: the emergency-brake function's stage (0 off, 1 warning, 2 partial,
               # 3 full), its demanded deceleration, the required deceleration, the TTC
               "aeb_stage", "aeb_demand_mps2", "aeb_need_mps2", "ttc_s")
TRACE_COLUMNS = (*TRUTH_COLUMNS, *ECU_COLUMNS)
STRING_COLUMNS = frozenset({"mode", "lc_phase", "profile"})
#: Columns that hold a decision, a count, a flag or a name: equal or different, never close.
DISCRETE_COLUMNS = frozenset({
    "t_s", "lane_index", "turn_signal", "gear", "collision", "lc_phase", "origin_lane",
    "dest_lane", "acc_main", "pedal_brake", "pedal_gas", "mode", "warning", "warning_mask",
    "ecu_valid", "ecu_inputs_valid", "degraded", "ecu_rejects", "ecu_input_valid",
    "ecu_spoofed", "watchdog", "takeover", "cmd_lockout", "mpc_plan", "coop", "sources",
    "profile", "aeb_stage",
})
#: How close a float column must stay to its reference (``math.isclose``): the last bits a
#: CPU's libm or BLAS kernels round differently, amplified by a closed loop, and no more - a
#: behaviour change moves a bus-quantised command by its resolution (A_DES 0.01 m/s^2) and the
#: truth after it by far more than this.
FLOAT_REL_TOL, FLOAT_ABS_TOL = 1e-9, 1e-6


@dataclass(frozen=True)
class TraceDifference:
    """Where a trace first departs from its reference (``row`` 1 is the first data row)."""

    row: int
    t_s: str
    column: str
    got: str
    want: str

    def __str__(self) -> str:
        where = f"row {self.row} (t = {self.t_s} s)" if self.row else "the header"
        return (f"first difference at {where}, column {self.column}: got {self.got}, "
                f"want {self.want}")


def _same(column: str, got: str, want: str) -> bool:
    if got == want:
        return True
    if column in DISCRETE_COLUMNS:
        return False
    try:
        g, w = float(got), float(want)
    except ValueError:
        return False
    if math.isnan(g) or math.isnan(w):
        return math.isnan(g) and math.isnan(w)
    return math.isclose(g, w, rel_tol=FLOAT_REL_TOL, abs_tol=FLOAT_ABS_TOL)


def first_difference(got: str, want: str) -> TraceDifference | None:
    """Compare two trace.csv texts field by field (openpilot's process_replay way): the same
    columns, the same rows, :data:`DISCRETE_COLUMNS` exactly, the other columns within
    :data:`FLOAT_REL_TOL`/:data:`FLOAT_ABS_TOL`. None when they agree."""
    g_rows, w_rows = list(csv.reader(io.StringIO(got))), list(csv.reader(io.StringIO(want)))
    g_head, w_head = (g_rows or [[]])[0], (w_rows or [[]])[0]
    if g_head != w_head:
        missing = [c for c in w_head if c not in g_head] or "none"
        extra = [c for c in g_head if c not in w_head] or "none"
        return TraceDifference(0, "", "columns", f"added {extra}", f"missing {missing}, "
                               "or the reference's order")
    t = g_head.index("t_s") if "t_s" in g_head else 0
    for row, (g, w) in enumerate(zip(g_rows[1:], w_rows[1:], strict=False), start=1):
        t_s = w[t] if t < len(w) else ""
        for column, gv, wv in zip(g_head, g, w, strict=False):
            if not _same(column, gv, wv):
                return TraceDifference(row, t_s, column, gv, wv)
        if len(g) != len(w):
            return TraceDifference(row, t_s, "fields", f"{len(g)} fields", f"{len(w)} fields")
    if len(g_rows) != len(w_rows):
        return TraceDifference(min(len(g_rows), len(w_rows)), "", "rows",
                               f"{len(g_rows) - 1} rows", f"{len(w_rows) - 1} rows")
    return None


def read_trace(path: Path) -> list[dict[str, Any]]:
    """trace.csv back into rows with floats (strings for mode/phase)."""
    rows: list[dict[str, Any]] = []
    with path.open(newline="") as fh:
        for raw in csv.DictReader(fh):
            rows.append({k: (v if k in STRING_COLUMNS else float(v)) for k, v in raw.items()})
    return rows
