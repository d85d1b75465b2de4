"""Benchmark the sweep engine: runs/min per worker, 1 vs 2 workers, per-variant overhead.

    .venv/bin/python tools/bench_sweep.py --runs 8            # the README's figures
    .venv/bin/python tools/bench_sweep.py --scheduler-tasks 2000   # docs/sweeps.md's scaling

``--scheduler-tasks N``: the cost per result of the engine's own loop (``_run_tasks``: the
scheduler's round trip, ``as_completed``, the row written atomically, the future released)
with N tasks that return a sweep row at once, on a 2-worker LocalCluster: what bounds a sweep
once there are enough workers (docs/sweeps.md, "Scaling out").

Variants are s1 (35 s simulated) with the driver's time gap varied, so every run is s1-length
and the same amount of work. For each worker count a LocalCluster (127.0.0.1, one thread per
worker process) is started and warmed up (one run per worker: imports, DBC, solver set-up),
then ``--runs`` variants go through :func:`hil.sweep.worker.run_variant` exactly as in
``lcacc sweep``; the clock runs from the first submission to the last result. Overhead per
variant = (task wall time - the run's own wall time): writing the variant file, loading it,
the temporary folder, the row; plus Dask's share = (batch wall x workers - sum of task times)
/ runs. The load average is printed with the figures: other work on the machine moves them.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from warm_bytecode import compile_sources

from hil.sweep.engine import tasks_for
from hil.sweep.spec import load_spec
from hil.sweep.worker import run_variant


def _tasks(n: int, folder: Path) -> list[dict]:
    gaps = ", ".join(f"{1.0 + 1.2 * i / max(n - 1, 1):.4f}" for i in range(n))
    spec = folder / "bench.toml"
    spec.write_text(f'base = "s1"\n[[axes]]\npath = "driver.time_gap_s"\nvalues = [{gaps}]\n')
    loaded = load_spec(spec)
    return tasks_for(loaded, loaded.variants())


def measure(workers: int, tasks: list[dict], warm: list[dict]) -> dict:
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=logging.CRITICAL) as cluster, \
            Client(cluster) as client:
        names = list(client.scheduler_info()["workers"])
        warmups = [client.submit(run_variant, t, key=f"warm-{i}", workers=[w], pure=False)
                   for i, (t, w) in enumerate(zip(warm, names, strict=False))]
        client.gather(warmups)
        started = time.perf_counter()
        rows = client.gather(client.map(run_variant, tasks, key=[f"b{workers}-{i}" for i in
                                                                 range(len(tasks))], pure=False))
        wall = time.perf_counter() - started
    errors = [r["error"] for r in rows if r.get("error")]
    if errors:
        raise SystemExit(f"benchmark run failed: {errors[0]}")
    task_s = [r["wall_s"] for r in rows]
    run_s = [r["run_wall_s"] for r in rows]
    return {
        "workers": workers,
        "runs": len(rows),
        "wall_s": round(wall, 3),
        "runs_per_min": round(60.0 * len(rows) / wall, 2),
        "runs_per_min_per_worker": round(60.0 * len(rows) / wall / workers, 2),
        "run_s_median": round(statistics.median(run_s), 3),
        "task_overhead_ms_median": round(1e3 * statistics.median(
            t - r for t, r in zip(task_s, run_s, strict=True)), 1),
        "dask_overhead_ms_per_run": round(1e3 * (wall * workers - sum(task_s)) / len(rows), 1),
        "sim_x_realtime_per_worker": round(35.0 * len(rows) / wall / workers, 1),
    }


def instant_row(task: dict) -> dict:
    """A sweep row without the run: what a worker hands back, at no cost."""
    return {"key": task["key"], "variant": task["variant"], "controller": task["controller"],
            "profile": "product", **task["values"], "passed": True, "completed": True,
            "collision": False, "error": None, "wall_s": 0.0, "run_wall_s": 0.0, "sim_s": 35.0,
            "min_gap_lo_m": 30.0, "max_abs_jerk_mps3": 1.0, "checks_failed": []}


def scheduler_cost(n: int) -> dict:
    """Per-result cost of the engine's loop, measured with ``n`` instant tasks."""
    from dask.distributed import Client, LocalCluster

    from hil.sweep import engine

    tasks = [{"key": f"k{i:06d}", "variant": f"v{i:06d}", "controller": "lcacc",
              "values": {"driver.time_gap_s": 1.5}} for i in range(n)]
    with tempfile.TemporaryDirectory() as tmp, \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=None, silence_logs=logging.CRITICAL) as cluster, \
            Client(cluster) as client:
        out = Path(tmp)
        (out / "rows").mkdir()
        original, engine.run_variant = engine.run_variant, instant_row
        try:
            engine._run_tasks(client, tasks[:50], out, engine.Progress(50, 0, print, False))
            started = time.perf_counter()
            rows = engine._run_tasks(client, tasks[50:], out,
                                     engine.Progress(n - 50, 0, print, False))
            wall = time.perf_counter() - started
        finally:
            engine.run_variant = original
    done = len(rows)
    return {"tasks": done, "wall_s": round(wall, 3), "tasks_per_s": round(done / wall, 1),
            "ms_per_task": round(1e3 * wall / done, 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8, help="s1-length variants per measurement")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--scheduler-tasks", type=int, default=0, metavar="N",
                    help="measure the engine's per-result cost with N instant tasks instead")
    args = ap.parse_args(argv)
    compile_sources()  # spawned interpreters start as an installed copy would
    if args.scheduler_tasks:
        cost = scheduler_cost(max(args.scheduler_tasks, 100))
        load = os.getloadavg()
        if args.json:
            print(json.dumps({"load_average": load, **cost}, indent=1))
        else:
            print(f"{cost['tasks']} instant tasks through the engine's loop in "
                  f"{cost['wall_s']:.2f} s: {cost['tasks_per_s']:.0f} results/s, "
                  f"{cost['ms_per_task']:.2f} ms each; load average {load[0]:.2f}")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        tasks = _tasks(args.runs + max(args.workers), Path(tmp))
    warm, tasks = tasks[args.runs:], tasks[: args.runs]
    results = [measure(w, tasks, warm) for w in args.workers]
    load = os.getloadavg()
    if len(results) > 1:
        results[-1]["scaling_vs_first"] = round(
            results[-1]["runs_per_min"] / results[0]["runs_per_min"], 2)
    if args.json:
        print(json.dumps({"load_average": load, "results": results}, indent=1))
        return 0
    for r in results:
        print(f"{r['workers']} worker(s): {r['runs']} s1 runs in {r['wall_s']:.1f} s = "
              f"{r['runs_per_min']:.1f} runs/min ({r['runs_per_min_per_worker']:.1f} per worker, "
              f"{r['sim_x_realtime_per_worker']}x real time per worker); "
              f"run {r['run_s_median']:.2f} s, "
              f"task overhead {r['task_overhead_ms_median']:.0f} ms, Dask "
              f"{r['dask_overhead_ms_per_run']:.0f} ms per run"
              + (f"; scaling {r['scaling_vs_first']}x" if "scaling_vs_first" in r else ""))
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
