"""Regenerate the golden lock-step traces that tests/integration/test_golden_traces.py pins.

Run it only for a deliberate behaviour change (a controller or plant change), and say in the
commit why the traces moved:  python tools/update_golden.py [NAME ...]
"""

from __future__ import annotations

import gzip
import subprocess
import sys
import tempfile
from pathlib import Path

GOLDEN = Path(__file__).resolve().parent.parent / "tests" / "data" / "golden"
SCENARIOS = ("s1", "s2", "fault_tour")  # fault_tour: pins the in-process run too


def record(name: str, out: Path) -> bytes:
    """Run ``name`` in lock-step on the embedded bus; return its trace.csv bytes."""
    subprocess.run([sys.executable, "-m", "hil", "run", name, "--quiet", "--out", str(out)],
                   check=False, capture_output=True, text=True, timeout=600)
    return (out / "trace.csv").read_bytes()


def main(names: list[str]) -> None:
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for name in names or SCENARIOS:
        with tempfile.TemporaryDirectory() as tmp:
            data = record(name, Path(tmp))
        (GOLDEN / f"{name}.trace.csv.gz").write_bytes(gzip.compress(data, mtime=0))
        rows = data.count(b"\n") - 1
        print(f"{name}: {len(data)} bytes, {rows} rows")


if __name__ == "__main__":
    main(sys.argv[1:])
