#!/usr/bin/env python3
"""Whole-loop speed and timing of `lcacc run`: the figures the README reports.

Runs scenarios as separate processes on a bus and prints a markdown table of simulated time
over wall time (lock-step), then the real-time timing table: the ECU's and the plant's
lateness, period and deadline misses with and without ``--rt``, each on a quiet machine and
under two busy loops (``python -c 'while True: pass'``) that the benchmark starts and stops
itself.

    python tools/bench_runs.py                        # s1, s2 lock-step + s1 real time x4
    python tools/bench_runs.py --interface socketcan --channel vcan0   # (inside tools/vcan-run)
    python tools/bench_runs.py --repeat 3 --json
    python tools/bench_runs.py --no-lockstep --realtime-scenario cruise \
        --realtime-duration 600 --realtime-cases rt+load   # the 10-minute --rt target run
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from warm_bytecode import compile_sources

from hil.rig.launcher import RunConfig, run
from hil.scenario import schema
from hil.scenario.schema import builtin_names, load_scenario
from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.rt import RtRequest

CASES = (("s1", "lockstep"), ("s2", "lockstep"))
REALTIME_CASES = ("normal", "normal+load", "rt", "rt+load")
BUSY_LOOPS = 2  # one per core of the machines the README's figures come from


@contextlib.contextmanager
def busy_loops(n: int) -> Iterator[None]:
    """``n`` CPU-bound processes for the duration of the block (always stopped after it)."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def stretched(scenario: str, duration_s: float, folder: Path) -> str:
    """A copy of ``scenario`` (built-in name or file) that runs for ``duration_s``."""
    src = (Path(schema.__file__).parent / "builtin" / f"{scenario}.toml"
           if scenario in builtin_names() else Path(scenario))
    text, n = re.subn(r"(?m)^duration_s\s*=.*$", f"duration_s = {duration_s}", src.read_text())
    if not n:
        raise SystemExit(f"{src}: no duration_s line to stretch")
    path = folder / f"{load_scenario(scenario).name}-{duration_s:g}s.toml"
    path.write_text(text)
    return str(path)


def one_run(scenario: str, clock: str, bus: BusOptions, solver: str | None,
            rt: bool = False, load: bool = False) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp, busy_loops(BUSY_LOOPS if load else 0):
        cfg = RunConfig(load_scenario(scenario), scenario, "lcacc", clock, bus, Path(tmp),
                        solver=solver, progress=False, rt=RtRequest(rt=rt))
        s = run(cfg).summary
    plant = s.get("plant_lateness_us") or {}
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
        "rt": rt,
        "load": load,
        "lateness_us_max": s["ecu_lateness_us"]["max"],
        "plant_lateness_us_p50": plant.get("median"),
        "plant_lateness_us_p99": plant.get("p99"),
        "plant_lateness_us_max": plant.get("max"),
        "plant_period_mean_ms": s.get("plant_period_mean_ms"),
        "plant_deadline_misses": s.get("plant_deadline_misses"),
        "watchdog_trips": (s.get("watchdog") or {}).get("trips"),
        "policy": "/".join(r["policy"] for r in s["rt"].values() if r),  # ECU/plant[/bus]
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


def _ms(us: float | None) -> str:
    return "-" if us is None else f"{us / 1e3:.2f}"


def realtime_table(rows: list[dict[str, Any]]) -> str:
    """ECU and plant timing of the real-time runs (lateness in ms: p50 / p99 / max)."""
    lines = ["| scenario | --rt | 2 busy loops | policy (ECU/plant/bus relay) | simulated s "
             "| ECU lateness ms | ECU period ms | ECU misses | plant lateness ms "
             "| plant period ms | plant misses | watchdog trips |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        period = "-" if r["period_mean_ms"] is None else f"{r['period_mean_ms']:.3f}"
        plant_period = ("-" if r["plant_period_mean_ms"] is None
                        else f"{r['plant_period_mean_ms']:.3f}")
        lines.append(
            f"| {r['scenario']} | {'yes' if r['rt'] else 'no'} | {'yes' if r['load'] else 'no'} "
            f"| {r['policy']} | {r['sim_time_s']} | "
            f"{_ms(r['lateness_us_p50'])} / {_ms(r['lateness_us_p99'])} / "
            f"{_ms(r['lateness_us_max'])} | {period} | {r['deadline_misses']} | "
            f"{_ms(r['plant_lateness_us_p50'])} / {_ms(r['plant_lateness_us_p99'])} / "
            f"{_ms(r['plant_lateness_us_max'])} | {plant_period} | "
            f"{r['plant_deadline_misses']} | {r['watchdog_trips']} |")
    return "\n".join(lines)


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
                    help="a lock-step (or real-time) case, e.g. s1:lockstep (default: s1, s2)")
    ap.add_argument("--no-lockstep", action="store_true", help="only the real-time table")
    ap.add_argument("--realtime-scenario", default="s1", metavar="NAME",
                    help="scenario of the real-time cases (default s1)")
    ap.add_argument("--realtime-duration", type=float, default=None, metavar="S",
                    help="stretch that scenario to S seconds (e.g. 600 for the 10-minute run)")
    ap.add_argument("--realtime-cases", default=",".join(REALTIME_CASES),
                    help=f"comma list of {', '.join(REALTIME_CASES)} (default all four)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    compile_sources()  # spawned interpreters start as an installed copy would
    cases = [tuple(c.split(":", 1)) for c in args.case] if args.case else CASES
    realtime = [c for c in args.realtime_cases.split(",") if c]
    bad = sorted(set(realtime) - set(REALTIME_CASES))
    if bad:
        ap.error(f"--realtime-cases: unknown {', '.join(bad)} (choose from "
                 f"{', '.join(REALTIME_CASES)})")
    bus = BusOptions(args.interface, args.channel, None)
    rows = [] if args.no_lockstep else [
        median_of([one_run(sc, clock, bus, args.solver) for _ in range(args.repeat)])
        for sc, clock in cases]
    with tempfile.TemporaryDirectory() as tmp:
        scenario = args.realtime_scenario
        if args.realtime_duration:
            scenario = stretched(scenario, args.realtime_duration, Path(tmp))
        rt_rows = [median_of([one_run(scenario, "realtime", bus, args.solver,
                                      rt=case.startswith("rt"), load=case.endswith("+load"))
                              for _ in range(args.repeat)])
                   for case in realtime]
    for r in rt_rows:
        r["scenario"] = Path(r["scenario"]).stem if r["scenario"].endswith(".toml") \
            else r["scenario"]
    if args.json:
        print(json.dumps({"lockstep": rows, "realtime": rt_rows}, indent=1))
    else:
        print("\n\n".join(t for t in (table(rows) if rows else "",
                                        realtime_table(rt_rows) if rt_rows else "") if t))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
