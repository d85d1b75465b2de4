"""The run's trace.csv: one row per step, the columns of :data:`hil.trace.TRACE_COLUMNS`.

A row is the plant's truth at the step (``Simulation.truth()``), the ECU's command applied from
then on as decoded from the bus (:func:`ecu_columns`), the ECU's last diagnostics and whether
the plant's watchdog has tripped.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import operator
import os
import threading
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hil.trace import TRACE_COLUMNS
from lcacc_ecu.can.contract import EcuCommand, EcuDiagnostics
from lcacc_ecu.core.types import Mode


def ecu_columns(cmd: EcuCommand) -> dict[str, Any]:
    """The ECU's outputs as trace columns (as decoded from the bus)."""
    return {
        "mode": Mode(cmd.mode).name if cmd.valid else "NONE",
        "a_des_mps2": cmd.a_des_mps2,
        "throttle_deg": cmd.throttle_deg,
        "brake_pa": cmd.brake_pressure_pa,
        "lambda_lo": cmd.lambda_lo,
        "lambda_ld": cmd.lambda_ld,
        "warning": int(cmd.warning),
        "warning_mask": cmd.warning_mask,
        "ecu_valid": int(cmd.valid),
        "ecu_inputs_valid": int(cmd.inputs_valid and cmd.valid),
        "degraded": cmd.degraded if cmd.valid else 0,
        "takeover": int(cmd.takeover and cmd.valid),
        "time_gap_eff_s": cmd.time_gap_s if cmd.valid else math.nan,
        "mpc_plan": cmd.plan if cmd.valid else 0,
        "w_lo_eff": cmd.weights_eff[0] if cmd.valid else math.nan,
        "w_ld_eff": cmd.weights_eff[1] if cmd.valid else math.nan,
        "w_cc_eff": cmd.weights_eff[2] if cmd.valid else math.nan,
        "coop": int(cmd.coop and cmd.valid),
        "profile": cmd.profile if cmd.valid and cmd.profile else "none",
        "aeb_stage": int(cmd.aeb) if cmd.valid else 0,
        "aeb_demand_mps2": cmd.aeb_demand_mps2 if cmd.valid else 0.0,
        "aeb_need_mps2": cmd.aeb_need_mps2 if cmd.valid else math.nan,
        "ttc_s": cmd.ttc_s if cmd.valid else math.nan,
    }


def diagnostics_columns(diag: EcuDiagnostics) -> dict[str, float]:
    """The ECU's last ECU_DIAG as trace columns (rejects of unknown IDs not counted)."""
    return {"ecu_rejects": sum(v for k, v in diag.rejected.items() if k != "unknown"),
            "ecu_input_valid": diag.input_valid_mask, "ecu_spoofed": diag.spoofed,
            "sources": diag.sources, "v2v_age_lo_s": diag.v2v_age_s[0],
            "v2v_loss": diag.v2v_loss}


class TraceWriter:
    """Writes trace rows to ``path`` (header first), each row whole or not at all.

    Every row goes to the file as one ``write`` as soon as it is made, so a node killed at any
    moment leaves every finished step on disk; a write that fails part-way (a full disk) is cut
    back to the previous row before the error propagates: trace.csv never ends in half a row.

    ``background``: the rows are made in the caller's thread and written by a thread of its
    own, so a write the disk holds up (up to 65 ms seen on a loaded machine) never delays a
    real-time step; a write error is raised by the next :meth:`write` or by :meth:`close`.
    A node killed with SIGKILL may then lose the rows not yet written (normally none).
    """

    def __init__(self, path: Path, background: bool = False) -> None:
        self._buf = io.StringIO()
        self._writer = csv.writer(self._buf)
        self._columns = operator.itemgetter(*TRACE_COLUMNS)  # a row's values in column order
        self._fd: int | None = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        self._size = 0
        self._cv = threading.Condition()
        self._rows: deque[bytes] = deque()
        self._error: OSError | None = None
        self._closing = False
        self._thread: threading.Thread | None = None
        if background:
            self._thread = threading.Thread(target=self._drain, name="trace-writer",
                                            daemon=True)
            self._thread.start()
        self._writer.writerow(TRACE_COLUMNS)
        self._emit()

    def _emit(self) -> None:
        data = self._buf.getvalue().encode()
        self._buf.seek(0)
        self._buf.truncate()
        if self._fd is None:
            raise ValueError("trace closed")
        if self._thread is None:
            self._write(data)
            return
        with self._cv:
            if self._error is not None:  # raised once: close() does not raise it again
                error, self._error = self._error, None
                raise error
            self._rows.append(data)
            self._cv.notify()

    def _drain(self) -> None:
        while True:
            with self._cv:
                while not self._rows and not self._closing:
                    self._cv.wait()
                if not self._rows:
                    return
                data = self._rows.popleft()
            try:
                self._write(data)
            except OSError as exc:
                with self._cv:
                    self._error = exc
                    self._rows.clear()
                return

    def _write(self, data: bytes) -> None:
        fd = self._fd
        assert fd is not None, "written after close"
        view = memoryview(data)
        try:
            while view:
                n = os.write(fd, view)
                view = view[n:]
        except OSError:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, self._size)
                os.lseek(fd, self._size, os.SEEK_SET)
            raise
        self._size += len(data)

    def write(self, truth: Mapping[str, Any], cmd: EcuCommand, diag: EcuDiagnostics,
              watchdog_tripped: bool, cmd_locked_out: bool = False) -> None:
        """One row: the truth now and the ECU's command applied from now (KeyError for a
        column none of them gives: every row has every column)."""
        self._writer.writerow(self._columns({
            **truth, **ecu_columns(cmd), **diagnostics_columns(diag),
            "watchdog": int(watchdog_tripped), "cmd_lockout": int(cmd_locked_out)}))
        self._emit()

    def close(self) -> None:
        """Write what is queued, close the file; raises a background write's error."""
        if self._thread is not None:
            with self._cv:
                self._closing = True
                self._cv.notify()
            self._thread.join()
            self._thread = None
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)
        if self._error is not None:
            error, self._error = self._error, None
            raise error
