#!/usr/bin/env python3
"""How late does a UDS request flood make the ECU's inputs? The figure docs/diagnostics.md gives.

Builds the ECU node with its diagnostic tap on a virtual bus, queues ``--requests``
TesterPresent requests ahead of one input frame and measures how long the node's ``recv`` (where
the clock waits) takes to hand that input frame over: without a frame budget (every request
served) and with the shipped one (``lcacc_ecu.diag.service.FrameBudget``).

    python tools/uds_flood_bench.py [--requests 1000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from lcacc_ecu.core.params import Params
from lcacc_ecu.diag.addressing import PHYSICAL_REQUEST
from lcacc_ecu.diag.ecu import setup
from lcacc_ecu.diag.service import FrameBudget
from lcacc_ecu.node import EcuNode


class _NoTicks:
    def ticks(self, bus, stop):  # the bench calls recv itself
        return iter(())


def measure(requests: int, budget: FrameBudget, channel: str) -> tuple[float, int, int]:
    """(ms until the input frame behind the flood reached the clock, served, dropped)."""
    params, link, tap, _ = setup(Params(), None, "WLCACC00000000001", "SN", lambda *_: None)
    node = EcuNode(can.Bus(interface="virtual", channel=channel), params, _NoTicks(),
                   diag=link, wrap_bus=tap)
    node.bus.budget = budget
    tester = can.Bus(interface="virtual", channel=channel)
    try:
        present = can.Message(arbitration_id=PHYSICAL_REQUEST, data=b"\x02\x3e\x00" + bytes(5),
                              is_extended_id=False)
        for _ in range(requests):
            tester.send(present)
        tester.send(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False))
        started, got = time.perf_counter(), None
        while got is None:
            got = node.bus.recv(timeout=0.05)
        return ((time.perf_counter() - started) * 1e3, link.counters["requests"],
                link.counters.get("uds_dropped", 0))
    finally:
        tester.shutdown()
        node.bus.shutdown()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--requests", type=int, default=1000)
    n = ap.parse_args().requests
    for label, budget in (("every request served", FrameBudget(rate=1e12, burst=10**9)),
                          ("shipped budget (200/s, burst 50)", FrameBudget())):
        ms, served, dropped = measure(n, budget, f"uds-flood-{label}")
        print(f"{label}: the input frame behind {n} requests reached the clock after "
              f"{ms:.1f} ms (served {served}, dropped {dropped})")


if __name__ == "__main__":
    main()
