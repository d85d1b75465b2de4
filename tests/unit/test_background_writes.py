"""Writes off the real-time loop: the stats writer keeps the latest document, the background
trace writer keeps every row in order and surfaces a write error to the loop."""

from __future__ import annotations

import errno
import json
import os
import time

import pytest

from hil.rig import trace_writer
from hil.rig.trace_writer import TraceWriter
from hil.trace import TRACE_COLUMNS
from lcacc_ecu.can.contract import EcuCommand, EcuDiagnostics
from lcacc_ecu.fsutil import BackgroundJson

pytestmark = pytest.mark.serial  # timing-sensitive: run alone (Makefile)


def test_stats_writer_writes_the_latest_document_and_stops_before_the_final_write(tmp_path):
    path = tmp_path / "stats.json"
    writer = BackgroundJson()
    for k in range(50):
        writer.submit(path, {"k": k})
    for _ in range(500):  # the latest document is written (older ones may be skipped)
        if path.exists() and json.loads(path.read_text())["k"] == 49:
            break
        time.sleep(0.01)
    assert json.loads(path.read_text())["k"] == 49
    writer.close()  # what the node does before its final, durable write
    writer.submit(path, {"k": 99})  # after close: ignored, the final write is the last word
    time.sleep(0.05)
    assert json.loads(path.read_text())["k"] == 49
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def _row(trace: TraceWriter, k: int) -> None:
    truth = {c: 0 for c in TRACE_COLUMNS} | {"t_s": k * 0.05}
    trace.write(truth, EcuCommand(), EcuDiagnostics(), False)


def test_background_trace_keeps_every_row_in_order(tmp_path):
    path = tmp_path / "trace.csv"
    trace = TraceWriter(path, background=True)
    for k in range(200):
        _row(trace, k)
    trace.close()
    lines = path.read_text().splitlines()
    assert len(lines) == 201 and lines[0].split(",") == list(TRACE_COLUMNS)
    t_col = TRACE_COLUMNS.index("t_s")
    assert [float(line.split(",")[t_col]) for line in lines[1:]] == \
        pytest.approx([k * 0.05 for k in range(200)])


def test_background_trace_write_error_reaches_the_loop(tmp_path, monkeypatch):
    trace = TraceWriter(tmp_path / "trace.csv", background=True)
    _row(trace, 0)
    while (tmp_path / "trace.csv").read_text().count("\n") < 2:  # header and row 0 written
        time.sleep(0.01)
    real_write = os.write

    def full(fd, data):
        if fd == trace._fd:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(fd, data)

    monkeypatch.setattr(trace_writer.os, "write", full)
    with pytest.raises(OSError) as raised:
        for k in range(10_000):  # the writer thread fails; a later write raises its error
            _row(trace, k)
            time.sleep(0.001 if k % 100 == 0 else 0)
    assert raised.value.errno == errno.ENOSPC
    trace.close()  # the error was raised once, to the loop: closing is quiet
    text = (tmp_path / "trace.csv").read_text()
    assert text.endswith("\n") and text.count("\n") >= 2  # whole rows only
