"""What a Dask worker runs: one variant x controller, in process, as one results row.

:func:`run_variant` is a module-level function of the package, so spawned worker processes
(a LocalCluster's, or ``dask worker`` on another machine) can import it. It writes the
variant's scenario file into a temporary folder and runs it exactly as ``lcacc run FILE
--inproc --controller C`` does; whatever goes wrong becomes the row's ``error`` instead of an
exception, so one bad variant never stops the sweep.
"""

from __future__ import annotations

import os
import tempfile
import time
import traceback
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hil.analysis.summary import RunSummary

#: Summary entries copied into a row (dicts flattened to dotted columns, scalars only).
ROW_METRICS = ("collision", "min_gap_m", "max_accel_mps2", "min_accel_mps2",
               "max_abs_jerk_step_mps3", "max_abs_jerk_cmd_step_mps3", "min_speed_kmh",
               "lane_change", "iso15622", "comfort", "time_gap", "deadline_misses")


def flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    """Scalars of ``value`` under dotted names; lists and nested lists are left out."""
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}", v, out)
    elif value is None or isinstance(value, (bool, int, float, str)):
        out[prefix] = value


def summary_row(summary: RunSummary) -> dict[str, Any]:
    """The results columns of one run's summary.json."""
    row: dict[str, Any] = {
        "passed": bool(summary.get("passed")),
        "completed": bool(summary.get("completed")),
        "error": summary.get("error"),
        "sim_s": summary.get("sim_time_s"),
        "failed_checks": " ".join(c["name"] for c in summary.get("checks", [])
                                  if not c["passed"]),
    }
    for key in ROW_METRICS:
        flatten(key, summary.get(key), row)
    for check in summary.get("checks", []):
        row[f"check.{check['name']}"] = check["value"]
    return row


def scratch_dir() -> str | None:
    """Where a run's throw-away results folder goes: RAM (/dev/shm) when there is one, so the
    run's atomic, fsynced result files cost no disk flush; else the system's temp folder."""
    shm = "/dev/shm"
    return shm if os.path.isdir(shm) and os.access(shm, os.W_OK) else None


def run_variant(task: dict[str, Any]) -> dict[str, Any]:
    """Run ``task`` ({key, variant, controller, toml, values}); its row, never an exception."""
    started = time.perf_counter()
    profile = task.get("profile", "product")
    row: dict[str, Any] = {"key": task["key"], "variant": task["variant"],
                           "controller": task["controller"], "profile": profile,
                           **task["values"]}
    try:
        from lcacc_ecu.can.lean_import import skip_mf4_support

        # a variant writes no MF4 file: a fresh worker process imports python-can without
        # asammdf and pandas (~0.9 s once per worker); no effect once python-can is loaded
        skip_mf4_support(())
        from hil.rig.inproc import run_inproc
        from hil.rig.launcher import RunConfig
        from hil.scenario.schema import load_scenario

        with tempfile.TemporaryDirectory(prefix="lcacc-sweep-", dir=scratch_dir()) as tmp:
            path = Path(tmp) / f"{task['variant']}.toml"
            path.write_text(task["toml"], encoding="utf-8")
            cfg = RunConfig(load_scenario(path), str(path), task["controller"],
                            out_dir=Path(tmp) / "out", progress=False, profile=profile,
                            report=False)
            run_started = time.perf_counter()
            result = run_inproc(cfg)
            run_s = time.perf_counter() - run_started  # the whole run: set-up to results
        row |= summary_row(result.summary)
        row["run_wall_s"] = run_s
    except Exception as exc:  # a variant's failure is its row, not the sweep's end
        row |= {"passed": False, "completed": False, "collision": None,
                "error": f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=-4)}"}
    row["wall_s"] = time.perf_counter() - started
    return row
