"""--rt: the policy is applied and reported truthfully, refusals fall back and say why, the gc
runs only in a cycle's slack; rt-check's verdict.

Scheduling changes happen in child processes only (a SCHED_FIFO pytest process could starve
the machine); each child applies the settings, reads the kernel back and exits.
"""

from __future__ import annotations

import ctypes
import gc
import json
import os
import resource
import subprocess
import sys
import threading

import pytest

from lcacc_ecu import rt
from lcacc_ecu.clock import RealTimeClock
from lcacc_ecu.rtcheck import verdict
from lcacc_ecu.stats import histogram_ms

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)

CAP_IPC_LOCK, CAP_SYS_NICE, PR_CAPBSET_DROP = 14, 23, 24

# the child: apply the request, then report our state beside what the kernel says
CHILD = """
import json, os, sys
from lcacc_ecu import rt
req = rt.RtRequest(**json.loads(sys.argv[1]))
state = rt.apply(req, lambda text: print("LOG", text, file=sys.stderr))
locked_kb = int(open("/proc/self/status").read().split("VmLck:")[1].split()[0])
print(json.dumps({"state": state.as_dict(), "kernel_policy": os.sched_getscheduler(0),
                  "kernel_priority": os.sched_getparam(0).sched_priority,
                  "affinity": sorted(os.sched_getaffinity(0)), "locked_kb": locked_kb}))
"""


def _child(request: dict, preexec=None) -> tuple[dict, str]:
    proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(request)],
                          capture_output=True, text=True, timeout=60, preexec_fn=preexec,
                          check=True)
    return json.loads(proc.stdout), proc.stderr


def _has_cap(cap: int) -> bool:
    with open("/proc/self/status") as fh:
        eff = int(fh.read().split("CapEff:")[1].split()[0], 16)
    return bool(eff >> cap & 1)


def _refuse_rt() -> None:
    """In the child before exec: no CAP_SYS_NICE / CAP_IPC_LOCK after exec (dropped from the
    bounding set, where the process may), RLIMIT_RTPRIO and RLIMIT_MEMLOCK 0."""
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    for cap in (CAP_SYS_NICE, CAP_IPC_LOCK):
        libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0)
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    resource.setrlimit(resource.RLIMIT_MEMLOCK, (0, 0))


def test_the_policy_is_applied_and_reported_as_the_kernel_sees_it():
    cpu = min(os.sched_getaffinity(0))
    got, log = _child({"rt": True, "priority": 10, "cpu": cpu})
    state = got["state"]
    fifo = got["kernel_policy"] == os.SCHED_FIFO
    assert state["policy"] == ("SCHED_FIFO" if fifo else "SCHED_OTHER")
    assert state["priority"] == got["kernel_priority"]
    assert state["memory_locked"] == (got["locked_kb"] > 0)
    assert state["cpu"] == cpu and got["affinity"] == [cpu]
    if _has_cap(CAP_SYS_NICE) and _has_cap(CAP_IPC_LOCK):  # permitted here: it must be applied
        assert (state["policy"], state["priority"], state["memory_locked"]) == \
            ("SCHED_FIFO", 10, True)
        assert state["fallback_reason"] is None and "LOG" not in log
    else:
        assert state["fallback_reason"] and "setcap" in log


def test_refused_by_the_kernel_the_node_runs_normally_and_says_why_once():
    got, log = _child({"rt": True, "priority": 50}, preexec=_refuse_rt)
    state = got["state"]
    assert got["kernel_policy"] == os.SCHED_OTHER and got["locked_kb"] == 0
    assert state["policy"] == "SCHED_OTHER" and state["memory_locked"] is False
    assert "SCHED_FIFO 50 refused (EPERM)" in state["fallback_reason"]
    assert "mlockall refused" in state["fallback_reason"]
    lines = [line for line in log.splitlines() if line.startswith("LOG")]
    assert len(lines) == 1 and "setcap cap_sys_nice" in lines[0] and "limits.conf" in lines[0]


def test_without_rt_nothing_changes_and_nothing_is_said(monkeypatch):
    def refuse(*_a):
        raise AssertionError("sched_setscheduler called without --rt")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    said: list[str] = []
    state = rt.apply(rt.RtRequest(), said.append)
    assert said == [] and state.as_dict() == {
        "policy": "SCHED_OTHER", "priority": 0, "memory_locked": False, "cpu": None,
        "gc": {"mode": "default"}, "fallback_reason": None}


def test_permission_error_in_process_is_a_fallback_not_a_crash(monkeypatch):
    def refuse(*_a):
        raise PermissionError(1, "Operation not permitted")

    class NoLock:
        def mlockall(self, _flags):
            ctypes.set_errno(1)
            return -1

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(rt, "_libc", NoLock)
    said: list[str] = []
    state = rt.apply(rt.RtRequest(rt=True, priority=20), said.append, "ecu")
    assert state.policy == "SCHED_OTHER" and not state.memory_locked
    assert state.fallback_reason == "SCHED_FIFO 20 refused (EPERM); mlockall refused (EPERM)"
    assert len(said) == 1 and said[0].startswith("ecu: --rt:") and rt.FIX_HINT in said[0]


@pytest.mark.parametrize("request_, field", [
    (rt.RtRequest(rt=True, priority=0), "--rt-priority 0"),
    (rt.RtRequest(cpu=4096), "--cpu 4096"),
])
def test_impossible_requests_are_named(request_, field):
    with pytest.raises(rt.RtError, match=field):
        rt.check(request_)


def test_gc_is_frozen_and_collects_only_in_enough_slack():
    collector = rt.SlackGc(min_slack_s=0.01)
    was_enabled = gc.isenabled()
    try:
        collector.start()
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        for _ in range(2000):  # reference cycles: only a collection frees them
            cycle: list = []
            cycle.append(cycle)
        del cycle
        assert gc.get_count()[0] >= 700  # past the gen-0 threshold, not collected automatically
        collector.slack(0.001)  # too little slack: no collection
        assert collector.collections == 0
        collector.slack(0.04)
        assert collector.collections == 1 and gc.get_count()[0] < 700
        collector.slack(0.04)  # counters below the thresholds: nothing to do
        assert collector.collections == 1
        assert collector.report()["mode"] == "frozen, collected in slack"
    finally:
        collector.stop()
        if was_enabled:
            gc.enable()
    assert gc.isenabled() == was_enabled and gc.get_freeze_count() == 0


def test_the_realtime_clock_offers_each_cycle_its_slack():
    now = [100.0]
    offered: list[float] = []

    class Bus:
        def recv(self, timeout=None):
            now[0] += timeout or 0.0

    clock = RealTimeClock(0.05, now=lambda: now[0], on_slack=offered.append)
    it = clock.ticks(Bus(), threading.Event())
    next(it)
    now[0] += 0.01  # the cycle's work: 10 ms
    next(it)
    assert offered == [pytest.approx(0.04)]


def test_lateness_histogram_buckets():
    got = histogram_ms([50, 100, 101, 999, 1000, 1001, 49_000, 50_001])
    assert got == {"<=0.1": 2, "<=0.2": 1, "<=0.5": 0, "<=1": 2, "<=2": 1, "<=5": 0,
                   "<=10": 0, "<=20": 0, "<=50": 1, ">50": 1}


def _run(p99: float, mx: float, policy: str = "SCHED_FIFO", why: str | None = None) -> dict:
    return {"lateness_ms": {"p50": 0.05, "p99": p99, "max": mx},
            "rt": {"policy": policy, "fallback_reason": why}}


def test_verdict_names_the_reason():
    fit, text = verdict(_run(12.9, 21.0, "SCHED_OTHER"), _run(0.1, 2.5))
    assert fit and text.startswith("fit for 20 Hz HIL with --rt") and "without --rt" in text
    fit, text = verdict(_run(0.3, 2.0, "SCHED_OTHER"), _run(0.9, 7.0))
    assert not fit and "max 7.00 ms" in text
    fit, text = verdict(_run(12.9, 21.0, "SCHED_OTHER"),
                        _run(12.0, 20.0, "SCHED_OTHER", "SCHED_FIFO 50 refused (EPERM)"))
    assert not fit and "not permitted" in text and "setcap" in text
