#!/usr/bin/env python3
"""What the first time of each event costs inside the control loop (issue 26 item 2).

A real-time ECU builds everything it can need before its loop (``Controller.
prepare_for_real_time``, as ``EcuNode`` does on a real-time clock); nothing may then be built,
compiled or imported on first use. This drives ``Controller.step`` through the benchmark's
closed-loop world (``lcacc_ecu.bench``) and injects, each once and then again:

- a time-gap change by the driver (1.5 -> 2.0 s, and later 2.0 -> 1.2 s);
- a lane change (the world's periodic one: LCACC's first cycles, then its second change);
- a takeover: the own leader brakes at 9 m/s^2 for 1.5 s (beyond ISO 15622's authority).

For each event it reports the slowest of its first 3 cycles against the median cycle of the
steady seconds before it (microseconds, this machine); the second occurrence shows what is
first-use and what is the event's own work.

    python tools/bench_first_use.py [--solver daqp|osqp] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import replace

from lcacc_ecu.bench import World, controller_inputs
from lcacc_ecu.core.controller import Controller
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import Mode

STEPS = 1400  # 70 s: two lane changes (at ~15 s and ~35 s), room for the rest
GAP_CHANGES = {int(5.0 / 0.05): 2.0, int(45.0 / 0.05): 1.2}  # step -> new time gap
HARD_BRAKES = (int(25.0 / 0.05), int(55.0 / 0.05))  # steps the own leader starts braking
BRAKE_STEPS, BRAKE_MPS2 = 30, -9.0
WINDOW = 3  # cycles of an event that are judged
BEFORE = 40  # cycles before it that make the steady median


def run(solver: str) -> dict:
    params = Params()
    params = params.replace(solver=replace(params.solver, backend=solver))
    ctrl = Controller(params, timer=time.perf_counter_ns)
    built = ctrl.prepare_for_real_time()  # what a real-time node does before its loop
    world = World(params, seed=0)
    gap = 1.5
    braking_until, braking = -1, None
    times: list[float] = []
    events: list[tuple[str, int]] = []
    prev_mode, prev_takeover = Mode.OFF, False
    for k in range(STEPS):
        if k in GAP_CHANGES:
            gap = GAP_CHANGES[k]
            events.append((f"time gap -> {gap:g} s", k))
        if k in HARD_BRAKES:
            braking_until, braking = k + BRAKE_STEPS, world.own_lead
            braking.script = lambda t: None  # type: ignore[method-assign]
        if braking is not None:
            braking.a = BRAKE_MPS2
            if k >= braking_until:
                del braking.script  # back to its scripted profile
                braking = None
        view = world.view()
        inputs = controller_inputs(world, view, params)
        inputs = replace(inputs, driver=replace(inputs.driver, time_gap_s=gap))
        t0 = time.perf_counter_ns()
        out = ctrl.step(inputs)
        times.append((time.perf_counter_ns() - t0) / 1e3)
        if out.mode == Mode.LCACC and prev_mode != Mode.LCACC:
            events.append(("lane change", k))
        if out.takeover and not prev_takeover:
            events.append(("takeover", k))
        prev_mode, prev_takeover = out.mode, out.takeover
        world.advance(out.a_des_mps2)
    rows = []
    seen: dict[str, int] = {}
    for name, k in sorted(events, key=lambda e: e[1]):
        kind = name.split(" ->")[0]
        seen[kind] = seen.get(kind, 0) + 1
        if seen[kind] > 2:  # the first and the second time of each are enough
            continue
        steady = statistics.median(times[max(0, k - BEFORE):k]) if k else None
        worst = max(times[k:k + WINDOW])
        rows.append({"event": name, "occurrence": seen[kind], "t_s": round(k * 0.05, 2),
                     "worst_us": round(worst, 1),
                     "steady_median_us": None if steady is None else round(steady, 1),
                     "extra_us": None if steady is None else round(worst - steady, 1)})
    return {"solver": solver, "pairs_built_before_the_loop": built,
            "pairs_after": len(ctrl._mpcs),
            "first_cycle_us": round(times[0], 1),
            "median_us": round(statistics.median(times), 1),
            "max_us": round(max(times), 1), "events": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solver", choices=("daqp", "osqp"), default="daqp")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    result = run(args.solver)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{args.solver}: {result['pairs_built_before_the_loop']} MPC pairs built before the "
          f"loop, {result['pairs_after']} after it; first cycle {result['first_cycle_us']} us, "
          f"median {result['median_us']} us, max {result['max_us']} us")
    print(f"{'event':<20} {'#':>2} {'t (s)':>6} {'worst of 3 (us)':>16} {'steady (us)':>12} "
          f"{'extra (us)':>11}")
    for r in result["events"]:
        print(f"{r['event']:<20} {r['occurrence']:>2} {r['t_s']:>6} {r['worst_us']:>16} "
              f"{r['steady_median_us'] or '-':>12} {r['extra_us'] or '-':>11}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
