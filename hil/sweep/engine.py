"""`lcacc sweep`: the variants of a spec on a Dask cluster, each finished row kept on disk.

Without a scheduler address the sweep starts a ``dask.distributed.LocalCluster`` on 127.0.0.1
(worker processes, one thread each, no dashboard unless asked); with ``tcp://HOST:PORT`` it
joins a cluster started with ``dask scheduler`` / ``dask worker``. Each run is
:func:`hil.sweep.worker.run_variant`; Dask reschedules the task of a worker that dies, and a
task that kills its workers too often comes back as an error row.

Results folder: ``variants/<id>.toml`` (every variant as a scenario file), ``rows/<key>.json``
(one per finished run, written the moment it arrives: an interrupted sweep loses no finished
row), then ``results.parquet`` / ``results.csv``, ``sweep.json`` and ``report.md``. A row's key
hashes the variant's scenario file, the controller and the project version: ``--resume``
skips the runs whose key already has a row.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any

from hil.sweep.spec import SweepSpec, Variant
from hil.sweep.worker import run_variant

Echo = Callable[[str], None]


class EngineError(RuntimeError):
    """The cluster cannot be started or reached (exit 2)."""


@dataclass(frozen=True)
class SweepOptions:
    out: Path
    workers: int | None = None  # LocalCluster processes (None: CPU count)
    scheduler: str | None = None  # tcp://HOST:PORT of an existing cluster
    resume: bool = False
    dashboard: str | None = None  # LocalCluster dashboard address (None: off)
    progress: bool = True


@dataclass
class SweepResult:
    stats: dict[str, Any]
    rows: list[dict[str, Any]]
    exit_code: int  # 0 all passed, 1 any failed or errored


def project_version() -> str:
    try:
        return version("lcacc-hil")
    except Exception:  # running from a source tree without metadata
        return "unknown"


def run_key(variant: Variant, controller: str, project: str, profile: str = "product") -> str:
    """The resume key: the variant's scenario file, the controller and profile, the project
    version (the product profile keys as before profiles existed: old results resume)."""
    who = controller if profile == "product" else f"{controller}\n{profile}"
    text = f"{project}\n{who}\n{variant.toml()}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def tasks_for(spec: SweepSpec, variants: list[Variant]) -> list[dict[str, Any]]:
    project = project_version()
    return [{"key": run_key(v, c, project, spec.profile), "variant": v.id, "controller": c,
             "profile": spec.profile, "toml": v.toml(), "values": v.values}
            for v in variants for c in spec.controllers]


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def finished_rows(out: Path) -> dict[str, dict[str, Any]]:
    """The rows already in ``out/rows`` by key (unreadable files are ignored: rerun)."""
    rows = {}
    for path in sorted((out / "rows").glob("*.json")):
        with contextlib.suppress(OSError, json.JSONDecodeError):
            row = json.loads(path.read_text())
            rows[row["key"]] = row
    return rows


@contextlib.contextmanager
def dask_client(opts: SweepOptions):
    """A client on a fresh LocalCluster, or on the cluster at ``opts.scheduler``."""
    from dask.distributed import Client, LocalCluster

    cluster = None
    try:
        if opts.scheduler:
            client = Client(opts.scheduler, timeout="10s")
            client.wait_for_workers(1, timeout=30)
        else:
            cluster = LocalCluster(n_workers=opts.workers or os.cpu_count() or 1,
                                   threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=opts.dashboard,
                                   silence_logs=logging.CRITICAL)
            client = Client(cluster)
    except (OSError, TimeoutError, ValueError, RuntimeError) as exc:
        if cluster is not None:
            cluster.close()
        where = f"the Dask scheduler at {opts.scheduler}" if opts.scheduler else "a LocalCluster"
        raise EngineError(f"cannot use {where}: {type(exc).__name__}: {exc}") from exc
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _error_row(task: dict[str, Any], exc: BaseException) -> dict[str, Any]:
    return {"key": task["key"], "variant": task["variant"], "controller": task["controller"],
            "profile": task.get("profile", "product"), **task["values"], "passed": False,
            "completed": False, "collision": None,
            "error": f"{type(exc).__name__}: {exc} (the run's worker died or Dask gave up)",
            "wall_s": None}


class Progress:
    """A progress bar on a terminal (done / total, failures, ETA), plain lines otherwise."""

    def __init__(self, total: int, skipped: int, echo: Echo, enabled: bool) -> None:
        self.total, self.done, self.failed = total, skipped, 0
        self.echo, self.enabled = echo, enabled
        self.tty = enabled and sys.stderr.isatty()
        self.started = time.monotonic()
        self._bar: Any = None
        if self.tty:
            import click

            self._bar = click.progressbar(length=total, label="sweep", file=sys.stderr,
                                          show_pos=True, show_eta=True,
                                          item_show_func=lambda s: s)
            self._bar.__enter__()
            self._bar.update(skipped)

    def run_done(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.failed += not row.get("passed")
        if self._bar is not None:
            self._bar.update(1, f"{self.failed} runs failed")
        elif self.enabled:
            verdict = "ERROR" if row.get("error") else "PASS" if row.get("passed") else "FAIL"
            self.echo(f"[{self.done}/{self.total}] {row['variant']} {row['controller']}: "
                      f"{verdict} ({self.failed} runs failed so far)")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.__exit__(None, None, None)


def run_sweep(spec: SweepSpec, opts: SweepOptions, echo: Echo) -> SweepResult:
    """Run every variant x controller not yet in ``opts.out``; write the results files."""
    from hil.sweep.results import write_results

    started = time.monotonic()
    out = opts.out
    variants = spec.variants()
    tasks = tasks_for(spec, variants)
    if out.exists() and not out.is_dir():
        raise EngineError(f"--out {out}: exists and is not a folder")
    rows_dir = out / "rows"
    if not opts.resume and rows_dir.is_dir() and any(rows_dir.iterdir()):
        raise EngineError(f"--out {out} already holds a sweep's rows: pass --resume to go on "
                          "with it, or choose another folder")
    (out / "variants").mkdir(parents=True, exist_ok=True)
    rows_dir.mkdir(exist_ok=True)
    for v in variants:
        _write_atomic(out / "variants" / f"{v.id}.toml", v.toml())
    done = finished_rows(out) if opts.resume else {}
    wanted = {t["key"] for t in tasks}
    done = {k: r for k, r in done.items() if k in wanted}
    todo = [t for t in tasks if t["key"] not in done]
    if opts.resume:
        echo(f"sweep: {len(done)} of {len(tasks)} runs already in {out}, {len(todo)} to run")
    new_rows: list[dict[str, Any]] = []
    workers, scheduler = 0, opts.scheduler or "LocalCluster"
    if todo:
        with dask_client(opts) as client:
            workers = len(client.scheduler_info().get("workers", {}))
            if not opts.scheduler:
                scheduler = f"LocalCluster {client.scheduler.address}"
            echo(f"sweep: {len(todo)} runs on {workers} workers ({scheduler})")
            new_rows = _run_tasks(client, todo, out, Progress(len(tasks), len(done), echo,
                                                             opts.progress))
    wall = time.monotonic() - started
    by_key = done | {r["key"]: r for r in new_rows}
    rows = [by_key[t["key"]] for t in tasks]
    stats = _stats(spec, variants, rows, new_rows, workers, scheduler, wall)
    stats["resumed"] = len(done)
    write_results(spec, out, rows, stats)
    failed = stats["failed"] + stats["errors"]
    return SweepResult(stats, rows, 0 if failed == 0 else 1)


def _run_tasks(client: Any, todo: list[dict[str, Any]], out: Path,
               progress: Progress) -> list[dict[str, Any]]:
    from dask.distributed import as_completed

    by_key = {f"lcacc-run-{t['key']}": t for t in todo}
    futures = client.map(run_variant, todo, key=list(by_key), pure=False)
    rows = []
    try:
        for future in as_completed(futures):
            task = by_key[future.key]
            try:
                row = future.result()
            except Exception as exc:  # KilledWorker, a cancelled task: the run's error row
                row = _error_row(task, exc)
            _write_atomic(out / "rows" / f"{task['key']}.json", json.dumps(row))
            rows.append(row)
            progress.run_done(row)
            future.release()
    finally:
        progress.close()
    return rows


def _stats(spec: SweepSpec, variants: list[Variant], rows: list[dict[str, Any]],
           new_rows: list[dict[str, Any]], workers: int, scheduler: str,
           wall: float) -> dict[str, Any]:
    errors = sum(1 for r in rows if r.get("error"))
    passed = sum(1 for r in rows if r.get("passed"))
    sim = sum(float(r.get("sim_s") or 0.0) for r in new_rows)
    return {
        "spec": spec.file,
        "project_version": project_version(),
        "variants": len(variants),
        "runs": len(rows),
        "passed": passed,
        "failed": len(rows) - passed - errors,
        "errors": errors,
        "workers": workers,
        "scheduler": scheduler,
        "wall_s": round(wall, 3),
        "sim_s": round(sim, 3),
        "runs_per_min": round(60.0 * len(new_rows) / wall, 2) if wall > 0 and new_rows else None,
    }
