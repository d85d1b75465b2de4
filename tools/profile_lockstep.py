"""Profile one lock-step run: embedded bus + ECU process + the plant in-process under cProfile.

Where does a lock-step step go? The plant (the time master) runs here under ``cProfile``; the
ECU runs as its own process exactly as ``lcacc run`` starts it (optionally under cProfile too,
``--ecu-profile``). Prints the plant's loop wall time per step, the median time it waited for
the ECU's answer, and the top functions of each profile.

    .venv/bin/python tools/profile_lockstep.py s1 --top 25
    .venv/bin/python tools/profile_lockstep.py s1 --no-profile      # loop time without cProfile
    .venv/bin/python tools/profile_lockstep.py s1 --ecu-profile /tmp/ecu.prof
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import statistics
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.bus.server import EmbeddedBus
from hil.rig.plant_node import PlantNode
from hil.rig.processes import child_env
from hil.rig.run_params import run_params
from hil.scenario.schema import load_scenario
from lcacc_ecu.can.bus import BusOptions, open_bus
from lcacc_ecu.can.contract import PLANT_CONSUMED


def _ecu_argv(url: str, stats: Path, profile_out: Path | None) -> list[str]:
    """The ECU node as ``lcacc run`` starts it, optionally wrapped in cProfile."""
    prefix = [sys.executable]
    if profile_out is not None:
        prefix += ["-m", "cProfile", "-o", str(profile_out)]
    return [*prefix, "-m", "lcacc_ecu", "ecu", "--interface", "remote", "--channel", url,
            "--clock", "lockstep", "--stats-out", str(stats)]


def _then_enable(wait: Callable[..., None], profiler: cProfile.Profile) -> Callable[..., None]:
    """``wait`` (the plant's wait for the ECU), then ``profiler`` on: the profile starts with
    the loop's first step, whichever frame the plant waits for."""
    def waited(*args: Any, **kwargs: Any) -> None:
        wait(*args, **kwargs)
        profiler.enable()
    return waited


def _top(stats: pstats.Stats, sort: str, n: int) -> str:
    buf = io.StringIO()
    stats.stream = buf  # type: ignore[attr-defined]
    stats.sort_stats(sort).print_stats(n)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="s1", help="built-in name or TOML path")
    ap.add_argument("--top", type=int, default=25, help="functions shown per profile")
    ap.add_argument("--sort", default="tottime", help="pstats sort key (tottime, cumulative)")
    ap.add_argument("--no-profile", action="store_true", help="plant without cProfile")
    ap.add_argument("--ecu-profile", type=Path, default=None,
                    help="also run the ECU under cProfile, writing its stats here")
    ap.add_argument("--trace", type=Path, default=None, help="write the plant's trace CSV")
    args = ap.parse_args(argv)

    scenario = load_scenario(args.scenario)
    work = Path(tempfile.mkdtemp(prefix="lcacc-profile-"))
    with EmbeddedBus() as embedded:
        ecu_log = (work / "ecu.log").open("wb")
        ecu = subprocess.Popen(
            _ecu_argv(embedded.url, work / "ecu_stats.json", args.ecu_profile),
            stdin=subprocess.DEVNULL, stdout=ecu_log, stderr=subprocess.STDOUT,
            env=child_env(),
        )
        bus = open_bus(BusOptions("remote", embedded.url, None), consumed=PLANT_CONSUMED)
        try:
            node = PlantNode(bus, scenario, run_params(None).modes.lane_done_offset_m,
                             clock="lockstep", trace_path=args.trace)
            profiler = None if args.no_profile else cProfile.Profile()
            if profiler is not None:  # from the loop's first step: start-up is not measured
                node._wait_for_ecu = _then_enable(node._wait_for_ecu, profiler)  # type: ignore[method-assign]
            node.run(threading.Event())
            if profiler is not None:
                profiler.disable()
            loop_s = node.stats.loop_s  # the stepping loop alone, as summary.json has it
            node.close(None)
        finally:
            bus.shutdown()
            ecu.terminate()  # SIGTERM: the ECU writes its stats (and profile) and exits
            try:
                ecu.wait(10)
            except subprocess.TimeoutExpired:
                ecu.kill()
                ecu.wait()
            ecu_log.close()

    steps = max(node.stats.steps, 1)
    wait = node.stats.wait_us
    print(f"{scenario.name}: {node.stats.steps} steps, loop {loop_s:.3f} s = "
          f"{1e3 * loop_s / steps:.3f} ms/step "
          f"({scenario.duration_s / loop_s:.1f}x real time, loop only), "
          f"ecu answer median {statistics.median(wait) if wait else float('nan'):.0f} us, "
          f"ecu timeouts {node.stats.ecu_timeouts}, "
          f"cProfile {'off' if profiler is None else 'on (inflates pure-Python time)'}")
    if profiler is not None:
        print("\n== plant (in-process) ==")
        print(_top(pstats.Stats(profiler), args.sort, args.top))
    if args.ecu_profile is not None and args.ecu_profile.exists():
        print("== ecu (process) ==")
        print(_top(pstats.Stats(str(args.ecu_profile)), args.sort, args.top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
