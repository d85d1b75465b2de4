"""The node's side of diagnostics: restarts from the server taken at a cycle's start, the DTC
monitor fed after a cycle, diagnostic frames served inside recv and never supervised."""

from __future__ import annotations

import can
import isotp
import pytest

from lcacc_ecu.clock import Tick
from lcacc_ecu.core.params import Params
from lcacc_ecu.diag import dids
from lcacc_ecu.diag.addressing import ISOTP_PARAMS, PHYSICAL_REQUEST, RESPONSE
from lcacc_ecu.diag.ecu import setup
from lcacc_ecu.diag.link import Restart
from lcacc_ecu.node import EcuNode, GuardedBus

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)


class _Clock:
    def ticks(self, bus, stop):  # never used: the test drives cycle() itself
        return iter(())


def _node(channel: str):
    params, link, tap, _ = setup(Params(), None, "WLCACC00000000001", "SN", print)
    bus = can.Bus(interface="virtual", channel=channel)
    return EcuNode(bus, params, _Clock(), diag=link, wrap_bus=tap), link


def test_a_requested_restart_is_taken_at_the_next_cycle_with_a_new_operation_cycle() -> None:
    node, link = _node("diag-node-restart")
    node.cycle(Tick(1, 0.05))
    obj_lo_timeout = 0xD10087
    link.memory.states[obj_lo_timeout].status = 0x2F  # failed in this operation cycle
    sentinel = node.controller
    link.request_restart(Restart(node.params))
    node.cycle(Tick(2, 0.10))
    assert node.stats.restarts == 1 and node.controller is sentinel  # reset, not replaced
    assert link.memory.status(obj_lo_timeout) == 0x6D  # TFTOC cleared, TNCTOC set, TF kept
    assert link.live.t_s == 0.10  # the live values of the last cycle
    node.bus.shutdown()


def test_an_ecu_reset_does_not_lift_the_foreign_sender_lockout() -> None:
    """Issue 25: an unauthenticated UDS ECUReset lifted the "latched until restart" lockout
    and erased it from the statistics. A CRC-valid forger of ECU_CMD latches it; the reset
    restarts the controller, and the lockout (and its record) stays until the process
    restarts."""
    from lcacc_ecu.can.codec import Encoder

    node, link = _node("diag-node-lockout")
    forger = Encoder()
    forged = [forger.encode("ECU_CMD", {"THROTTLE_ANGLE": 0.0, "BRAKE_PRESSURE": 0.0,
                                        "A_DES": 0.0, "STEP": k}) for k in range(2)]
    node.cycle(Tick(1, 0.05, [(forged[0], 0.05), (forged[1], 0.06)]))
    assert node.foreign.latched
    latched_at = node.foreign.latched_at_s
    link.request_restart(Restart(node.params))
    node.cycle(Tick(2, 0.10))
    assert node.stats.restarts == 1
    assert node.foreign.latched and node.foreign.latched_at_s == latched_at
    assert node.security_report()["foreign_sender"]["latched_at_s"] == latched_at
    node.bus.shutdown()


def test_diagnostic_frames_are_served_inside_recv_and_never_reach_supervision() -> None:
    node, link = _node("diag-node-tap")
    tester_bus = can.Bus(interface="virtual", channel="diag-node-tap")
    stack = isotp.CanStack(tester_bus, address=isotp.Address(
        isotp.AddressingMode.Normal_11bits, txid=PHYSICAL_REQUEST, rxid=RESPONSE),
        params=dict(ISOTP_PARAMS))
    try:
        stack.start()
        stack.send(b"\x22\xf1\x90")  # VIN: a multi-frame answer, flow control via the tap
        other = can.Message(arbitration_id=0x123, data=b"\x00" * 8, is_extended_id=False)
        tester_bus.send(other)
        got = []
        for _ in range(50):
            msg = node.bus.recv(timeout=0.02)
            if msg is not None:
                got.append(msg.arbitration_id)
            answer = stack.recv()
            if answer is not None:
                break
        assert bytes(answer) == b"\x62\xf1\x90" + dids.TABLE[dids.VIN].encode(
            "WLCACC00000000001")
        assert PHYSICAL_REQUEST not in got and 0x123 in got  # only the other frame passes
        assert link.counters["requests"] == 1
    finally:
        stack.stop()
        tester_bus.shutdown()
        node.bus.shutdown()
    assert isinstance(node.bus.inner, GuardedBus)


def test_malformed_iso_tp_frames_are_counted_and_their_log_is_bounded(caplog) -> None:
    """Issue 25: each malformed ISO-TP frame was a warning line in ecu.log (~33 KB/s under a
    flood, without bound). Every error stays counted; at most LOG_BURST lines a minute."""
    import logging

    from lcacc_ecu.diag.service import FRAME_BURST, ISOTP_LOGGER, LOG_BURST, RateLimit

    node, link = _node("diag-node-isotp-flood")
    tester_bus = can.Bus(interface="virtual", channel="diag-node-isotp-flood")
    try:
        with caplog.at_level(logging.WARNING, logger=ISOTP_LOGGER):
            for _ in range(300):  # consecutive frames with no first frame before them
                tester_bus.send(can.Message(arbitration_id=PHYSICAL_REQUEST,
                                            data=b"\x21" + bytes(7), is_extended_id=False))
            for _ in range(400):
                node.bus.recv(timeout=0.002)
    finally:
        tester_bus.shutdown()
        node.bus.shutdown()
    # each frame is either served (and its error counted) or dropped beyond the frame budget
    assert link.counters["isotp_errors"] + link.counters.get("uds_dropped", 0) == 300
    assert link.counters["isotp_errors"] >= FRAME_BURST
    assert len([r for r in caplog.records if "isotp" in r.name]) <= LOG_BURST  # was 300
    clock = [0.0]
    limit = RateLimit(burst=2, period_s=10.0, now=lambda: clock[0])
    record = logging.LogRecord(ISOTP_LOGGER, logging.WARNING, __file__, 1, "bad frame", (), None)
    assert [limit.filter(record) for _ in range(4)] == [True, True, False, False]
    clock[0] = 10.0  # the next window: let through, with the count of what was dropped
    assert limit.filter(record) and record.getMessage() == "bad frame (2 more dropped)"


def test_a_request_flood_is_dropped_beyond_the_frame_budget_and_the_tester_served_after() -> None:
    """Issue 25 defect 10: UDS had no rate limit; 1000 requests/s plus malformed frames
    starved the inputs into FAULT once in 7 runs. Beyond the budget a frame is dropped before
    can-isotp or the server sees it, and recv still returns by its deadline."""
    from lcacc_ecu.diag.service import FrameBudget

    clock = [0.0]
    budget = FrameBudget(rate=10.0, burst=3, now=lambda: clock[0])
    assert [budget.take() for _ in range(4)] == [True, True, True, False]
    clock[0] = 0.1  # one frame's worth of tokens
    assert [budget.take(), budget.take()] == [True, False]

    node, link = _node("diag-node-uds-flood")
    node.bus.budget = FrameBudget(rate=200.0, burst=50, now=lambda: clock[0])  # clock frozen
    tester_bus = can.Bus(interface="virtual", channel="diag-node-uds-flood")
    present = can.Message(arbitration_id=PHYSICAL_REQUEST, data=b"\x02\x3e\x00" + bytes(5),
                          is_extended_id=False)
    other = can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False)
    try:
        for _ in range(1000):
            tester_bus.send(present)
        tester_bus.send(other)
        got = None
        for _ in range(20):  # the other frame comes through the flood
            got = node.bus.recv(timeout=0.05)
            if got is not None:
                break
        assert got is not None and got.arbitration_id == 0x123
        assert link.counters["requests"] == 50 and link.counters["uds_dropped"] == 950
        answers = []
        while (m := tester_bus.recv(0)) is not None:
            answers.append(bytes(m.data[:3]))
        assert answers == [b"\x02\x7e\x00"] * 50  # TesterPresent's positive response
        clock[0] += 1.0  # the bucket refills: the tester is served again
        tester_bus.send(present)
        for _ in range(5):
            node.bus.recv(timeout=0.01)
        assert link.counters["requests"] == 51
    finally:
        tester_bus.shutdown()
        node.bus.shutdown()
