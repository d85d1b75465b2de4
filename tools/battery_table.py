#!/usr/bin/env python3
"""Run the scenario battery with LCACC and the conventional-ACC baseline; write the result table.

    python tools/battery_table.py                     # print the markdown table
    python tools/battery_table.py --write docs/battery.md  # rewrite the doc's marked region
    python tools/battery_table.py --jobs 2 --keep out/battery  # keep the run folders

Each scenario of :data:`BATTERY` (built-ins in ``hil/scenario/builtin``) runs once per controller
through ``lcacc run`` (embedded bus, lock-step), ``--jobs`` runs at a time. Per scenario and
controller the table gives: passed, the smallest gap to Lo, the smallest time headway to Lo (gap /
host speed, above 1 m/s), the headway over the last 10 s (settled following), peak deceleration,
peak acceleration, collision and the failed checks as ``name value (limit)``. The region between
:data:`BEGIN` and :data:`END` is replaced; the rest of the file is left as it is.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from hil.judge.verdict import reading
from hil.progress import Progress
from lcacc_ecu.can.table import replace_between

BEGIN = "<!-- BEGIN BATTERY TABLE -->"
END = "<!-- END BATTERY TABLE -->"
CONTROLLERS = ("lcacc", "acc")

# The battery, in the order of docs/battery.md. tests/integration/test_battery.py runs these.
BATTERY = (
    "follow_gap_1_0",
    "follow_gap_1_4",
    "follow_gap_1_8",
    "follow_gap_2_2",
    "time_gap_changes",
    "set_speed_above_traffic",
    "city_follow",
    "grade_up",
    "grade_down",
    "noisy_sensors",
    "cut_in_60",
    "cut_in_110",
    "jam_cut_in",
    "cut_out_slow",
    "cut_out_stopped",
    "cut_out_reveals_slower",
    "lead_brakes_hard_100",
    "stop_and_go",
    "approach_stopped_50",
    "closing_from_far",
    "queue_departs",
    "stop_and_go_short",
    "empty_lane_change",
    "right_lane_change",
    "lo_brakes_mid_change",
    "ld_brakes_as_h_crosses",
    "rd_accelerates_mid_change",
    "rd_draws_level_while_waiting",
    "signal_flicker",
    "signal_while_closing",
    "fast_rd_at_130",
    "escape_after_cut_in",
    "cutter_waits_for_host",
    "fault_lo_lost_long",
)


def run_one(name: str, controller: str, out: Path, timeout_s: float = 300.0) -> dict:
    """``lcacc run`` one scenario; the summary plus trace metrics (``error`` when it broke)."""
    proc = subprocess.run([sys.executable, "-m", "hil", "run", name, "--controller", controller,
                           "--quiet", "--out", str(out)], capture_output=True, text=True,
                          timeout=timeout_s, check=False)
    summary_path = out / "summary.json"
    if not summary_path.exists():
        return {"scenario": name, "controller": controller, "passed": False, "checks": [],
                "error": f"exit {proc.returncode}: {proc.stderr.strip()[-300:]}"}
    summary = json.loads(summary_path.read_text())
    summary["metrics"] = trace_metrics(out / "trace.csv")
    return summary


def trace_metrics(path: Path) -> dict:
    """Min gap and THW to Lo, settled THW (last 10 s), peak decel/accel, collision rows."""
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    t_end = float(rows[-1]["t_s"]) if rows else 0.0
    gaps, thws, tail, accels, collisions = [], [], [], [], 0
    for r in rows:
        a = float(r["a_host_mps2"])
        accels.append(a)
        collisions += int(float(r["collision"]))
        gap, v = float(r["gap_lo_m"]), float(r["v_host_mps"])
        if not math.isfinite(gap):
            continue
        gaps.append(gap)
        if v > 1.0:
            thws.append(gap / v)
            if float(r["t_s"]) >= t_end - 10.0:
                tail.append(gap / v)
    return {
        "min_gap_m": min(gaps) if gaps else None,
        "min_thw_s": min(thws) if thws else None,
        "thw_last10_s": sorted(tail)[len(tail) // 2] if tail else None,
        "peak_decel_mps2": -min(accels) if accels else None,
        "peak_accel_mps2": max(accels) if accels else None,
        "collision_rows": collisions,
    }


def run_battery(names: tuple[str, ...], jobs: int, root: Path) -> dict[tuple[str, str], dict]:
    """Every (scenario, controller) pair, ``jobs`` at a time."""
    pairs = [(n, c) for n in names for c in CONTROLLERS]
    bar = Progress("battery", len(pairs))
    out: dict[tuple[str, str], dict] = {}
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(run_one, n, c, root / f"{n}-{c}"): (n, c) for n, c in pairs}
        for future in as_completed(futures):
            out[futures[future]] = future.result()
            failed = sum(not s.get("passed") for s in out.values())
            bar.update(len(out), f"runs, {failed} failed", force=len(out) == len(pairs))
    bar.close()
    return {pair: out[pair] for pair in pairs}


def _num(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _failed(s: dict) -> str:
    if s.get("error"):
        return f"run error: {s['error']}"
    bad = [c for c in s["checks"] if not c["passed"]]
    return "; ".join(f"{c['name']}: {reading(c)}" for c in bad) or "-"


def render_table(results: dict[tuple[str, str], dict], names: tuple[str, ...]) -> str:
    """Two markdown tables: the verdicts side by side, then one row per scenario and controller."""
    out = ["| scenario | LCACC | ACC |", "| --- | --- | --- |"]
    for n in names:
        cells = ["pass" if results[(n, c)].get("passed") else "**FAIL**" for c in CONTROLLERS]
        out.append(f"| `{n}` | {cells[0]} | {cells[1]} |")
    out += ["", "| scenario | controller | passed | min gap Lo (m) | min THW Lo (s) | "
            "THW last 10 s (s) | peak decel (m/s^2) | peak accel (m/s^2) | collision | "
            "failed checks |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for n in names:
        for c in CONTROLLERS:
            s = results[(n, c)]
            m = s.get("metrics", {})
            collided = "yes" if m.get("collision_rows") else ("no" if m else "-")
            out.append(
                f"| `{n}` | {c} | {'yes' if s.get('passed') else '**no**'} | "
                f"{_num(m.get('min_gap_m'), 1)} | {_num(m.get('min_thw_s'))} | "
                f"{_num(m.get('thw_last10_s'))} | {_num(m.get('peak_decel_mps2'))} | "
                f"{_num(m.get('peak_accel_mps2'))} | {collided} | {_failed(s)} |")
    return "\n".join(out)


def replace_region(text: str, content: str) -> str:
    """``text`` with the battery-table region replaced by ``content``."""
    return replace_between(text, BEGIN, END, content)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", metavar="FILE", help="rewrite FILE's table region")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time (default 2)")
    parser.add_argument("--keep", metavar="DIR", help="keep the run folders here")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="a subset of the battery")
    args = parser.parse_args(argv)
    names = tuple(args.only) if args.only else BATTERY
    unknown = sorted(set(names) - set(BATTERY))
    if unknown:
        print(f"error: not in the battery: {', '.join(unknown)}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep) if args.keep else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        table = render_table(run_battery(names, max(1, args.jobs), root), names)
    if args.write:
        path = Path(args.write)
        try:
            path.write_text(replace_region(path.read_text(encoding="utf-8"), table),
                            encoding="utf-8")
        except (OSError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    else:
        print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
