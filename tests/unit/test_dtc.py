"""The DTC state machine (ISO 14229-1 status bits, debounce, snapshot, occurrences) on
hand-computed sequences, the monitor's rules, and the state files (atomic, corruption)."""

from __future__ import annotations

import json
import os

import pytest

from lcacc_ecu.diag.dtc import CLEARED, DtcDef, DtcMemory
from lcacc_ecu.diag.monitor import (
    DEADLINE_DTC,
    DtcMonitor,
    dtc_table,
    dtc_text,
    ecu_dtc_table,
    input_dtc,
    spoof_dtc,
)
from lcacc_ecu.diag.store import DTC_FILE, StateStore

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)

N = 0xD10087


def memory() -> DtcMemory:
    mem = DtcMemory((DtcDef(N, "OBJ_LO timeout", 3, 3),))
    mem.start_operation_cycle()
    return mem


def run(mem: DtcMemory, results: str, snap=None) -> list[int]:
    """Report 'F'/'P' per character; the status after each report."""
    out = []
    for r in results:
        mem.report(N, r == "F", snap)
        out.append(mem.status(N))
    return out


def test_a_fresh_memory_is_not_completed_and_nothing_else() -> None:
    mem = memory()
    assert mem.status(N) == int(CLEARED) == 0x50
    assert mem.matching(0x2F) == [] and mem.matching(0xFF) == [(N, 0x50)]


def test_debounce_fail_then_pass_with_status_bits_by_hand() -> None:
    mem = memory()
    calls = []

    def snap():
        calls.append(1)
        return {"speed": 25.0, "mode": 2, "ecu_time": 8.35, "input_valid": 0xFFE}

    # fdc 1, 2: not yet; 3: testFailed|TFTOC|pending|confirmed|TFSLC, not-completed bits gone
    assert run(mem, "FFF", snap) == [0x50, 0x50, 0x2F]
    assert mem.states[N].occurrences == 1 and len(calls) == 1
    assert mem.states[N].snapshot == {"speed": 25.0, "mode": 2, "ecu_time": 8.35,
                                      "input_valid": 0xFFE}
    # staying failed: no new occurrence, no new snapshot
    assert run(mem, "F", snap) == [0x2F] and mem.states[N].occurrences == 1 and len(calls) == 1
    # fdc 3 -> jump down to 0 -> -1, -2 (still failed), -3: testFailed cleared, the rest stays
    assert run(mem, "PPP") == [0x2F, 0x2F, 0x2E]
    assert run(mem, "FFPF") == [0x2E, 0x2E, 0x2E, 0x2E]  # 1, 2, -1, 1: no new failure


def test_alternating_results_never_debounce_to_failed() -> None:
    mem = memory()
    assert run(mem, "FPFPFPFFPP") == [0x50] * 10  # fdc 1,-1,1,-1,1,-1,1,2,-1,-2


def test_operation_cycles_age_the_pending_bit_and_count_occurrences() -> None:
    mem = memory()
    run(mem, "FFFPPP", lambda: {"t": 1})
    assert mem.status(N) == 0x2E  # pending, confirmed, TFTOC, TFSLC
    mem.start_operation_cycle()  # failed in the last cycle: pending stays; TNCTOC set
    assert mem.status(N) == 0x6C
    assert run(mem, "PPP") == [0x6C, 0x6C, 0x2C]  # passed this cycle: TNCTOC cleared
    mem.start_operation_cycle()  # a whole cycle tested without failure: pending cleared
    assert mem.status(N) == 0x68
    assert run(mem, "FFF", lambda: {"t": 2}) == [0x68, 0x68, 0x2F]
    assert mem.states[N].occurrences == 2
    assert mem.states[N].snapshot == {"t": 1}  # the snapshot of the FIRST failure stays
    mem.clear()
    assert mem.status(N) == 0x50 and mem.states[N].occurrences == 0
    assert mem.states[N].snapshot is None


def test_a_restart_does_not_lose_debounce_progress_into_a_failure() -> None:
    mem = memory()
    run(mem, "FF")
    mem.start_operation_cycle()  # the debounce counter is RAM: starts at 0 again
    assert run(mem, "FF") == [0x50, 0x50]
    assert run(mem, "F") == [0x2F]


def test_persistent_part_round_trips_and_unknown_dtcs_are_dropped() -> None:
    mem = memory()
    run(mem, "FFF", lambda: {"speed": 1.0})
    data = json.loads(json.dumps(mem.to_dict()))
    data["dtcs"]["ABCDEF"] = {"status": 9, "occurrences": 1, "snapshot": None}
    back = DtcMemory.from_dict(mem.defs, data)
    assert back.status(N) == 0x2F and back.states[N].occurrences == 1
    assert back.states[N].snapshot == {"speed": 1.0} and back.states[N].fdc == 0
    assert 0xABCDEF not in back.states
    with pytest.raises(ValueError, match="version"):
        DtcMemory.from_dict(mem.defs, {"version": 99})
    with pytest.raises(ValueError, match="out of range"):
        DtcMemory.from_dict(mem.defs, {"version": 1, "dtcs": {"D10087": {"status": 0x80}}})


def test_dtc_numbers_and_the_ecu_table() -> None:
    assert dtc_text(0xD10087) == "U1100-87" and dtc_text(0xD20047) == "U1200-47"
    assert dtc_text(0x012345) == "P0123-45"
    table = ecu_dtc_table()
    numbers = [d.number for d in table]
    assert len(numbers) == len(set(numbers))
    # 12 inputs x 5 kinds, 4 tracks with plausibility, deadline, solver, 5 own IDs (ECU_CMD,
    # ECU_STATUS, ECU_WEIGHTS, ECU_DIAG, ECU_AEB)
    assert len(table) == 12 * 5 + 4 + 2 + 5
    assert {d.name for d in table} >= {"OBJ_LO timeout", "OBJ_LO plausibility", "HIL_SYNC crc",
                                       "deadline misses", "solver fallback",
                                       "ECU_CMD spoofed (foreign sender)"}


def _monitor() -> tuple[DtcMemory, DtcMonitor]:
    defs = dtc_table(("A", "B"), ("CMD",), ("A",))
    mem = DtcMemory(defs)
    mem.start_operation_cycle()
    return mem, DtcMonitor(mem, ("A", "B"), ("CMD",), {"A": "role-a"})


def _counts(**kinds: int) -> dict[str, dict[str, int]]:
    base = dict.fromkeys(("crc", "counter", "dlc", "range", "timeout", "unknown"), 0)
    return {"A": {**base, **kinds}, "B": dict(base)}


def _cycle(mon: DtcMonitor, counts, good=(), implausible=False, fresh=False, skipped=0,
           spoofed=()) -> None:
    mon.cycle(counts, set(good), {"role-a": implausible}, {"role-a": fresh}, skipped, False,
              True, set(spoofed), lambda: {"t": 0})


def test_monitor_timeout_fails_until_a_good_frame_passes_it() -> None:
    mem, mon = _monitor()
    t = input_dtc(0, "timeout")
    _cycle(mon, _counts(timeout=1))  # the supervisor timed A out: 1st failing cycle
    _cycle(mon, _counts(timeout=1))
    assert mem.status(t) == 0x50
    _cycle(mon, _counts(timeout=1))  # 3rd cycle in timeout: debounced failure
    assert mem.status(t) == 0x2F
    assert mem.status(input_dtc(1, "timeout")) == 0x50  # B never ran its test
    for _ in range(3):
        _cycle(mon, _counts(timeout=1), good={"A"})
    assert mem.status(t) == 0x2E


def test_monitor_frame_faults_deadline_and_spoofing() -> None:
    mem, mon = _monitor()
    for n in range(1, 4):  # a CRC error in three cycles in a row
        _cycle(mon, _counts(crc=n), good={"A"})
    assert mem.status(input_dtc(0, "crc")) == 0x2F
    assert mem.status(input_dtc(0, "counter")) == 0x00  # 3 passing cycles: tested, passed
    for skipped in (1, 1, 0):
        _cycle(mon, _counts(crc=3), skipped=skipped)
    assert mem.status(DEADLINE_DTC) == 0x00  # at most 2 misses in the window: passes
    _cycle(mon, _counts(crc=3), skipped=1)
    assert mem.status(DEADLINE_DTC) & 0x01  # 3 within 20 cycles: fails at once
    _cycle(mon, _counts(crc=3), spoofed={"CMD"})
    assert mem.status(spoof_dtc(0)) == 0x2F
    _cycle(mon, _counts(crc=3), implausible=True)
    assert mem.status(input_dtc(0, "plausibility")) == 0x2F


def test_store_writes_atomically_and_a_crash_mid_write_keeps_the_old_file(tmp_path,
                                                                           monkeypatch) -> None:
    logs: list[str] = []
    store = StateStore(tmp_path / "state", logs.append)
    mem = memory()
    run(mem, "FFF", lambda: {"speed": 3.0})
    store.save_memory(mem.to_dict())
    before = (tmp_path / "state" / DTC_FILE).read_bytes()
    mem.clear()

    def crash(src, dst):  # the process dies between writing the temp file and the rename
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        store.save_memory(mem.to_dict())
    monkeypatch.undo()
    assert (tmp_path / "state" / DTC_FILE).read_bytes() == before
    assert [p.name for p in (tmp_path / "state").iterdir()] == [DTC_FILE]  # temp removed
    back = store.load_memory(mem.defs)
    assert back.status(N) == 0x2F and back.states[N].snapshot == {"speed": 3.0}


def test_store_moves_a_corrupt_file_aside_and_starts_empty(tmp_path) -> None:
    logs: list[str] = []
    (tmp_path / DTC_FILE).write_text('{"version": 1, "dtcs": {"D10087": ')
    mem = StateStore(tmp_path, logs.append).load_memory(memory().defs)
    assert mem.status(N) == 0x50
    assert (tmp_path / (DTC_FILE + ".corrupt")).exists() and "unreadable" in logs[0]
