"""`lcacc run`: bus + ECU process + plant process, then the run's results.

The launcher owns the bus (an embedded loopback server unless the user names an interface),
logs every frame on it to ``bus.blf`` and each ``--log`` file (``hil.bus.log``: simulated
time in lock-step), starts the two nodes as separate OS processes, shows
progress from the HIL sync frames, stops everything in order, and turns the plant's trace,
the ECU's statistics and the scenario's expectations into ``summary.json``.

Failing cleanly:

- :func:`preflight` checks everything that can be wrong with the request (the ECU's period
  against the scenario's step, the bus, the results folder) before anything is started or
  deleted; a problem raises :class:`ConfigError` (one line, exit 2).
- The run writes into a hidden folder next to ``--out`` (``.NAME.partial-PID``) and moves its
  files into ``--out`` at the end, ``summary.json`` last: the previous results stay intact
  until the new ones are complete, and a run killed with SIGKILL leaves only that folder,
  named as partial, with the nodes' periodic statistics in it.
- SIGINT/SIGTERM (once or repeatedly, to the launcher or its whole process group) stop both
  nodes, and the run's results are written with ``completed: false`` and ``interrupted``;
  the exit status is 128 + the signal (130, 143).
- A full disk ends the run with exit 1, ``disk full`` in the error and the summary if it fits.
"""

from __future__ import annotations

import errno
import json
import os
import secrets
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from hil.analysis.summary import RunSummary, clean_json, trace_metrics
from hil.bus.inproc_bus import INTERFACE as INPROC_INTERFACE
from hil.bus.lean_virtual import INTERFACE as VIRTUAL_INTERFACE
from hil.bus.log import BusLog, LogFormatError, channel_name, log_format
from hil.judge.device import device_checks
from hil.judge.expectations import judge, measure
from hil.progress import Progress
from hil.rig.processes import Node, child_env, describe_exit, python_module_argv, wait_any
from hil.rig.run_params import run_params
from hil.scenario.schema import Scenario
from hil.trace import read_trace
from lcacc_ecu import rt
from lcacc_ecu.can.bus import BusError, BusOptions, open_bus, resolve_config
from lcacc_ecu.can.contract import ECU_RECEIVE, message_id, sync_decoder
from lcacc_ecu.can.dbc import cycle_time_s, load_database
from lcacc_ecu.can.secoc import KEY_BYTES, KEY_ENV, KEY_FILE, SecOc
from lcacc_ecu.cli_options import ConfigError, bus_argv, bus_open_error
from lcacc_ecu.diag.security import MIN_SECRET_BYTES, SECRET_ENV
from lcacc_ecu.fsutil import write_json_atomic, write_private
from lcacc_ecu.process import StopFlag, stop_on_signals
from lcacc_ecu.rt import RtRequest
from lcacc_ecu.stats import percentiles

if TYPE_CHECKING:  # the embedded bus (python-can-remote, ~45 ms) only for a run that makes one
    from hil.bus.server import EmbeddedBus

#: Every file a run writes into its results folder; summary.json is moved into place last.
RESULT_FILES = ("trace.csv", "ecu_stats.json", "plant.json", "bus.blf", "ecu.log",
                "plant.log", "bus.url", "uds.key", KEY_FILE, "dtc.json", "calibration.json",
                "report.html", "summary.json")
#: The run's SecurityAccess secret for the ECU (hex, 0600): what `lcacc diag
#: --uds-secret-file` reads to unlock this run's ECU (lcacc_ecu/diag/security.py).
UDS_KEY_FILE = "uds.key"
#: Exit status of the plant when it cannot write its trace or results (hil.cli plant).
PLANT_DISK_FULL = 6
STOP_TIMEOUT_S = 2.5  # interrupted: SIGTERM -> SIGKILL for the nodes, every node gone in < 3 s
#: --rt: the embedded bus relay's priority below the ECU's (the plant runs 1 below)
BUS_BELOW = 2
DRAIN_MAX_S = 10.0  # after the nodes stopped: the bus logs catch up with the queued frames
CAUGHT_UP_QUIET_S = 0.02  # ... and once every frame the nodes sent is logged, this long quiet
SUPERVISE_RUN = (0.05, 0.05)  # a run's supervision (window, poll s): progress and node exits
SUPERVISE_END = (0.01, 0.01)  # ... from the last sync on: plant.json, the nodes' exits
FINISH_TIMEOUT_S = 15.0  # a completed run: the nodes' exit (stats written) on a loaded machine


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
    lockstep_timeout_s: float = 10.0  # the ECU waits this long for a paused time master
    rt: RtRequest = field(default_factory=RtRequest)  # --rt: the ECU's priority, plant one below
    state_dir: Path | None = None  # the ECU's DTC memory; None: the run folder
    rear_traffic: str | None = None  # plant --rear-traffic; None: as the scenario file says
    logs: tuple[Path, ...] = ()  # --log files besides bus.blf, format from the extension
    profile: str = "product"  # --profile: the ECU's calibration (lcacc_ecu/profiles/)
    hold: bool = False  # --hold: the rig stays up after the scenario until stopped
    ecu: str = "ours"  # "external": no ECU started, the device on the bus is judged
    report: bool = True  # write report.html (sweeps and the battery: no)
    panel: bool = False  # --panel: the live panel on the run's bus (hil.third_node.panel)
    secoc: bool = False  # --secoc: authenticated frames on CAN FD with a key of this run


@dataclass
class RunResult:
    summary: RunSummary
    exit_code: int  # 0 passed, 1 a check failed or a node died
    error: str | None = None


class _SyncProgress(can.Listener):
    """Tracks simulated time from HIL_SYNC frames; counts every frame on the bus, and those
    of the two nodes' contract (what the ECU and the plant send, :data:`ECU_RECEIVE`)."""

    def __init__(self, secoc: SecOc | None = None) -> None:
        self.sim_time_s = 0.0
        self.frames = 0
        self.node_frames = 0
        self.syncs = 0
        self._node_ids = frozenset(message_id(name) for name in ECU_RECEIVE)
        self._decode_sync = sync_decoder()  # the lock-step ECU's own HIL_SYNC decoding
        self._secoc = secoc  # a secured run: HIL_SYNC is read as the ECU reads it, verified
        self._sync_id = load_database().get_message_by_name("HIL_SYNC").frame_id

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        self.node_frames += msg.arbitration_id in self._node_ids
        if msg.arbitration_id != self._sync_id:
            return  # counted; only syncs are read (and, secured, verified: one CMAC each)
        if self._secoc is not None:
            opened = self._secoc.open(msg)
            if opened is None:
                return
            msg = opened
        sync = self._decode_sync(msg)
        if sync is not None:
            self.syncs += 1
            self.sim_time_s = sync[1]


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


class _SafeListener(can.Listener):
    """Wraps the bus log writers: a full disk ends the bus log (noted), not the notifier thread."""

    def __init__(self, inner: can.Listener) -> None:
        self.inner = inner
        self.error: str | None = None

    def on_message_received(self, msg: can.Message) -> None:
        if self.error is None:
            try:
                self.inner.on_message_received(msg)
            except OSError as exc:
                self.error = _disk_text(exc)

    def stop(self) -> None:
        try:
            self.inner.stop()
        except OSError as exc:
            self.error = self.error or _disk_text(exc)


def _disk_full(folder: Path, below_bytes: int = 64 * 1024) -> bool:
    """The file system holding ``folder`` has (almost) no space left."""
    try:
        st = os.statvfs(folder)
    except OSError:
        return False
    return st.f_bavail * st.f_frsize < below_bytes


def _disk_text(exc: OSError) -> str:
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return "disk full"
    return exc.strerror or str(exc)


@dataclass
class Prepared:
    """What :func:`preflight` opened and decided."""

    work: Path  # the hidden folder the run writes into
    bus_opts: BusOptions  # what the nodes are told
    log_bus: can.BusABC | None  # the launcher's own bus (None: embedded, opened later)
    bus_log: BusLog | None  # bus.blf and the --log files, open (None: asked for none)


def partial_dir(out: Path) -> Path:
    return out.parent / f".{out.name}.partial-{os.getpid()}"


def preflight(cfg: RunConfig, *, bus_log: bool = True) -> Prepared:
    """Everything that can be wrong with the request, checked before anything starts or is
    deleted; a problem raises :class:`ConfigError` (exit 2) naming it. ``bus_log``: open
    bus.blf and the --log files (an in-process run has no bus to log)."""
    _check_step(cfg)
    _check_logs(cfg.logs)
    bus_opts, log_bus = _open_given_bus(cfg)
    try:
        work = _results_folder(cfg.out_dir)
        log = _open_bus_log(cfg, work, bus_opts) if bus_log else None
    except BaseException:
        if log_bus is not None:
            log_bus.shutdown()
        raise
    return Prepared(work, bus_opts, log_bus, log)


def _check_step(cfg: RunConfig) -> None:
    """Lock-step runs one ECU cycle per plant step: the two periods must be one."""
    params = run_params(cfg.params_file, cfg.profile)
    step = cfg.scenario.step_s
    if abs(params.timing.T - step) > 1e-9:
        where = f"parameter file {cfg.params_file}" if cfg.params_file else "the default parameters"
        raise ConfigError(f"the ECU's timing.T = {params.timing.T:g} s ({where}) must equal the "
                          f"scenario's step_s = {step:g} s ({cfg.scenario.source}): lock-step runs "
                          "one ECU cycle per plant step")


def _check_logs(logs: tuple[Path, ...]) -> None:
    """Every --log file has a known format and a folder to go in."""
    for path in logs:
        try:
            log_format(path)
        except LogFormatError as exc:
            raise ConfigError(str(exc)) from exc
        if path.is_dir() or not path.parent.is_dir():
            raise ConfigError(f"--log {path}: " + ("is a folder" if path.is_dir()
                                                   else f"folder {path.parent} does not exist"))


def _open_given_bus(cfg: RunConfig) -> tuple[BusOptions, can.BusABC | None]:
    """The options the nodes are told, and the launcher's own connection to a bus the user
    gave (None: the run embeds its bus, opened later)."""
    if wants_embedded_bus(cfg.bus):
        return cfg.bus, None
    try:
        resolved = resolve_config(cfg.bus)
    except BusError as exc:
        raise ConfigError(str(exc)) from exc
    iface = resolved.get("interface")
    if iface in ("virtual", VIRTUAL_INTERFACE, INPROC_INTERFACE):
        raise ConfigError(f"interface {iface!r} is in-process only: the ECU and the plant run "
                          "as separate processes and would never see each other - omit -i "
                          "(the run embeds a bus) or use socketcan/remote")
    bus_opts = replace(cfg.bus, interface=iface, channel=resolved.get("channel"))
    try:
        return bus_opts, open_bus(cfg.bus, fd=cfg.secoc)  # the wire as it is: secured too
    except Exception as exc:  # python-can raises many kinds; the user gets one line
        raise bus_open_error(cfg.bus, exc) from exc


def _results_folder(out: Path) -> Path:
    """A fresh hidden folder beside ``out`` for the run to write into, proven writable."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        work = partial_dir(out)
        if work.exists():
            shutil.rmtree(work)
        work.mkdir()
        probe = work / ".probe"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write a results folder there: "
                          f"{_disk_text(exc)}") from exc
    return work


def _open_bus_log(cfg: RunConfig, work: Path, bus_opts: BusOptions) -> BusLog:
    """bus.blf and the --log files, open (lock-step: stamped run start + simulated time)."""
    try:
        return BusLog([work / "bus.blf", *cfg.logs], lockstep=cfg.clock == "lockstep",
                      channel=channel_name(bus_opts.interface, bus_opts.channel),
                      epoch_s=round(time.time(), 3))
    except OSError as exc:
        shutil.rmtree(work, ignore_errors=True)
        raise ConfigError(f"a bus log cannot be written: {_disk_text(exc)}") from exc


def publish(work: Path, out: Path) -> None:
    """Move the run's files from ``work`` into ``out`` (each one atomically, summary.json
    last), remove result files of an older run that this one did not write, drop ``work``.
    Other files in ``out`` are left alone."""
    if not out.exists():
        os.rename(work, out)
        return
    names = [n for n in RESULT_FILES if (work / n).exists()]
    for name in RESULT_FILES:
        if name in names:
            os.replace(work / name, out / name)
        else:
            (out / name).unlink(missing_ok=True)
    shutil.rmtree(work, ignore_errors=True)


@dataclass
class _Rig:
    """What one run opened, so that :func:`_close_rig` can close it all, in order."""

    bus_opts: BusOptions  # what the nodes and tools are told
    log_bus: can.BusABC | None  # the launcher's own connection (bus logs, progress)
    embedded: EmbeddedBus | None = None
    bus_rt: rt.RtState | None = None  # --rt on the embedded bus's relay
    notifier: can.Notifier | None = None
    panel: Any = None  # --panel's server (hil.third_node.panel.server.Panel)
    ecu: Node | None = None
    plant: Node | None = None


def run(cfg: RunConfig, stop: StopFlag | None = None) -> RunResult:
    """Run one scenario end to end; never leaves a node process behind.

    Raises :class:`ConfigError` before anything starts when the request cannot work."""
    stop = stop or stop_on_signals()
    prep = preflight(cfg)
    assert prep.bus_log is not None  # asked for by default
    work = prep.work
    started = time.monotonic()
    rig = _Rig(prep.bus_opts, prep.log_bus)
    blf = _SafeListener(prep.bus_log)
    secoc_key = secrets.token_bytes(KEY_BYTES) if cfg.secoc else None
    progress = _SyncProgress(SecOc(secoc_key, load_database()) if secoc_key else None)
    error: str | None = None
    held: RunSummary | None = None  # --hold: the verdict at the scenario's end
    identity: dict[str, Any] | None = None  # --ecu external: what the device said about itself
    try:
        if rig.log_bus is None:
            _embed_bus(cfg, rig, work)
        if cfg.progress:
            _say_how_to_join(rig, work)
        assert rig.log_bus is not None  # the given bus, or the embedded one's local end
        rig.notifier = can.Notifier(rig.log_bus, [blf, progress], timeout=0.05)  # quick stop
        if cfg.panel:
            rig.panel = start_panel(cfg, rig.embedded.url if rig.embedded else None,
                                    rig.bus_opts, secoc_key)
        error, held, identity = _drive(cfg, rig, work, progress, stop, started, secoc_key)
    finally:
        codes = _close_rig(cfg, rig, blf, progress, stop, work)
    if held is not None:  # a signal is how a hold ends; a node that died meanwhile is not
        return _finish_hold(cfg, held, work, cfg.out_dir, stop, codes)
    interrupted = stop.signal_name if stop.is_set() else None
    error = _run_error(error, codes.get("ecu", 0), rig.ecu, interrupted, work, blf)
    wall = time.monotonic() - started
    rows = trace_rows(work)  # read once: the verdict and the report are made from it
    summary = build_summary(cfg, rig.bus_opts, work, wall, progress.frames, error, rows)
    if summary["device"] is not None:  # --ecu external
        summary["device"]["identification"] = identity
    summary["interrupted"] = interrupted
    summary["rt"]["bus"] = rig.bus_rt.as_dict() if rig.bus_rt is not None else None
    # how the bus logs are stamped: lock-step, epoch_s + the trace's t_s; real time, wall time
    summary["bus_log"] = {"clock": "simulated" if prep.bus_log.lockstep else "wall",
                          "epoch_s": prep.bus_log.epoch_s if prep.bus_log.lockstep else None}
    code = 128 + (stop.signum or signal.SIGINT) if interrupted else 0 if summary["passed"] else 1
    write_report(cfg, work, summary, rows)
    return _write_results(work, cfg.out_dir, summary, error, code, interrupted is not None)


def _embed_bus(cfg: RunConfig, rig: _Rig, work: Path) -> None:
    """The run's own bus (no -i given): the embedded server, its URL (0600) in ``work``."""
    from hil.bus.server import EmbeddedBus  # before SCHED_FIFO: an import is no real-time work

    if cfg.rt.rt:  # the relay is the wire between the nodes: real time as they are
        rig.bus_rt = rt.apply(replace(cfg.rt, priority=cfg.rt.priority - BUS_BELOW),
                              lambda _text: None)  # the command line says it once
    rig.embedded = EmbeddedBus().start()
    rig.bus_opts = replace(cfg.bus, interface="remote", channel=rig.embedded.url)
    rig.log_bus = rig.embedded.local_bus()
    rig.embedded.write_url(work)  # the URL carries the run's secret: kept 0600


def _say_how_to_join(rig: _Rig, work: Path) -> None:
    """How a tool joins the run's bus, on stderr. The secret URL itself stays off the screen
    and out of the commands suggested (a -c URL would be in their argv, readable by every
    local user)."""
    embedded = rig.embedded is not None
    join = _join_options(rig.bus_opts, work, embedded)
    where = "; the file (0600) holds the URL while the run lasts" if embedded else ""
    print(f"bus: {join} (lcacc monitor {join}; lcacc inject {join} ...{where})",
          file=sys.stderr)


def _drive(cfg: RunConfig, rig: _Rig, work: Path, progress: _SyncProgress, stop: StopFlag,
           started: float, secoc_key: bytes | None
           ) -> tuple[str | None, RunSummary | None, dict[str, Any] | None]:
    """Start the nodes and supervise the scenario (and --hold): the error, the held
    verdict, an external device's identification."""
    # the secret URL goes to the nodes in their environment (private to the user), not in
    # their argv (which every local user can read in /proc/PID/cmdline); a remote bus's URL
    # carries its secret, whoever started the bus
    bus_opts = rig.bus_opts
    secret_url = rig.embedded.url if rig.embedded else (
        bus_opts.channel if bus_opts.interface == "remote" else None)
    node_bus = replace(bus_opts, channel=None) if secret_url else bus_opts
    rig.ecu, rig.plant = _nodes(cfg, node_bus, work)
    env = child_env()
    if secret_url:
        env["CAN_CHANNEL"] = secret_url
    if secoc_key is not None:  # the nodes' key in their environment, the tools' in a file
        env[KEY_ENV] = secoc_key.hex()
        write_private(work / KEY_FILE, secoc_key.hex() + "\n")
    if rig.ecu is not None and not stop.is_set():
        rig.ecu.start({**env, SECRET_ENV: write_uds_secret(work)})
    if stop.is_set():
        return None, None, None
    rig.plant.start(env)
    if stop.is_set():
        return None, None, None
    error = _supervise(cfg, rig.ecu, rig.plant, progress, stop, work / "plant.json")
    held = None
    if error is None and cfg.hold and not stop.is_set() and rig.plant.returncode is None:
        assert rig.ecu is not None  # --hold is for our ECU (the CLI refuses it otherwise)
        held = _hold(cfg, bus_opts, work, started, progress, rig.ecu, rig.plant, stop,
                     rig.embedded)
    identity = None
    if cfg.ecu == "external" and not stop.is_set():  # the UDS client (udsoncan, ~30 ms) for it
        from hil.third_node.identify import identify

        identity = identify(bus_opts)
    return error, held, identity


def _nodes(cfg: RunConfig, node_bus: BusOptions, work: Path) -> tuple[Node | None, Node]:
    """The ECU process (None: --ecu external, the device is the ECU) and the plant process,
    not started."""
    common = [*bus_argv(node_bus), "--clock", cfg.clock]
    ecu = None
    if cfg.ecu == "ours":
        ecu_args = ["ecu", *common, "--controller", cfg.controller, "--profile", cfg.profile,
                    "--stats-out", str(work / "ecu_stats.json"),
                    "--lockstep-timeout", str(cfg.lockstep_timeout_s),
                    "--state-dir", str(cfg.state_dir or work),
                    *(["--params", cfg.params_file] if cfg.params_file else []),
                    *(["--solver", cfg.solver] if cfg.solver else [])]
        ecu = Node("ecu", python_module_argv("lcacc_ecu", *ecu_args, *rt_argv(cfg.rt)),
                   work / "ecu.log")
    watchdog = [] if cfg.watchdog_s is None else ["--watchdog", str(cfg.watchdog_s)]
    plant = Node(
        "plant",
        python_module_argv(
            "hil", "plant", cfg.scenario_ref, *common,
            "--trace", str(work / "trace.csv"), "--result", str(work / "plant.json"),
            "--profile", cfg.profile,
            *watchdog, *(["--params", cfg.params_file] if cfg.params_file else []),
            *rt_argv(cfg.rt, below=1),
            *(["--rear-traffic", cfg.rear_traffic] if cfg.rear_traffic else []),
            *(["--hold"] if cfg.hold else []),
        ),
        work / "plant.log",
    )
    return ecu, plant


def _close_rig(cfg: RunConfig, rig: _Rig, blf: _SafeListener, progress: _SyncProgress,
               stop: StopFlag, work: Path) -> dict[str, int]:
    """Stop the panel, the nodes (their exit codes), the logs and the bus, in that order."""
    if rig.panel is not None:
        steps = None if stop.is_set() else _read_json(work / "plant.json").get("steps")
        rig.panel.close(steps if isinstance(steps, int) else None)  # one sample a step
        rig.panel.bus.shutdown()  # its own connection (start_panel)
    codes = stop_nodes([n for n in (rig.ecu, rig.plant) if n is not None and n.started],
                       STOP_TIMEOUT_S if stop.is_set() else FINISH_TIMEOUT_S)
    if rig.notifier is not None:
        if not stop.is_set():  # interrupted: stop now (< 3 s), the log may miss the tail
            _drain(progress, DRAIN_MAX_S, plant_only=cfg.ecu == "external",
                   sent=_nodes_sent(cfg, work))
        rig.notifier.stop()  # stops the bus logs too
    else:
        blf.stop()
    if rig.log_bus is not None:
        rig.log_bus.shutdown()
    if rig.embedded:
        rig.embedded.close()
    if rig.bus_rt is not None:
        rt.revert(rig.bus_rt)  # judging the run is no real-time work
    return codes


def _run_error(error: str | None, ecu_code: int | None, ecu: Node | None,
               interrupted: str | None, work: Path, blf: _SafeListener) -> str | None:
    """What went wrong with the run, in words (None: nothing; an interruption is reported
    as one, not as the errors it caused)."""
    if interrupted:
        error = None
    elif error is None and ecu_code not in (0, -15, 143):  # 143: a SIGTERM in its start-up
        error = f"ecu: {describe_exit(ecu_code)} at shutdown\n{ecu.tail() if ecu else ''}"
    if error is not None and not error.startswith("disk full") and _disk_full(work):
        error = f"disk full in {work.parent} ({error.splitlines()[0]})"
    if blf.error and not interrupted:
        error = (error + "\n" if error else "") + f"bus log incomplete: {blf.error}"
    return error


def _write_results(work: Path, out: Path, summary: RunSummary, error: str | None,
                   code: int, interrupted: bool) -> RunResult:
    """summary.json into ``work``, then ``work`` published as ``out``; a failure to write
    either fails the run (unless it was interrupted, which keeps its exit status)."""
    try:
        write_json_atomic(work / "summary.json", clean_json(summary))
    except OSError as exc:
        error = (error + "\n" if error else "") + f"summary.json not written: {_disk_text(exc)}"
        summary["error"], code = error, code if interrupted else 1
    try:
        publish(work, out)
    except OSError as exc:
        error = (error + "\n" if error else "") + (
            f"results left in {work} (moving them to {out} failed: {_disk_text(exc)})")
        summary["error"] = error
        code = code if interrupted else 1
    return RunResult(summary, code, error)


def trace_rows(work: Path) -> list[dict[str, Any]]:
    """The run's trace rows (none when the plant wrote no trace)."""
    trace = work / "trace.csv"
    return read_trace(trace) if trace.exists() else []


def write_report(cfg: RunConfig, work: Path, summary: RunSummary,
                 rows: list[dict[str, Any]] | None = None) -> None:
    """report.html beside the results (``cfg.report``), drawn from ``rows`` (None: read the
    trace); a failure to draw is noted in the summary (``report_error``), never the run's
    failure."""
    summary["report"] = None
    if not cfg.report:
        return
    from hil.analysis import run_report

    try:
        rows = trace_rows(work) if rows is None else rows
        run_report.write_report(work, summary, rows, run_params(cfg.params_file, cfg.profile),
                                cfg.scenario.description)
        summary["report"] = run_report.REPORT_FILE
    except Exception as exc:  # matplotlib, a full disk: the verdict stands without a picture
        summary["report_error"] = f"{type(exc).__name__}: {exc}"


def rt_argv(request: RtRequest, below: int = 0) -> list[str]:
    """A node's real-time options: the run's priority minus ``below`` (the plant one below
    the ECU, so the controller wins when both are ready on one CPU), the same CPU."""
    argv = ["--rt-priority", str(request.priority - below)] if request.rt else []
    return argv + (["--cpu", str(request.cpu)] if request.cpu is not None else [])


def _nodes_sent(cfg: RunConfig, work: Path) -> int | None:
    """How many frames our ECU and the plant say they sent (their result files in ``work``,
    written as they exited); None when unknown (an external ECU, a node that wrote none)."""
    if cfg.ecu != "ours":
        return None
    ecu = _read_json(work / "ecu_stats.json").get("frames_sent")
    plant = _read_json(work / "plant.json").get("frames_sent")
    return ecu + plant if isinstance(ecu, int) and isinstance(plant, int) else None


def _drain(progress: _SyncProgress, max_s: float, quiet_s: float = 0.2,
           plant_only: bool = False, sent: int | None = None) -> None:
    """Let the logger catch up with the frames still queued on its bus (a loaded machine lags
    by hundreds of frames): wait until none arrived for ``quiet_s``, at most ``max_s``.
    ``plant_only``: count the plant's HIL_SYNC frames only (an external device goes on
    talking after the plant stopped). ``sent``: the frames both nodes sent; once exactly that
    many contract frames have been logged, a short ``CAUGHT_UP_QUIET_S`` without more is
    enough (any other count - frames injected with contract IDs, frames a fault dropped -
    falls back to the quiet wait)."""
    def count() -> int:
        return progress.syncs if plant_only else progress.frames

    end = time.monotonic() + max_s
    seen = -1
    while seen != count() and time.monotonic() < end:
        seen = count()
        caught_up = sent is not None and progress.node_frames == sent
        time.sleep(CAUGHT_UP_QUIET_S if caught_up else quiet_s)


def stop_nodes(nodes: list[Node], timeout_s: float = STOP_TIMEOUT_S) -> dict[str, int]:
    """SIGTERM every node at once, wait for all up to ``timeout_s``, SIGKILL the rest."""
    for node in nodes:
        node.terminate()
    deadline = time.monotonic() + timeout_s
    return {node.name: node.stop(max(0.0, deadline - time.monotonic())) for node in nodes}


def wants_embedded_bus(opts: BusOptions) -> bool:
    """No interface named anywhere python-can looks (option, config file, CAN_INTERFACE)."""
    return opts.interface is None and opts.config is None and not os.environ.get("CAN_INTERFACE")


def _supervise(cfg: RunConfig, ecu: Node | None, plant: Node, progress: _SyncProgress,
               stop: StopFlag, plant_result: Path) -> str | None:
    """Wait for the plant to finish (held: for its plant.json to say the scenario completed);
    report a node that dies first. Returns an error or None (also when ``stop`` is set: the
    caller reports the interruption)."""
    bar = Progress(f"{cfg.scenario.name} [{run_label(cfg)}]", cfg.scenario.duration_s, "s",
                   enabled=cfg.progress)
    nodes = [n for n in (ecu, plant) if n is not None]
    dead = None
    last_sync = cfg.scenario.duration_s - 1.5 * cfg.scenario.step_s
    try:
        while True:
            # while the loop runs, the launcher (it relays every frame: the embedded bus) wakes
            # at 20 Hz, as wait_any always polled; from the last sync on, at 100 Hz with a
            # look at plant.json (reading it at 20 Hz all run long slowed the loop)
            end = progress.sim_time_s >= last_sync
            window, poll = SUPERVISE_END if end else SUPERVISE_RUN
            dead = wait_any(nodes, time.monotonic() + window, poll, stop)
            if stop.is_set():
                return None
            bar.update(progress.sim_time_s, "simulated")
            if dead is not None:
                break
            if end and _read_json(plant_result).get("completed"):  # held or not: at the end
                if cfg.hold:
                    return None
                if ecu in nodes:
                    # the scenario is over and the plant is exiting: the ECU's shutdown (its
                    # stats, ~0.1 s) overlaps the plant's; its exit is no longer a failure
                    ecu.terminate()
                    nodes.remove(ecu)
    finally:
        bar.close()
    if dead is plant and plant.returncode == 0:
        return None
    if dead is plant and plant.returncode == PLANT_DISK_FULL:
        return f"disk full: the plant could not write its results\n{plant.tail(3)}"
    other = "plant" if dead is ecu else "ecu"
    return (f"{dead.name} died ({describe_exit(dead.returncode)}); stopped the {other}.\n"
            f"last lines of {dead.name}.log:\n{dead.tail()}")


def start_panel(cfg: RunConfig, embedded_url: str | None, bus_opts: BusOptions,
                secoc_key: bytes | None = None) -> Any:
    """--panel: the live panel on its own connections to the run's bus (verifying and signing
    with the run's SecOC key, if any); its URL (a secret) on stderr, where the user's terminal
    shows it."""
    from hil.third_node.panel.server import Panel

    opts = BusOptions("remote", embedded_url, None) if embedded_url else bus_opts
    secoc = SecOc(secoc_key, load_database()) if secoc_key else None
    panel = Panel(open_bus(opts, secoc=secoc), f"{cfg.scenario.name} [{run_label(cfg)}]",
                  run_params(cfg.params_file, cfg.profile),
                  open_uds_bus=lambda: open_bus(opts)).start()
    print(f"panel: {panel.url}", file=sys.stderr, flush=True)
    return panel


def run_label(cfg: RunConfig) -> str:
    """What drives the car: the controller of our ECU, or the external device."""
    return "external ECU" if cfg.ecu == "external" else cfg.controller


def write_uds_secret(folder: Path) -> str:
    """A new SecurityAccess secret for this run's ECU, written to ``folder/uds.key`` readable
    by the owner only (0600); returned as the hex the ECU's environment carries."""
    text = secrets.token_hex(MIN_SECRET_BYTES)
    write_private(folder / UDS_KEY_FILE, text + "\n")
    return text


def _join_options(bus_opts: BusOptions, work: Path, embedded: bool) -> str:
    """The bus options a third tool joins this run with: the embedded bus by its URL file
    (the secret URL stays off the screen and out of argv), any other bus as named."""
    if embedded:
        from hil.bus.server import URL_FILE

        return f"-i remote --channel-file {work / URL_FILE}"
    if bus_opts.interface == "remote":  # the URL is a secret: never printed
        return "-i remote --channel-file <the URL file this run was given>"
    return f"-i {bus_opts.interface} -c {bus_opts.channel}"


def _hold(cfg: RunConfig, bus_opts: BusOptions, work: Path, started: float,
          progress: _SyncProgress, ecu: Node, plant: Node, stop: StopFlag,
          embedded: EmbeddedBus | None) -> RunSummary:
    """The scenario is over and judged; keep the ECU, the plant and the bus up until a signal
    (or a node's death). Returns the verdict as it stood at the scenario's end, with the
    hold's account added by :func:`_finish_hold`."""
    summary = build_summary(cfg, bus_opts, work, time.monotonic() - started, progress.frames,
                            None)
    join = _join_options(bus_opts, work, embedded is not None)
    verdict = "PASSED" if summary["passed"] else "FAILED"
    print(f"{cfg.scenario.name}: scenario over at {summary['sim_time_s']:.1f} s, {verdict}; "
          f"the rig stays up (lcacc diag {join} read vin; unlock with --uds-secret-file "
          f"{work / UDS_KEY_FILE}; lcacc monitor {join}); Ctrl-C ends the hold",
          file=sys.stderr, flush=True)
    held_at = time.monotonic()
    dead = None
    while not stop.is_set() and dead is None:
        dead = wait_any([ecu, plant], time.monotonic() + 0.5, stop=stop)
    error = None
    if dead is not None:
        error = (f"{dead.name} died during the hold ({describe_exit(dead.returncode)})\n"
                 f"{dead.tail()}")
    ended_by = stop.signal_name if stop.is_set() or dead is None else f"{dead.name} died"
    summary["hold"] = {"held_s": round(time.monotonic() - held_at, 3),
                       "ended_by": ended_by,
                       "error": error}
    return summary


def _finish_hold(cfg: RunConfig, summary: RunSummary, work: Path, out: Path,
                 stop: StopFlag, codes: dict[str, int]) -> RunResult:
    """summary.json of a held run: the scenario's verdict; exit 1 also when a node died or
    failed to stop during the hold (the device under test failing its tester)."""
    hold = summary["hold"]
    bad = {n: c for n, c in codes.items() if c not in (0, -15, 143)}
    if hold["error"] is None and bad:
        hold["error"] = "; ".join(f"{n}: {describe_exit(c)} at shutdown" for n, c in bad.items())
    summary["interrupted"] = None
    error = hold["error"]
    code = 0 if summary["passed"] and error is None else 1
    write_report(cfg, work, summary)
    write_json_atomic(work / "summary.json", clean_json(summary))
    publish(work, out)
    return RunResult(summary, code, error)


def build_summary(
    cfg: RunConfig,
    bus_opts: BusOptions,
    out: Path,
    wall_time_s: float,
    bus_frames: int,
    error: str | None,
    rows: list[dict[str, Any]] | None = None,
) -> RunSummary:
    """summary.json: scenario, run facts, trace metrics, ECU statistics, checks, verdict
    (``rows``: the trace, when the caller has read it already)."""
    rows = trace_rows(out) if rows is None else rows
    ecu = _read_json(out / "ecu_stats.json")
    plant = _read_json(out / "plant.json")
    params = run_params(cfg.params_file, cfg.profile)
    results, blocks = judge(cfg.scenario.expectations, rows, params) if rows else ([], {})
    for o in cfg.scenario.opt_outs if rows else ():
        blocks[o.kind] = {**measure(o.kind, rows, params), "judged": False, "reason": o.reason}
    device = None
    if cfg.ecu == "external":  # the device under test's health is part of the verdict
        cycle_s = cycle_time_s(load_database().get_message_by_name("ECU_CMD"))
        results += device_checks(plant, rows, cfg.clock, 1e3 * (cycle_s or cfg.scenario.step_s),
                                 params.modes.min_speed_mps)
        device = {"ecu": "external", "frames": plant.get("device"), "identification": None}
    checks = [vars(c) for c in results]
    sim_time = float(rows[-1]["t_s"]) + cfg.scenario.step_s if rows else 0.0
    frames = ecu.get("frames", {})
    completed = bool(rows) and error is None and bool(plant.get("completed", False))
    metrics = trace_metrics(rows)
    return {
        "scenario": cfg.scenario.name,
        "ecu": cfg.ecu,
        "controller": cfg.controller if cfg.ecu == "ours" else None,
        "profile": cfg.profile,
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
        "security": {"ecu": ecu.get("security"), "command_guard": plant.get("command_guard"),
                     # frames dropped by SecOC verification (--secoc; None: classic frames)
                     "secoc": {"ecu": ecu.get("secoc"), "plant": plant.get("secoc")}
                     if cfg.secoc else None},
        **metrics,
        # the product checks judged on every run (hil/judge/drive.py); None: no trace
        "iso15622": blocks.get("iso15622"),
        "comfort": blocks.get("comfort"),
        "time_gap": blocks.get("time_gap"),
        "aeb": blocks.get("aeb"),
        "opted_out": [{"kind": o.kind, "reason": o.reason} for o in cfg.scenario.opt_outs],
        "ecu_compute_us": ecu.get("compute_us", percentiles([])),
        "ecu_lateness_us": ecu.get("lateness_us", percentiles([])),
        "ecu_lateness_hist_ms": ecu.get("lateness_hist_ms"),
        "ecu_period_mean_ms": ecu.get("period_mean_ms"),
        "deadline_misses": ecu.get("deadline_misses", 0),
        # real time: the plant's steps on their absolute deadlines, as the ECU's cycles
        "plant_lateness_us": plant.get("lateness_us", percentiles([])),
        "plant_lateness_hist_ms": plant.get("lateness_hist_ms"),
        "plant_period_mean_ms": plant.get("period_mean_ms"),
        "plant_deadline_misses": plant.get("deadline_misses"),
        "rt": {"ecu": ecu.get("rt"), "plant": plant.get("rt")},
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
        "device": device,
        "checks": checks,
        "completed": completed,
        "error": error,
        "passed": completed and all(c["passed"] for c in checks),
    }
