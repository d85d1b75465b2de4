"""The DBC itself: loads cleanly, follows the contract's conventions, bus load, README table."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import cantools
import pytest

from lcacc_ecu.can import e2e
from lcacc_ecu.can.busload import bus_load, frame_bits_worst_case, frames_per_cycle, message_loads
from lcacc_ecu.can.contract import (
    ECU_CONSUMED,
    PLANT_CONSUMED,
    DiagPage,
    FaultKind,
    InjectCommand,
    SolverStatus,
)
from lcacc_ecu.can.dbc import DBC_PATH, load_database
from lcacc_ecu.can.table import BEGIN, END, region_up_to_date, render_table, replace_region
from lcacc_ecu.core.types import Lane, Mode, TurnSignal

REPO = Path(__file__).resolve().parents[2]
NODES = {"LCACC_ECU", "RADAR_V2V", "BODY", "HIL_RIG", "HIL_TESTER"}
REQUIRED = {
    "OBJ_LO", "OBJ_LD", "OBJ_RO", "OBJ_RD", "V2V_LO", "V2V_LD", "V2V_RO", "V2V_RD",
    "HOST_STATE", "LANE_CAMERA", "DRIVER_INPUTS", "ECU_CMD", "ECU_STATUS", "ECU_WEIGHTS",
    "ECU_AEB", "ECU_DIAG",
    "HIL_SYNC", "HIL_INJECT",
}


def test_loads_strictly_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        db = cantools.database.load_file(str(DBC_PATH), strict=True)
    assert {m.name for m in db.messages} == REQUIRED
    assert {n.name for n in db.nodes} == NODES
    assert db.buses[0].baudrate == 500_000


def test_cantools_dump_reads_it() -> None:
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", str(DBC_PATH)],
                         capture_output=True, text=True, check=True)
    assert "ECU_DIAG" in out.stdout and "Cycle time:     50 ms" in out.stdout
    assert out.stderr == ""


def test_repo_symlink_is_relative_and_points_at_the_packaged_file() -> None:
    link = REPO / "dbc" / "lcacc.dbc"
    assert link.is_symlink()
    assert not os.path.isabs(os.readlink(link))
    assert link.resolve() == DBC_PATH.resolve()


def test_frame_conventions() -> None:
    for m in load_database().messages:
        assert not m.is_extended_frame and not m.is_fd and m.frame_id <= 0x7FF, m.name
        assert m.length == 8, m.name
        assert set(m.senders) <= NODES and len(m.senders) == 1, m.name
        for s in m.signals:
            assert s.byte_order == "little_endian", (m.name, s.name)
            assert set(s.receivers) <= NODES and s.receivers, (m.name, s.name)
            assert s.minimum is not None and s.maximum is not None, (m.name, s.name)


def test_cycle_times_and_protection() -> None:
    db = load_database()
    for m in db.messages:
        if m.name == "HIL_INJECT":
            assert m.cycle_time is None and m.send_type == "Spontaneous"
        else:
            assert m.cycle_time in (50, 100), m.name
        assert e2e.is_protected(m), m.name  # HIL_SYNC too (docs/security.md)
    ids = [e2e.data_id(m) for m in db.messages if e2e.is_protected(m)]
    assert len(ids) == len(set(ids)) == 18
    crc = db.get_message_by_name("OBJ_LO").get_signal_by_name("OBJ_LO_CRC")
    counter = db.get_message_by_name("OBJ_LO").get_signal_by_name("OBJ_LO_COUNTER")
    assert (crc.start, crc.length, counter.start, counter.length) == (0, 8, 8, 4)


def test_physical_ranges_cover_real_use() -> None:
    db = load_database()

    def rng(msg: str, sig: str) -> tuple[float, float]:
        s = db.get_message_by_name(msg).get_signal_by_name(sig)
        return s.minimum, s.maximum

    assert rng("HOST_STATE", "HOST_STATE_SPEED")[1] >= 250 / 3.6
    assert rng("V2V_LD", "V2V_LD_SPEED")[1] >= 250 / 3.6
    assert rng("OBJ_RD", "OBJ_RD_GAP") == (0, 250)
    assert rng("HOST_STATE", "HOST_STATE_ACCEL") == (-15, 15)
    assert rng("V2V_LO", "V2V_LO_ACCEL") == (-15, 15)
    assert rng("ECU_CMD", "A_DES") == (-15, 15)
    assert rng("ECU_CMD", "THROTTLE_ANGLE") == (0, 90)
    assert rng("ECU_CMD", "BRAKE_PRESSURE")[1] >= 1.5e7  # vehicle.brake_max_pa
    # the raw field must be able to hold every value of the declared range
    for m in db.messages:
        for s in m.signals:
            lo_raw = (s.minimum - s.offset) / s.scale
            hi_raw = (s.maximum - s.offset) / s.scale
            span = (-(2 ** (s.length - 1)), 2 ** (s.length - 1) - 1) if s.is_signed \
                else (0, 2**s.length - 1)
            assert span[0] <= round(lo_raw) and round(hi_raw) <= span[1], (m.name, s.name)


@pytest.mark.parametrize(
    ("msg", "sig", "enum"),
    [("ECU_STATUS", "MODE", Mode), ("DRIVER_INPUTS", "TURN_SIGNAL", TurnSignal),
     ("OBJ_LO", "OBJ_LO_LANE", Lane), ("ECU_STATUS", "SOLVER_STATUS", SolverStatus),
     ("HIL_INJECT", "COMMAND", InjectCommand), ("HIL_INJECT", "FAULT_KIND", FaultKind),
     ("ECU_DIAG", "PAGE", DiagPage)],
)
def test_value_tables_match_python_enums(msg: str, sig: str, enum: type) -> None:
    choices = load_database().get_message_by_name(msg).get_signal_by_name(sig).choices
    assert {k: str(v).upper() for k, v in choices.items()} == {m.value: m.name for m in enum}


def test_input_valid_bit_order_is_documented_in_the_dbc() -> None:
    sig = load_database().get_message_by_name("ECU_DIAG").get_signal_by_name("INPUT_VALID")
    assert ", ".join(ECU_CONSUMED) in sig.comment
    assert len(ECU_CONSUMED) <= sig.length


def test_consumed_sets_name_real_messages_of_the_right_senders() -> None:
    db = load_database()
    assert all(db.get_message_by_name(n).senders != ["LCACC_ECU"] for n in ECU_CONSUMED)
    assert {db.get_message_by_name(n).senders[0] for n in PLANT_CONSUMED} == \
        {"LCACC_ECU", "HIL_TESTER"}


def test_worst_case_frame_bits_by_hand() -> None:
    # g + 8n + 13 + floor((g + 8n - 1) / 4), g = 34 (11-bit) / 54 (29-bit)
    assert frame_bits_worst_case(8) == 34 + 64 + 13 + 24 == 135
    assert frame_bits_worst_case(0) == 34 + 0 + 13 + 8 == 55
    assert frame_bits_worst_case(8, extended=True) == 54 + 64 + 13 + 29 == 160
    with pytest.raises(ValueError):
        frame_bits_worst_case(9)


def test_bus_load_from_the_dbc() -> None:
    db = load_database()
    assert frames_per_cycle(db.get_message_by_name("ECU_DIAG")) == 5
    assert frames_per_cycle(db.get_message_by_name("OBJ_LO")) == 1
    assert "HIL_INJECT" not in {x.name for x in message_loads(db)}
    # 12 messages at 50 ms (20 frames/s), 4 V2V_xx + 5 ECU_DIAG pages at 100 ms, 135 bits each
    expected = (12 * 20 + 4 * 10 + 5 * 10) * 135 / 500_000
    assert bus_load(db) == pytest.approx(expected)
    assert bus_load(db) <= 0.30
    assert bus_load(db, bitrate=125_000) == pytest.approx(4 * expected)


def test_table_lists_every_message_with_units() -> None:
    table = render_table()
    for name in REQUIRED:
        assert f"| {name} |" in table
    assert "| 0x200 | OBJ_LO | RADAR_V2V | 50 | 8 | P2, ID 32 |" in table
    assert "`OBJ_LO_GAP` 0..250 m" in table
    assert "8.9 % of 500 kbit/s" in table


def test_readme_table_is_in_sync() -> None:
    readme = REPO / "README.md"
    assert region_up_to_date(readme.read_text(encoding="utf-8"))
    tool = subprocess.run([sys.executable, str(REPO / "tools" / "dbc_table.py"), "--check",
                           str(readme)], capture_output=True, text=True)
    assert tool.returncode == 0, tool.stderr


def test_table_tool_detects_and_fixes_a_stale_region(tmp_path: Path) -> None:
    stale = tmp_path / "README.md"
    stale.write_text(f"# x\n\n{BEGIN}\n| old |\n{END}\ntail\n", encoding="utf-8")
    tool = [sys.executable, str(REPO / "tools" / "dbc_table.py")]
    check = subprocess.run([*tool, "--check", str(stale)], capture_output=True, text=True)
    assert check.returncode == 1 and "out of date" in check.stderr
    subprocess.run([*tool, "--write", str(stale)], check=True)
    text = stale.read_text(encoding="utf-8")
    assert text.startswith("# x\n\n") and text.endswith(f"{END}\ntail\n")
    assert region_up_to_date(text)
    with pytest.raises(ValueError):
        replace_region("no markers here", "table")
