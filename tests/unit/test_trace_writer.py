"""hil.rig.trace_writer: every row has every column, in TRACE_COLUMNS' order."""

from __future__ import annotations

import csv

import pytest

from hil.rig.trace_writer import TraceWriter, diagnostics_columns, ecu_columns
from hil.trace import TRACE_COLUMNS
from lcacc_ecu.can.contract import EcuCommand, EcuDiagnostics


def truth(k: int) -> dict[str, float | str]:
    """The plant's part of a row: every column that neither the command nor the diagnostics
    give (and one the trace has no column for, which is left out)."""
    theirs = {*ecu_columns(EcuCommand()), *diagnostics_columns(EcuDiagnostics()),
              "watchdog", "cmd_lockout"}
    return {c: float(k) + i / 8 for i, c in enumerate(TRACE_COLUMNS) if c not in theirs} \
        | {"not_a_column": "x"}


def test_rows_come_out_in_column_order_under_the_header(tmp_path):
    path = tmp_path / "trace.csv"
    writer = TraceWriter(path)
    for k in range(3):
        writer.write(truth(k), EcuCommand(), EcuDiagnostics(), k == 2, cmd_locked_out=True)
    writer.close()
    rows = list(csv.reader(path.read_text().splitlines()))
    assert tuple(rows[0]) == TRACE_COLUMNS
    for k, row in enumerate(rows[1:]):
        values = dict(zip(TRACE_COLUMNS, row, strict=True))
        assert all(values[c] == repr(v) for c, v in truth(k).items() if c in values)
        assert values["mode"] == "NONE" and values["watchdog"] == str(int(k == 2))
        assert values["cmd_lockout"] == "1"


def test_a_row_without_a_column_is_refused_whole(tmp_path):
    path = tmp_path / "trace.csv"
    writer = TraceWriter(path)
    incomplete = truth(0)
    del incomplete["v_host_mps"]
    with pytest.raises(KeyError, match="v_host_mps"):
        writer.write(incomplete, EcuCommand(), EcuDiagnostics(), False)
    writer.write(truth(1), EcuCommand(), EcuDiagnostics(), False)
    writer.close()
    lines = path.read_text().splitlines()
    assert len(lines) == 2 and lines[1].split(",")[TRACE_COLUMNS.index("t_s")] == "1.0"
