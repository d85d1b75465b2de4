#!/usr/bin/env python3
"""Start-up of the ECU node: from spawning its process to its first frame on the bus.

    python tools/bench_startup.py --repeat 5

The ECU is started as ``lcacc run`` starts it (``python -m lcacc_ecu ecu``, lock-step clock,
on an embedded bus): in lock-step it announces itself with its first command frame at once, so
the time to that frame is its whole start-up (interpreter, imports, parameters, controller,
bus connection, UDS server). Prints min and median over the repeats, and the load average.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from warm_bytecode import compile_sources  # noqa: E402

from hil.bus.server import URL_FILE, EmbeddedBus  # noqa: E402
from hil.rig.processes import child_env  # noqa: E402
from lcacc_ecu.can.contract import message_id  # noqa: E402

COMMAND_ID = message_id("ECU_CMD")


def first_frame_s(folder: Path, timeout_s: float = 30.0) -> float:
    """Seconds from spawning the ECU to its first ECU_CMD on a fresh embedded bus."""
    with EmbeddedBus() as bus:
        bus.write_url(folder)
        tap = bus.local_bus()
        try:
            argv = [sys.executable, "-m", "lcacc_ecu", "ecu", "-i", "remote", "--channel-file",
                    str(folder / URL_FILE), "--clock", "lockstep", "--state-dir", str(folder)]
            started = time.monotonic()
            proc = subprocess.Popen(argv, env=child_env(), stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
            try:
                while time.monotonic() - started < timeout_s:
                    msg = tap.recv(0.5)
                    if msg is not None and msg.arbitration_id == COMMAND_ID:
                        return time.monotonic() - started
                    if proc.poll() is not None:
                        raise RuntimeError(f"the ECU exited with {proc.returncode} first")
                raise RuntimeError(f"no ECU frame within {timeout_s} s")
            finally:
                proc.terminate()
                proc.wait(timeout=10)
        finally:
            tap.shutdown()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    compile_sources()  # spawned interpreters start as an installed copy would
    times = []
    for _ in range(max(1, args.repeat)):
        with tempfile.TemporaryDirectory() as tmp:
            times.append(first_frame_s(Path(tmp)))
    print(f"ECU spawn -> first frame: min {min(times):.3f} s, median "
          f"{statistics.median(times):.3f} s over {len(times)} (load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
