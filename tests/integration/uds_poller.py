"""A UDS tester process for the tests: polls the ECU at a rate until SIGTERM, then writes
what it saw as JSON. Own process, so the test's embedded bus server does not share its GIL.

    python uds_poller.py URL RATE_HZ OUT.json
"""

from __future__ import annotations

import json
import signal
import sys
import time

from udsoncan.exceptions import NegativeResponseException

from hil.third_node.diag_client import read_dids, uds_client
from lcacc_ecu.can.bus import BusOptions, open_bus
from lcacc_ecu.diag import dids
from lcacc_ecu.diag.addressing import RESPONSE


def main(url: str, rate_hz: float, out: str) -> None:
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    answers: list[str] = []
    refused: list[int] = []
    errors = 0
    bus = open_bus(BusOptions("remote", url), ids=[RESPONSE])
    print("ready", flush=True)
    try:
        with uds_client(bus, 1.0) as client:
            next_t = time.monotonic()
            while not stop:
                try:
                    mode = read_dids(client, [dids.MODE, dids.A_DES])["mode"]
                    answers.append(mode)
                    if mode == "ACC" and not refused:  # the engaged ECU must refuse a reset
                        try:
                            client.ecu_reset(1)
                            refused.append(0)
                        except NegativeResponseException as exc:
                            refused.append(exc.response.code)
                except Exception:
                    errors += 1
                next_t += 1.0 / rate_hz
                time.sleep(max(0.0, next_t - time.monotonic()))
    finally:
        bus.shutdown()
        with open(out, "w") as fh:
            json.dump({"answers": answers, "refused": refused, "errors": errors}, fh)


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), sys.argv[3])
