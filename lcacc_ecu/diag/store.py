"""The ECU's non-volatile memory: DTC memory and calibration as JSON files in ``--state-dir``.

Every write is atomic (``lcacc_ecu.fsutil.write_json_atomic``: temporary file, fsync, rename,
fsync of the folder): a crash or power cut mid-write leaves the previous file intact, never a
half-written one. A file that cannot be parsed (written by something else, a disk fault) is
moved aside as ``NAME.corrupt`` and the memory starts empty, as an ECU whose NVM block fails
its checksum starts with defaults; the ECU says so on stderr.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from lcacc_ecu.diag.dtc import DtcDef, DtcMemory
from lcacc_ecu.fsutil import write_json_atomic

DTC_FILE = "dtc.json"
CALIBRATION_FILE = "calibration.json"


def default_state_dir() -> Path:
    """``$XDG_STATE_HOME/lcacc`` (default ``~/.local/state/lcacc``): where `lcacc ecu` keeps
    its DTC memory when not told otherwise."""
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "lcacc"


class StateStore:
    """Load and save one ECU's persistent state in ``folder`` (created if missing)."""

    def __init__(self, folder: Path, log: Callable[[str], None]) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._log = log

    def _read(self, name: str) -> dict[str, Any] | None:
        path = self.folder / name
        try:
            data = json.loads(path.read_text())
            if not isinstance(data, dict):
                raise ValueError("not a JSON object")
            return data
        except FileNotFoundError:
            return None
        except (ValueError, UnicodeDecodeError) as exc:
            os.replace(path, path.with_name(name + ".corrupt"))
            self._log(f"ecu: {path} unreadable ({exc}); moved to {name}.corrupt, starting empty")
            return None

    def load_memory(self, defs: Iterable[DtcDef]) -> DtcMemory:
        defs = tuple(defs)
        data = self._read(DTC_FILE)
        if data is not None:
            try:
                return DtcMemory.from_dict(defs, data)
            except (ValueError, KeyError, TypeError) as exc:
                path = self.folder / DTC_FILE
                os.replace(path, path.with_name(DTC_FILE + ".corrupt"))
                self._log(f"ecu: {path} invalid ({exc}); moved aside, starting empty")
        return DtcMemory(defs)

    def save_memory(self, data: dict[str, Any]) -> None:
        write_json_atomic(self.folder / DTC_FILE, data, sync_dir=True)

    def load_time_gap(self) -> float | None:
        """The calibrated default time gap written by a tester, if any."""
        data = self._read(CALIBRATION_FILE)
        if data is None or "time_gap_s" not in data:
            return None
        value = data["time_gap_s"]
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            self._log(f"ecu: {self.folder / CALIBRATION_FILE}: time_gap_s is not a number; "
                      "ignored")
            return None
        return float(value)

    def save_time_gap(self, tau_s: float) -> None:
        write_json_atomic(self.folder / CALIBRATION_FILE, {"time_gap_s": tau_s}, sync_dir=True)
