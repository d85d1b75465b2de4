"""`lcacc run`: bus + ECU process + plant process, then the run's results.

The launcher owns the bus (an embedded loopback server unless the user names an interface),
logs every frame on it to ``bus.blf``, starts the two nodes as separate OS processes, shows
progress from the HIL sync frames, stops everything in order, and turns the plant's trace,
the ECU's statistics and the scenario's expectations into ``summary.json``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import can

from hil.analysis.summary import clean_json, trace_metrics
from hil.judge.expectations import judge, measure
from hil.rig.bus_server import EmbeddedBus
from hil.rig.processes import Node, child_env, describe_exit, python_module_argv, wait_any
from hil.rig.run_params import run_params
from hil.scenario.schema import Scenario
from hil.trace import read_trace
from lcacc_ecu.can.bus import BusOptions, open_bus, resolve_config
from lcacc_ecu.can.contract import sync_decoder
from lcacc_ecu.cli_options import bus_argv
from lcacc_ecu.stats import percentiles


@dataclass(frozen=True)
class RunConfig:
    """Everything `lcacc run` was asked for."""

    scenario: Scenario
    scenario_ref: str  # built-in name or path, passed on to the plant
    controller: str = "lcacc"
    clock: str = "lockstep"
    bus: BusOptions = field(default_factory=lambda: BusOptions(None, None, None))
    out_dir: Path = Path("out")
    params_file: str | None = None
    solver: str | None = None
    progress: bool = True
    watchdog_s: float | None = None  # plant watchdog; None: the scenario's watchdog_s


@dataclass
class RunResult:
    summary: dict[str, Any]
    exit_code: int  # 0 passed, 1 a check failed or a node died
    error: str | None = None


class _SyncProgress(can.Listener):
    """Tracks simulated time from HIL_SYNC frames; counts every frame on the bus."""

    def __init__(self) -> None:
        self.sim_time_s = 0.0
        self.frames = 0
        self._decode_sync = sync_decoder()  # the lock-step ECU's own HIL_SYNC decoding

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        sync = self._decode_sync(msg)
        if sync is not None:
            self.sim_time_s = sync[1]


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def run(cfg: RunConfig) -> RunResult:
    """Run one scenario end to end; never leaves a node process behind."""
    out = cfg.out_dir
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("trace.csv", "summary.json", "ecu_stats.json", "plant.json", "bus.blf",
                  "bus.url"):
        (out / stale).unlink(missing_ok=True)
    started = time.monotonic()
    embedded = EmbeddedBus().start() if wants_embedded_bus(cfg.bus) else None
    if embedded:  # the URL carries the run's secret: printed below and kept 0600 in the run folder
        bus_opts = replace(cfg.bus, interface="remote", channel=embedded.url)
        embedded.write_url(out)
    else:  # what python-can resolves from the options, its config file and CAN_* variables
        resolved = resolve_config(cfg.bus)
        bus_opts = replace(cfg.bus, interface=resolved.get("interface"),
                           channel=resolved.get("channel"))
    log_bus = embedded.local_bus() if embedded else open_bus(cfg.bus)
    if cfg.progress:
        join = f"-i {bus_opts.interface} -c {bus_opts.channel}"
        where = f"; URL also in {out / 'bus.url'}" if embedded else ""
        print(f"bus: {join} (lcacc monitor {join}; lcacc inject {join} ...{where})",
              file=sys.stderr)
    progress = _SyncProgress()
    writer = can.BLFWriter(out / "bus.blf")
    notifier = can.Notifier(log_bus, [writer, progress], timeout=0.05)  # quick stop()
    # the secret URL goes to the nodes in their environment (private to the user), not in
    # their argv (which every local user can read in /proc/PID/cmdline)
    node_bus = replace(bus_opts, channel=None) if embedded else bus_opts
    common = [*bus_argv(node_bus), "--clock", cfg.clock]
    ecu_args = ["ecu", *common, "--controller", cfg.controller,
                "--stats-out", str(out / "ecu_stats.json")]
    if cfg.params_file:
        ecu_args += ["--params", cfg.params_file]
    if cfg.solver:
        ecu_args += ["--solver", cfg.solver]
    ecu = Node("ecu", python_module_argv("lcacc_ecu", *ecu_args), out / "ecu.log")
    watchdog = [] if cfg.watchdog_s is None else ["--watchdog", str(cfg.watchdog_s)]
    plant = Node(
        "plant",
        python_module_argv(
            "hil", "plant", cfg.scenario_ref, *common,
            "--trace", str(out / "trace.csv"), "--result", str(out / "plant.json"), *watchdog,
            *(["--params", cfg.params_file] if cfg.params_file else []),
        ),
        out / "plant.log",
    )
    error: str | None = None
    env = child_env()
    if embedded:
        env["CAN_CHANNEL"] = embedded.url
    try:
        ecu.start(env)
        plant.start(env)
        error = _supervise(cfg, ecu, plant, progress)
    finally:
        ecu_code = ecu.stop()
        plant.stop()
        notifier.stop()
        log_bus.shutdown()
        if embedded:
            embedded.close()
    if error is None and ecu_code not in (0, -15):
        error = f"ecu: {describe_exit(ecu_code)} at shutdown\n{ecu.tail()}"
    wall = time.monotonic() - started
    summary = build_summary(cfg, bus_opts, out, wall, progress.frames, error)
    (out / "summary.json").write_text(json.dumps(clean_json(summary), indent=2, allow_nan=False))
    code = 0 if summary["passed"] else 1
    return RunResult(summary, code, error)


def wants_embedded_bus(opts: BusOptions) -> bool:
    """No interface named anywhere python-can looks (option, config file, CAN_INTERFACE)."""
    return opts.interface is None and opts.config is None and not os.environ.get("CAN_INTERFACE")


def _supervise(cfg: RunConfig, ecu: Node, plant: Node, progress: _SyncProgress) -> str | None:
    """Wait for the plant to finish; report a node that dies first. Returns an error or None."""
    duration = cfg.scenario.duration_s
    show = cfg.progress and sys.stderr.isatty()
    last_shown = 0.0
    while True:
        dead = wait_any([ecu, plant], time.monotonic() + 0.5)
        if show and time.monotonic() - last_shown > 1.0:
            pct = 100.0 * min(1.0, progress.sim_time_s / duration) if duration else 100.0
            print(f"\r{cfg.scenario.name}: {progress.sim_time_s:6.1f} / {duration:.1f} s "
                  f"simulated ({pct:3.0f} %)", end="", file=sys.stderr, flush=True)
            last_shown = time.monotonic()
        if dead is None:
            continue
        if show:
            print(file=sys.stderr)
        if dead is plant and plant.returncode == 0:
            return None
        other = "plant" if dead is ecu else "ecu"
        return (f"{dead.name} died ({describe_exit(dead.returncode)}); stopped the {other}.\n"
                f"last lines of {dead.name}.log:\n{dead.tail()}")


#: Default kinds whose result block is a top-level summary entry (under the kind's name).
DEFAULT_BLOCKS = ("iso15622", "comfort", "time_gap")


def build_summary(
    cfg: RunConfig,
    bus_opts: BusOptions,
    out: Path,
    wall_time_s: float,
    bus_frames: int,
    error: str | None,
) -> dict[str, Any]:
    """summary.json: scenario, run facts, trace metrics, ECU statistics, checks, verdict."""
    trace_path = out / "trace.csv"
    rows = read_trace(trace_path) if trace_path.exists() else []
    ecu = _read_json(out / "ecu_stats.json")
    plant = _read_json(out / "plant.json")
    params = run_params(cfg.params_file)
    results, blocks = judge(cfg.scenario.expectations, rows, params) if rows else ([], {})
    for o in cfg.scenario.opt_outs if rows else ():
        blocks[o.kind] = {**measure(o.kind, rows, params), "judged": False, "reason": o.reason}
    checks = [vars(c) for c in results]
    sim_time = float(rows[-1]["t_s"]) + cfg.scenario.step_s if rows else 0.0
    frames = ecu.get("frames", {})
    completed = bool(rows) and error is None and plant.get("completed", False)
    metrics = trace_metrics(rows)
    return {
        "scenario": cfg.scenario.name,
        "controller": cfg.controller,
        "clock": cfg.clock,
        "interface": bus_opts.interface,
        "channel": "embedded" if wants_embedded_bus(cfg.bus) else bus_opts.channel,
        "sim_time_s": round(sim_time, 3),
        "wall_time_s": round(wall_time_s, 3),
        "realtime_factor": round(sim_time / wall_time_s, 2) if wall_time_s > 0 else None,
        # the stepping loop alone, without the nodes' start-up and shutdown
        "realtime_factor_loop": (round(sim_time / plant["loop_wall_s"], 2)
                                 if plant.get("loop_wall_s") else None),
        "ecu_cycles": ecu.get("cycles", 0),
        **metrics,
        # the product checks judged on every run (hil/judge/drive.py); None: no trace
        **{kind: blocks.get(kind) for kind in DEFAULT_BLOCKS},
        "opted_out": [{"kind": o.kind, "reason": o.reason} for o in cfg.scenario.opt_outs],
        "ecu_compute_us": ecu.get("compute_us", percentiles([])),
        "ecu_lateness_us": ecu.get("lateness_us", percentiles([])),
        "ecu_period_mean_ms": ecu.get("period_mean_ms"),
        "deadline_misses": ecu.get("deadline_misses", 0),
        "frames": {
            "sent": ecu.get("frames_sent", 0),
            "received": frames.get("accepted", 0),
            "rejected": frames.get("rejected", 0),
            "on_bus": bus_frames,
        },
        "plant": plant,
        "watchdog": plant.get("watchdog"),
        "faults": plant.get("faults", []),
        "spoofed": ecu.get("spoofed"),
        "security": {"ecu": ecu.get("security"), "command_guard": plant.get("command_guard")},
        "checks": checks,
        "completed": completed,
        "error": error,
        "passed": completed and all(c["passed"] for c in checks),
    }
