"""Benchmark `lcacc run --inproc`: x real time of whole runs, in a warm process and from the CLI.

    .venv/bin/python tools/bench_inproc.py s1 --repeat 5            # the README's figures
    .venv/bin/python tools/bench_inproc.py s1 --profile 25          # + cProfile's top functions
    .venv/bin/python tools/bench_inproc.py s1 --breakdown           # + wall time per part

"warm": :func:`hil.rig.inproc.run_inproc` called in this process as a sweep worker calls it
(set-up, loop, judging, result files; no report.html); the first call also pays the lazy
start-up (DBC, solver set-up). "report": the same with report.html drawn, as ``lcacc run`` does
by default. "cli": ``python -m hil run SCENARIO --inproc`` as a new process (interpreter,
imports and report included). Minimum and median over ``--repeat`` runs; the machine's load
moves them, so the warm runs' process CPU time is printed too.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from warm_bytecode import compile_sources

from hil.rig.inproc import run_inproc
from hil.rig.launcher import RunConfig
from hil.scenario.schema import load_scenario
from lcacc_ecu.bench import timed_parts

CPU: list[float] = []  # process CPU seconds of each warm run (less moved by other processes)


def _warm(name: str, out: Path, report: bool = False) -> float:
    started, cpu = time.perf_counter(), time.process_time()
    run_inproc(RunConfig(load_scenario(name), name, out_dir=out, progress=False, report=report))
    if not report:
        CPU.append(time.process_time() - cpu)
    return time.perf_counter() - started


def _cli(name: str, out: Path) -> float:
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "hil", "run", name, "--inproc", "-q", "--out",
                    str(out)], check=True, capture_output=True)
    return time.perf_counter() - started


#: (module, object, attribute, label): the parts --breakdown times (nested parts overlap:
#: the controller is inside the ECU cycle, the bus send inside both nodes' encode-and-send).
PARTS = (
    ("lcacc_ecu.node", "EcuNode", "cycle", "ECU cycle (supervise, controller, encode, send)"),
    ("lcacc_ecu.core.controller", "Controller", "step", "  of which controller.step"),
    ("hil.plant.simulation", "Simulation", "advance", "plant simulation (substeps)"),
    ("hil.rig.plant_node", "PlantNode", "sensor_frames", "plant frame encoding"),
    ("hil.bus.inproc_bus", "InprocBus", "send", "in-process bus send (both)"),
    ("hil.rig.plant_node", "PlantNode", "_write_row", "trace rows"),
    ("lcacc_ecu.node", "EcuNode", "__init__", "ECU construction"),
    ("hil.rig.plant_node", "PlantNode", "__init__", "plant construction"),
    ("hil.rig.inproc", None, "build_summary", "judging + summary"),
)


def breakdown(name: str, out: Path) -> tuple[float, dict[str, float]]:
    """One warm run with each of PARTS timed (a few % of timer overhead)."""
    with timed_parts(PARTS) as spent:
        total = _warm(name, out)
    return total, dict(spent)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="s1")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--breakdown", action="store_true", help="time the parts of one warm run")
    ap.add_argument("--profile", type=int, default=0, metavar="N",
                    help="also profile one warm run and print its top N functions")
    args = ap.parse_args(argv)
    compile_sources()  # spawned interpreters start as an installed copy would
    sim_s = load_scenario(args.scenario).duration_s
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        first = _warm(args.scenario, out)
        warm = [_warm(args.scenario, out) for _ in range(args.repeat)]
        report = [_warm(args.scenario, out, report=True) for _ in range(args.repeat)]
        cli = [_cli(args.scenario, out) for _ in range(args.repeat)]
        for label, times in (("warm", warm), ("report", report), ("cli", cli)):
            best, med = min(times), statistics.median(times)
            print(f"{args.scenario} {label:<6} {sim_s:.0f} s simulated: min {best:.3f} s "
                  f"({sim_s / best:.1f}x), median {med:.3f} s ({sim_s / med:.1f}x) "
                  f"over {len(times)} runs")
        cpu = min(CPU[1:])
        print(f"{args.scenario} warm   CPU time: min {cpu:.3f} s ({sim_s / cpu:.1f}x real time "
              f"per CPU second); load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
        print(f"{args.scenario} first warm run in this process: {first:.3f} s")
        if args.breakdown:
            total, spent = breakdown(args.scenario, out)
            print(f"{args.scenario} one warm run, {total:.3f} s, by part:")
            for label in (part[-1] for part in PARTS if part[-1] in spent):
                sec = spent[label]
                print(f"  {label:<48} {sec:6.3f} s  {100 * sec / total:4.0f} %")
        if args.profile:
            profiler = cProfile.Profile()
            profiler.enable()
            _warm(args.scenario, out)
            profiler.disable()
            pstats.Stats(profiler).sort_stats("tottime").print_stats(args.profile)
    return 0


if __name__ == "__main__":
    sys.exit(main())
