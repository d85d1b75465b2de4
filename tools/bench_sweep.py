"""Benchmark the sweep engine: runs/min per worker, 1 vs 2 workers, per-variant overhead.

    .venv/bin/python tools/bench_sweep.py --runs 8            # the README's figures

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8, help="s1-length variants per measurement")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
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
