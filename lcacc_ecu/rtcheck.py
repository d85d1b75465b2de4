"""`lcacc rt-check`: the machine's own timing floor, like cyclictest, for the nodes' clock.

The nodes' real-time clock (:class:`lcacc_ecu.clock.RealTimeClock`, absolute deadlines, waiting
in the bus's ``recv``) runs on a bus that never delivers a frame, once with normal scheduling
and once with the ``--rt`` settings (:mod:`lcacc_ecu.rt`), and the wake-up lateness of each is
summarised. The loop does no work and sleeps to every deadline, so even under SCHED_FIFO it
takes next to no CPU. The verdict holds the ``--rt`` targets of a 20 Hz HIL cycle: lateness
p99 <= 1 ms and max <= 5 ms.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from lcacc_ecu import rt
from lcacc_ecu.clock import RealTimeClock
from lcacc_ecu.stats import histogram_ms, percentiles

P99_LIMIT_MS, MAX_LIMIT_MS = 1.0, 5.0  # fit for a 20 Hz (50 ms) HIL cycle


class _SilentBus:
    """A bus on which nothing arrives: ``recv`` sleeps out its timeout (as a quiet CAN bus)."""

    def recv(self, timeout: float | None = None) -> None:
        time.sleep(timeout or 0.0)


def measure(period_s: float, duration_s: float,
            on_slack: Any = None) -> dict[str, Any]:
    """Lateness of ``duration_s`` of the absolute-deadline loop at ``period_s``."""
    clock = RealTimeClock(period_s, on_slack=on_slack)
    cycles = max(1, round(duration_s / period_s))
    lateness_us: list[float] = []
    misses = 0
    for tick in clock.ticks(_SilentBus(), threading.Event()):  # type: ignore[arg-type]
        lateness_us.append(tick.lateness_s * 1e6)
        misses += tick.skipped
        if len(lateness_us) >= cycles:
            break
    p = percentiles(lateness_us)
    return {"cycles": len(lateness_us), "deadline_misses": misses,
            "lateness_ms": {"p50": round(p["median"] / 1e3, 3),  # type: ignore[operator]
                            "p99": round(p["p99"] / 1e3, 3),  # type: ignore[operator]
                            "max": round(p["max"] / 1e3, 3)},  # type: ignore[operator]
            "lateness_hist_ms": histogram_ms(lateness_us)}


def _fits(run: dict[str, Any]) -> bool:
    lat = run["lateness_ms"]
    return lat["p99"] <= P99_LIMIT_MS and lat["max"] <= MAX_LIMIT_MS


def _numbers(run: dict[str, Any]) -> str:
    lat = run["lateness_ms"]
    return f"p99 {lat['p99']:.2f} ms, max {lat['max']:.2f} ms"


def verdict(normal: dict[str, Any], with_rt: dict[str, Any]) -> tuple[bool, str]:
    """(fit, one line): fit for 20 Hz HIL when a mode the machine permits meets both limits."""
    limits = f"limits {P99_LIMIT_MS:g} / {MAX_LIMIT_MS:g} ms of the 50 ms cycle"
    refused = with_rt["rt"]["fallback_reason"]
    if refused and with_rt["rt"]["policy"] != "SCHED_FIFO":
        if _fits(normal):
            return True, (f"fit for 20 Hz HIL without --rt ({_numbers(normal)}, {limits}), but "
                          f"--rt is not permitted here ({refused}): a loaded machine may not be")
        return False, (f"NOT fit for 20 Hz HIL: {_numbers(normal)} ({limits}) and --rt is not "
                       f"permitted here ({refused}); {rt.FIX_HINT}")
    if _fits(with_rt):
        tail = "" if _fits(normal) else f"; without --rt {_numbers(normal)}: not fit"
        return True, f"fit for 20 Hz HIL with --rt: {_numbers(with_rt)} ({limits}){tail}"
    return False, (f"NOT fit for 20 Hz HIL: even with --rt {_numbers(with_rt)} ({limits}); "
                   "look for CPU-hungry real-time processes, power saving or a virtual "
                   "machine's steal time")


def rt_check(duration_s: float, period_s: float, priority: int = rt.DEFAULT_PRIORITY,
             log: Any = None) -> dict[str, Any]:
    """Both halves (normal first, then ``--rt``, then back to normal) and the verdict."""
    normal = measure(period_s, duration_s)
    normal["rt"] = rt.RtState().as_dict()
    state = rt.apply(rt.RtRequest(rt=True, priority=priority), log or (lambda _t: None),
                     "rt-check")
    try:
        state.gc.start()
        with_rt = measure(period_s, duration_s, on_slack=state.gc.slack)
        with_rt["rt"] = state.as_dict()
    finally:
        rt.revert(state)
    fit, text = verdict(normal, with_rt)
    return {"period_ms": round(period_s * 1e3, 3), "duration_s": duration_s,
            "limits_ms": {"p99": P99_LIMIT_MS, "max": MAX_LIMIT_MS},
            "normal": normal, "rt": with_rt, "fit": fit, "verdict": text}


def text_report(result: dict[str, Any]) -> str:
    """The human form: one line per mode, then the verdict."""
    lines = [f"absolute-deadline loop, {result['period_ms']:g} ms period, "
             f"{result['duration_s']:g} s per mode (lateness)"]
    for name in ("normal", "rt"):
        r = result[name]
        lat, state = r["lateness_ms"], r["rt"]
        policy = f"{state['policy']} {state['priority']}".replace("SCHED_OTHER 0", "SCHED_OTHER")
        lines.append(f"  {name:<6} {policy:<14} p50 {lat['p50']:7.3f} ms  p99 {lat['p99']:7.3f} "
                     f"ms  max {lat['max']:7.3f} ms  misses {r['deadline_misses']}")
    lines.append(result["verdict"])
    return "\n".join(lines)
