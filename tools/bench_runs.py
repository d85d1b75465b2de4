#!/usr/bin/env python3
"""Whole-loop speed and timing of `lcacc run`: the figures the README reports.

Runs scenarios as separate processes on a bus and prints a markdown table of simulated time
over wall time (lock-step) and of the ECU's period, lateness and deadline misses (real time).

    python tools/bench_runs.py                        # s1, s2 lock-step + s1 real time, embedded
    python tools/bench_runs.py --interface socketcan --channel vcan0   # (inside tools/vcan-run)
    python tools/bench_runs.py --repeat 3 --json
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path
from typing import Any

from hil.rig.launcher import RunConfig, run
from hil.scenario.schema import load_scenario
from lcacc_ecu.can.bus import BusOptions

CASES = (("s1", "lockstep"), ("s2", "lockstep"), ("s1", "realtime"))


def one_run(scenario: str, clock: str, bus: BusOptions, solver: str | None) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = RunConfig(load_scenario(scenario), scenario, "lcacc", clock, bus, Path(tmp),
                        solver=solver, progress=False)
        s = run(cfg).summary
    return {
        "scenario": scenario,
        "clock": clock,
        "sim_time_s": s["sim_time_s"],
        "wall_time_s": s["wall_time_s"],
        "realtime_factor": s["realtime_factor"],
        "realtime_factor_loop": s["realtime_factor_loop"],
        "ecu_compute_us_median": s["ecu_compute_us"]["median"],
        "ecu_compute_us_p99": s["ecu_compute_us"]["p99"],
        "period_mean_ms": s["ecu_period_mean_ms"],
        "lateness_us_p50": s["ecu_lateness_us"]["median"],
        "lateness_us_p99": s["ecu_lateness_us"]["p99"],
        "deadline_misses": s["deadline_misses"],
        "passed": s["passed"],
    }


def median_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out = dict(runs[0])
    for key, value in runs[0].items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            values = [r[key] for r in runs if r[key] is not None]
            out[key] = round(statistics.median(values), 2) if values else None
    out["passed"] = all(r["passed"] for r in runs)
    return out


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| scenario | clock | simulated s | wall s | x real time (whole run / loop) "
             "| ECU step us (median / p99) | period ms | lateness us (p50 / p99) "
             "| deadline misses |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        rt = r["clock"] == "realtime"
        lateness = f"{r['lateness_us_p50']} / {r['lateness_us_p99']}" if rt else "-"
        lines.append(
            f"| {r['scenario']} | {r['clock']} | {r['sim_time_s']} | {r['wall_time_s']} | "
            f"{r['realtime_factor']} / {r['realtime_factor_loop']} | "
            f"{r['ecu_compute_us_median']} / {r['ecu_compute_us_p99']} | "
            f"{r['period_mean_ms'] if rt else '-'} | "
            f"{lateness} | "
            f"{r['deadline_misses'] if rt else '-'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--interface", default=None)
    ap.add_argument("--channel", default=None)
    ap.add_argument("--solver", choices=("osqp", "daqp"), default=None)
    ap.add_argument("--repeat", type=int, default=1, help="runs per case; medians are reported")
    ap.add_argument("--case", action="append", metavar="SCENARIO:CLOCK",
                    help="e.g. s1:lockstep (default: s1, s2 lock-step and s1 real time)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    cases = [tuple(c.split(":", 1)) for c in args.case] if args.case else CASES
    bus = BusOptions(args.interface, args.channel, None)
    rows = [median_of([one_run(sc, clock, bus, args.solver) for _ in range(args.repeat)])
            for sc, clock in cases]
    print(json.dumps(rows, indent=1) if args.json else table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
