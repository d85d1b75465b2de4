"""Regenerate the golden lock-step references that the integration tests pin.

Per scenario (s1, s2) one lock-step run on the embedded bus gives both references:

- ``tests/data/golden/NAME.trace.csv.gz``: the closed-loop trace, pinned byte for byte by
  tests/integration/test_golden_traces.py;
- ``tests/data/golden/NAME.bus.log.gz``: the run's bus log (candump format, simulated time)
  reduced to what the ECU consumes and its ECU_CMD/ECU_STATUS, pinned by
  tests/integration/test_golden_logs.py: `lcacc replay` of it must be identical.

Run it only for a deliberate behaviour change (a controller or plant change):

    python tools/update_golden.py [NAME ...]

Before overwriting, it replays the old reference log through the current ECU and prints the
diff summary (commands identical, largest difference per signal, first divergence): put that
summary and why the behaviour changed into the commit message.
"""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import can

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hil.logs.replay import ReplayError, replay_log  # noqa: E402
from hil.trace import first_difference  # noqa: E402
from lcacc_ecu.can.contract import ECU_CONSUMED, message_id  # noqa: E402
from lcacc_ecu.core.params import Params  # noqa: E402

GOLDEN = ROOT / "tests" / "data" / "golden"
SCENARIOS = ("s1", "s2", "fault_tour")  # fault_tour: pins the in-process run too
LOGGED = ("s1", "s2")  # the scenarios with a reference bus log
#: What the reference log keeps: the ECU's inputs and the commands replay compares.
LOG_IDS = frozenset(message_id(n) for n in (*ECU_CONSUMED, "ECU_CMD", "ECU_STATUS"))


def record(name: str, out: Path) -> bytes:
    """Run ``name`` in lock-step on the embedded bus; return its trace.csv bytes."""
    subprocess.run([sys.executable, "-m", "hil", "run", name, "--quiet", "--out", str(out)],
                   check=False, capture_output=True, text=True, timeout=600)
    return (out / "trace.csv").read_bytes()


def reference_log(blf: Path, dest: Path, epoch_s: float) -> int:
    """Write the reduced candump log of ``blf`` to ``dest`` (gzip without a timestamp, so
    the same frames give the same bytes); returns the number of frames kept. Frames are
    stamped in simulated time: the run's BLF carries ``epoch_s`` + simulated time, which
    would make every regeneration differ and puts the drive at a wall-clock date."""
    kept = 0
    with can.BLFReader(blf) as reader, gzip.GzipFile(dest, "wb", mtime=0) as gz:
        import io

        text = io.TextIOWrapper(gz, encoding="ascii", newline="\n")
        writer = can.CanutilsLogWriter(text)
        for msg in reader:
            if msg.arbitration_id in LOG_IDS and not msg.is_extended_id:
                msg.timestamp = round(msg.timestamp - epoch_s, 6)
                writer.on_message_received(msg)
                kept += 1
        text.flush()
        text.detach()
    return kept


def summary(result: dict) -> str:
    """One paragraph of a replay diff, for the commit message."""
    diffs = ", ".join(f"{k} {v:g}" for k, v in result["max_abs_diff"].items() if v) or "none"
    first = result["first_divergence"]
    where = (f"; first divergence at t = {first['t_s']} s: {first['signal']} "
             f"{first['recorded']} -> {first['replayed']}") if first else ""
    return (f"{result['commands_identical']}/{result['commands_compared']} commands identical, "
            f"{result['commands_missing']} missing; max |diff|: {diffs}{where}")


def main(names: list[str]) -> None:
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for name in names or SCENARIOS:
        if name not in SCENARIOS:
            sys.exit(f"update_golden: {name!r} is not one of {', '.join(SCENARIOS)}")
        old_log = GOLDEN / f"{name}.bus.log.gz"
        logged = name in LOGGED
        if logged and old_log.exists():
            try:
                print(f"{name}: old reference log replayed through the current ECU: "
                      f"{summary(replay_log(old_log, Params()))}")
            except ReplayError as exc:
                print(f"{name}: old reference log unusable: {exc}")
        with tempfile.TemporaryDirectory() as tmp:
            data = record(name, Path(tmp))
            run = json.loads((Path(tmp) / "summary.json").read_text())
            epoch = float((run.get("bus_log") or {}).get("epoch_s") or 0.0)
            kept = reference_log(Path(tmp) / "bus.blf", old_log, epoch) if logged else 0
        trace = GOLDEN / f"{name}.trace.csv.gz"
        if trace.exists():
            diff = first_difference(data.decode(), gzip.decompress(trace.read_bytes()).decode())
            print(f"{name}: new trace against the old reference: {diff or 'equal'}")
        trace.write_bytes(gzip.compress(data, mtime=0))
        rows = data.count(b"\n") - 1
        log = (f"; bus log {kept} frames, {old_log.stat().st_size} bytes gzipped"
               if logged else "")
        print(f"{name}: trace {len(data)} bytes, {rows} rows{log}")


if __name__ == "__main__":
    main(sys.argv[1:])
