#!/usr/bin/env python3
"""Does a UDS tester disturb the ECU's 20 Hz loop? The figures docs/diagnostics.md reports.

Runs the ECU and the plant (scenario ``cruise``, real-time clock) as separate processes on a
bus twice for ``--seconds``: once alone, once with a tester polling at ``--rate`` Hz
(ReadDataByIdentifier mode + a_des + time gap; every 10th request a ReadDTCInformation 0x02 of
every DTC, a multi-frame response). Prints the ECU's period, lateness, compute time and deadline
misses for both runs and the tester's response times.

    python tools/diag_bench.py                       # embedded bus, 20 s each, 100 Hz
    python tools/diag_bench.py --interface socketcan --channel vcan0   # (inside tools/vcan-run)
    python tools/diag_bench.py --json
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from hil.bus.server import EmbeddedBus
from hil.third_node.diag_client import uds_client
from lcacc_ecu.can.bus import BusOptions, open_bus
from lcacc_ecu.diag import dids
from lcacc_ecu.diag.addressing import RESPONSE


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _start(args: list[str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def _wait_ready(opts: BusOptions, timeout_s: float = 60.0) -> None:
    bus = open_bus(opts, ids=[RESPONSE])
    end = time.monotonic() + timeout_s
    try:
        with uds_client(bus, 0.3) as client:
            while True:
                try:
                    client.tester_present()
                    return
                except Exception:
                    if time.monotonic() > end:
                        raise
    finally:
        bus.shutdown()


def _poll(opts: BusOptions, rate_hz: float, stop: threading.Event,
          latencies_ms: list[float], errors: list[str]) -> None:
    bus = open_bus(opts, ids=[RESPONSE])
    try:
        with uds_client(bus, 1.0) as client:
            period = 1.0 / rate_hz
            next_t = time.monotonic()
            n = 0
            while not stop.is_set():
                t = time.perf_counter()
                try:
                    if n % 10 == 9:
                        client.get_dtc_by_status_mask(0xFF)
                    else:
                        client.read_data_by_identifier([dids.MODE, dids.A_DES, dids.TIME_GAP])
                    latencies_ms.append((time.perf_counter() - t) * 1e3)
                except Exception as exc:
                    errors.append(type(exc).__name__)
                n += 1
                next_t += period
                time.sleep(max(0.0, next_t - time.monotonic()))
    finally:
        bus.shutdown()


def one_run(opts: BusOptions, seconds: float, rate_hz: float | None) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        stats_path = Path(tmp) / "ecu.json"
        join = ["-i", opts.interface or "", "-c", opts.channel or "", "--clock", "realtime"]
        ecu = _start(["lcacc_ecu", "ecu", *join, "--stats-out", str(stats_path),
                      "--state-dir", tmp])
        _wait_ready(opts)
        plant = _start(["hil", "plant", "cruise", *join])
        latencies: list[float] = []
        errors: list[str] = []
        stop = threading.Event()
        poller = None
        time.sleep(2.0)  # plant up, ECU engaged
        if rate_hz:
            poller = threading.Thread(target=_poll, args=(opts, rate_hz, stop, latencies,
                                                          errors), daemon=True)
            poller.start()
        cpu0, t0 = _cpu_s(ecu.pid), time.monotonic()
        time.sleep(seconds)
        cpu = (_cpu_s(ecu.pid) - cpu0) / (time.monotonic() - t0)
        stop.set()
        if poller is not None:
            poller.join(5)
        for p in (plant, ecu):
            p.send_signal(signal.SIGTERM)
        for p in (plant, ecu):
            p.wait(20)
        s = json.loads(stats_path.read_text())
    out: dict[str, Any] = {
        "tester_hz": rate_hz or 0,
        "ecu_cycles": s["cycles"],
        "deadline_misses": s["deadline_misses"],
        "period_mean_ms": round(s["period_mean_ms"], 3),
        "lateness_us": s["lateness_us"],
        "compute_us": s["compute_us"],
        "diag_requests": s["diag"].get("requests", 0),
        "ecu_cpu_percent": round(100 * cpu, 1),
        "serve_us": s["diag"].get("serve_us"),
    }
    if latencies:
        q = statistics.quantiles(latencies, n=100)
        out["tester"] = {"requests": len(latencies), "errors": len(errors),
                         "response_ms_median": round(statistics.median(latencies), 2),
                         "response_ms_p99": round(q[98], 2),
                         "response_ms_max": round(max(latencies), 2)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--interface", default=None)
    ap.add_argument("--channel", default=None)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=100.0, help="tester requests per second")
    ap.add_argument("--repeat", type=int, default=1, help="alternate alone/polled N times")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    runs = []
    for rate in (None, args.rate) * args.repeat:  # interleaved: the machine's load hits both
        if args.interface:
            runs.append(one_run(BusOptions(args.interface, args.channel), args.seconds, rate))
        else:
            with EmbeddedBus() as eb:
                runs.append(one_run(BusOptions("remote", eb.url), args.seconds, rate))
    if args.json:
        print(json.dumps(runs, indent=1))
        return 0
    print("| tester | cycles | deadline misses | period mean (ms) | lateness p99 / max (us) | "
          "compute p99 / max (us) | ECU CPU | serving a frame median / p99 / max (us) | "
          "responses median / p99 / max (ms) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        t = r.get("tester")
        sv = r.get("serve_us") or {}
        serve = f"{sv.get('median')} / {sv.get('p99')} / {sv.get('max')}" if t else "-"
        resp = (f"{t['response_ms_median']} / {t['response_ms_p99']} / {t['response_ms_max']} "
                f"({t['requests']} requests, {t['errors']} errors)") if t else "-"
        print(f"| {r['tester_hz']:g} Hz | {r['ecu_cycles']} | {r['deadline_misses']} | "
              f"{r['period_mean_ms']} | {r['lateness_us']['p99']} / {r['lateness_us']['max']} | "
              f"{r['compute_us']['p99']} / {r['compute_us']['max']} | "
              f"{r['ecu_cpu_percent']} % | {serve} | {resp} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
