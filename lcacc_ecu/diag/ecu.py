"""Wiring of the diagnostics for one ECU process (`lcacc ecu`)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

from lcacc_ecu.can.contract import ECU_CONSUMED, ECU_TRANSMITTED, OBJ_MESSAGES
from lcacc_ecu.core.controller import Controller
from lcacc_ecu.core.params import ParamError, Params
from lcacc_ecu.diag.dtc import DtcMemory
from lcacc_ecu.diag.link import DiagLink, Identity
from lcacc_ecu.diag.monitor import DtcMonitor, ecu_dtc_table
from lcacc_ecu.diag.server import UdsServer
from lcacc_ecu.diag.service import DiagTap, DiagWriter
from lcacc_ecu.diag.store import StateStore

DEFAULT_VIN = "WLCACC00000000001"
DEFAULT_SERIAL = "LCACC-0001"


def software_version() -> str:
    try:
        return metadata.version("lcacc-hil")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def setup(params: Params, state_dir: Path | None, vin: str, serial: str,
          log: Callable[[str], None], secret: bytes | None = None
          ) -> tuple[Params, DiagLink, Callable[[Any], DiagTap], DiagWriter]:
    """The parameters with the stored calibration applied, the node's link, the wrapper that
    puts the UDS server on the node's bus, and the (not yet started) writer thread.
    ``state_dir`` None: DTC memory in RAM only; ``secret``: SecurityAccess's (security.py;
    None: it cannot be unlocked)."""
    store = StateStore(state_dir, log) if state_dir is not None else None
    tau = store.load_time_gap() if store is not None else None
    if tau is not None:
        try:
            params = params.replace(following=dataclasses.replace(params.following, tau=tau))
        except ParamError as exc:
            log(f"ecu: stored calibration ignored: {exc}")
    defs = ecu_dtc_table()
    memory = store.load_memory(defs) if store is not None else DtcMemory(defs)
    memory.start_operation_cycle()  # this process is one operation cycle
    tracks = {name: role for role, name in OBJ_MESSAGES.items()}
    monitor = DtcMonitor(memory, ECU_CONSUMED, ECU_TRANSMITTED, tracks)
    link = DiagLink(memory, monitor, Identity(vin, serial, software_version()), params)
    server = UdsServer(link, lambda p: Controller(p, timer=time.perf_counter_ns),
                       store.save_time_gap if store is not None else None, secret=secret)
    writer = DiagWriter(link, server, store, log)
    return params, link, lambda bus: DiagTap(bus, server, writer), writer
