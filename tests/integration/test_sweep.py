"""`lcacc sweep` end to end: a LocalCluster, a cluster of separate `dask scheduler` /
`dask worker` processes on 127.0.0.1, a variant that raises, resume after an interruption,
and a rerun of a variant file reproducing its row."""

from __future__ import annotations

import json
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from hil.sweep.worker import summary_row

DATA = Path(__file__).resolve().parent.parent / "data" / "sweep"
DASK = [sys.executable, "-m", "dask"]


def sweep(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil", "sweep", *args], capture_output=True,
                          text=True, timeout=timeout, check=False)


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory) -> Path:
    """tests/data/sweep/small.toml (2 variants x 2 controllers) on a 2-worker LocalCluster."""
    out = tmp_path_factory.mktemp("sweep") / "small"
    proc = sweep(str(DATA / "small.toml"), "--out", str(out), "--workers", "2")
    assert proc.returncode == 1, proc.stderr  # the 60 km/h leader fails min_speed_kmh
    return out


def test_local_cluster_sweep_writes_every_result(local_sweep: Path) -> None:
    df = pd.read_parquet(local_sweep / "results.parquet")
    csv = pd.read_csv(local_sweep / "results.csv")
    assert len(df) == len(csv) == 4
    assert list(df.columns[:5]) == ["variant", "controller", "vehicles.lo.speed_kmh", "passed",
                                    "collision"]
    assert {"error", "check.no_collision", "check.min_speed_kmh", "min_gap_m.lo",
            "iso15622.decel_2s_max_mps2"} <= set(df.columns)
    verdict = {(r.controller, r["vehicles.lo.speed_kmh"]): r.passed for _, r in df.iterrows()}
    assert verdict == {("lcacc", 90): True, ("acc", 90): True,
                       ("lcacc", 60): False, ("acc", 60): False}
    assert df["error"].isna().all()
    stats = json.loads((local_sweep / "sweep.json").read_text())
    assert {k: stats[k] for k in ("variants", "runs", "passed", "failed", "errors", "workers")} \
        == {"variants": 2, "runs": 4, "passed": 2, "failed": 2, "errors": 0, "workers": 2}
    assert stats["sim_s"] == 12.0 and stats["runs_per_min"] > 0
    report = (local_sweep / "report.md").read_text()
    for png in ("passfail_map.png", "metrics.png"):
        assert f"]({png})" in report
        assert (local_sweep / png).read_bytes()[:4] == b"\x89PNG"
    assert "--controller acc --inproc" in report
    assert len(list((local_sweep / "variants").glob("*.toml"))) == 2


def test_a_variant_file_reruns_to_its_row_bit_exactly(local_sweep: Path, tmp_path: Path) -> None:
    df = pd.read_parquet(local_sweep / "results.parquet")
    row = df[(df.controller == "acc") & (df["vehicles.lo.speed_kmh"] == 60)].iloc[0]
    out = tmp_path / "rerun"
    proc = subprocess.run([sys.executable, "-m", "hil", "run",
                           str(local_sweep / "variants" / f"{row.variant}.toml"),
                           "--controller", "acc", "--inproc", "-q", "--out", str(out)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 1, proc.stderr
    again = summary_row(json.loads((out / "summary.json").read_text()))
    assert again, "empty row"
    for column, value in again.items():
        assert _same(row[column] if not pd.isna(row[column]) else None,
                     value if value is not None else None), column


def test_an_interrupted_sweep_resumes_without_losing_a_finished_row(tmp_path: Path) -> None:
    """SIGINT mid-sweep (exit 130, finished rows kept), one row then half-written as by a
    kill mid-write, and --resume runs only what is missing."""
    out = tmp_path / "six"
    spec = str(DATA / "six.toml")
    proc = subprocess.Popen([sys.executable, "-m", "hil", "sweep", spec, "--out", str(out),
                             "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list((out / "rows").glob("*.json"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    rows = sorted((out / "rows").glob("*.json"))
    assert 2 <= len(rows) < 6, "the sweep ended before it could be interrupted"
    assert not (out / "results.parquet").exists()
    rows[0].write_text(rows[0].read_text()[:20])
    kept = {p.name: p.read_text() for p in rows[1:]}
    refused = sweep(spec, "--out", str(out), "--workers", "1", "-q")
    assert refused.returncode == 2 and "--resume" in refused.stderr
    done = sweep(spec, "--out", str(out), "--workers", "1", "--resume")
    assert done.returncode == 0, done.stderr
    assert f"{len(kept)} of 6 runs already" in done.stderr
    stats = json.loads((out / "sweep.json").read_text())
    assert stats["resumed"] == len(kept) and stats["runs"] == 6 and stats["passed"] == 6
    assert {p.name: p.read_text() for p in (out / "rows").glob("*.json")
            if p.name in kept} == kept  # finished rows untouched
    df = pd.read_parquet(out / "results.parquet")
    assert sorted(df["vehicles.lo.speed_kmh"]) == [85, 86, 87, 88, 89, 90]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(*procs: subprocess.Popen[bytes]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def test_sweep_on_a_separate_scheduler_and_workers_records_a_raising_variant(tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = (tmp_path / "dask.log").open("wb")
    scheduler = subprocess.Popen([*DASK, "scheduler", "--host", "127.0.0.1", "--port",
                                  str(port), "--no-dashboard"], stdout=log, stderr=log)
    workers = None
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        workers = subprocess.Popen([*DASK, "worker", address, "--nworkers", "2", "--nthreads",
                                    "1", "--host", "127.0.0.1", "--no-dashboard"],
                                   stdout=log, stderr=log)
        out = tmp_path / "out"
        proc = sweep(str(DATA / "steps.toml"), "--out", str(out), "--scheduler", address)
        assert proc.returncode == 1, proc.stderr
        df = pd.read_parquet(out / "results.parquet").set_index("step_s")
        assert df.loc[0.05, "passed"] and pd.isna(df.loc[0.05, "error"])
        assert not df.loc[0.1, "passed"]
        assert "timing.T = 0.05 s" in df.loc[0.1, "error"]  # the run's own error
        stats = json.loads((out / "sweep.json").read_text())
        assert stats["scheduler"] == address and stats["errors"] == 1 and stats["passed"] == 1
        assert stats["workers"] >= 1
    finally:
        _stop(*(p for p in (workers, scheduler) if p is not None))
        log.close()
