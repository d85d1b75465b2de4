#!/usr/bin/env python3
"""Instructions executed per controller step and per warm in-process run: an A/B figure that
does not move with the machine's load.

    python tools/bench_instructions.py                         # controller and s1, this tree
    python tools/bench_instructions.py --tree ../before        # the same in another checkout
    python tools/bench_instructions.py --case controller --case s2 --json

On a shared machine the same commit's timings swing 1.5-2x from one run to the next, so an A/B
of a 5 % change needs many alternating runs and still guesses. The instructions a deterministic
computation executes do not swing: counted by valgrind's callgrind (Ir) with address-space
randomisation off (``setarch -R``), one OpenBLAS thread and a fixed hash seed, two runs of the
same code agree to ~1e-5. Two measurements of different length are subtracted, so the
interpreter's start-up and imports drop out:

- ``controller``: ``Controller.step`` in ``lcacc bench``'s closed loop (DAQP), per step: the
  loop of ``--steps`` steps minus the loop of 100;
- a scenario name (``s1``): one warm ``run_inproc`` without report.html (what a sweep worker
  runs): two runs in one process minus one.

Instructions are not time: a cache miss or a division costs more than an addition. For the
interpreter-bound loops here they track the time closely, and they say which way a change goes
when the clock cannot. ``--tree DIR`` measures another checkout too (a git worktree of the
commit before): the figures and their ratio to the first tree. valgrind runs the code ~50x
slower: ~1 min for the controller, ~2.5 min for s1, a tree, on 2 cores. Needs valgrind
and setarch (Debian: ``apt-get install valgrind util-linux``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHORT_STEPS = 100  # the controller loop subtracted from the long one

_CONTROLLER = "from lcacc_ecu.bench import run_bench\nrun_bench('daqp', {steps})\n"
_SCENARIO = """\
import tempfile
from pathlib import Path
from hil.rig.inproc import run_inproc
from hil.rig.launcher import RunConfig
from hil.scenario.schema import load_scenario
with tempfile.TemporaryDirectory() as tmp:
    for _ in range({runs}):
        run_inproc(RunConfig(load_scenario({name!r}), {name!r}, out_dir=Path(tmp) / "out",
                             progress=False, report=False))
"""
_COLLECTED = re.compile(r"Collected : (\d+)")


@dataclass(frozen=True)
class Count:
    """Instructions per unit (a step or a run) of one case in one tree."""

    case: str
    tree: str
    unit: str
    instructions: float


def collected(stderr: str) -> int:
    """The Ir total callgrind prints at exit; ValueError when it printed none."""
    found = _COLLECTED.findall(stderr)
    if not found:
        tail = "\n".join(stderr.strip().splitlines()[-5:])
        raise ValueError(f"callgrind reported no instruction count; its last lines:\n{tail}")
    return int(found[-1])


def per_unit(short: int, long: int, units: int) -> float:
    """Instructions per unit from a short and a long measurement ``units`` apart."""
    if units <= 0:
        raise ValueError("the long measurement must run more units than the short one")
    return (long - short) / units


def programs(case: str, steps: int) -> tuple[str, str, int, str]:
    """The short and long programs of ``case``, the units between them and the unit's name."""
    if case == "controller":
        return (_CONTROLLER.format(steps=SHORT_STEPS), _CONTROLLER.format(steps=steps),
                steps - SHORT_STEPS, "step")
    return _SCENARIO.format(runs=1, name=case), _SCENARIO.format(runs=2, name=case), 1, "run"


def count(tree: Path, program: str) -> int:
    """Instructions ``program`` executes under the interpreter with ``tree`` on its path."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1",
           "PYTHONHASHSEED": "0"}
    argv = ["setarch", platform.machine(), "-R", "valgrind", "--tool=callgrind",
            "--callgrind-out-file=/dev/null", sys.executable, "-c", program]
    done = subprocess.run(argv, env=env, cwd=tree, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"the measured program failed in {tree} (exit {done.returncode}):\n"
                           + "\n".join(done.stderr.strip().splitlines()[-8:]))
    return collected(done.stderr)


def measure(cases: Sequence[str], trees: Sequence[Path], steps: int, jobs: int) -> list[Count]:
    """Every case in every tree, the measurements ``jobs`` at a time."""
    plan = [(case, tree, *programs(case, steps)) for case in cases for tree in trees]
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [(pool.submit(count, tree, short), pool.submit(count, tree, long))
                   for _case, tree, short, long, _units, _unit in plan]
        return [Count(case, str(tree), unit, per_unit(s.result(), lg.result(), units))
                for (case, tree, _s, _l, units, unit), (s, lg) in zip(plan, futures, strict=True)]


def format_counts(counts: Sequence[Count]) -> str:
    """One line per case and tree, with the ratio to the case's first tree."""
    lines: list[str] = []
    first: dict[str, float] = {}
    trees = Counter(c.case for c in counts)
    for c in counts:
        base = first.setdefault(c.case, c.instructions)
        ratio = f"  x{c.instructions / base:.3f}" if trees[c.case] > 1 else ""
        lines.append(f"{c.case:<12} {c.instructions:>16,.0f} instructions per {c.unit}"
                     f"{ratio}  ({c.tree})")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--case", action="append", dest="cases", metavar="CASE",
                        help="'controller' or a built-in scenario name (default: controller, s1)")
    parser.add_argument("--tree", action="append", default=[], type=Path, metavar="DIR",
                        help="another checkout to measure beside this one (repeatable)")
    parser.add_argument("--steps", type=int, default=600,
                        help=f"controller steps of the long loop (> {SHORT_STEPS})")
    parser.add_argument("--jobs", type=int, default=2, help="measurements at a time")
    parser.add_argument("--json", action="store_true", help="print the counts as JSON")
    args = parser.parse_args(argv)
    if args.steps <= SHORT_STEPS:
        parser.error(f"--steps must be more than {SHORT_STEPS}, the loop subtracted from it")
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    missing = [tool for tool in ("valgrind", "setarch") if shutil.which(tool) is None]
    if missing:
        parser.error(f"{' and '.join(missing)} not found: install valgrind and util-linux "
                     "(Debian: apt-get install valgrind util-linux)")
    trees = [ROOT, *(t.resolve() for t in args.tree)]
    for tree in trees:
        if not (tree / "lcacc_ecu").is_dir():
            parser.error(f"--tree {tree}: not a checkout of this project (no lcacc_ecu/)")
    cases = args.cases or ["controller", "s1"]
    sys.path.insert(0, str(ROOT))
    from hil.scenario.schema import builtin_names

    unknown = [c for c in cases if c != "controller" and c not in builtin_names()]
    if unknown:
        parser.error(f"unknown case {', '.join(unknown)}: 'controller' or one of "
                     f"{', '.join(builtin_names())}")
    try:
        counts = measure(cases, trees, args.steps, args.jobs)
    except (RuntimeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps([c.__dict__ for c in counts], indent=2))
    else:
        print(format_counts(counts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
