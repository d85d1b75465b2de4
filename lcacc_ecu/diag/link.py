"""What the node's cycle, the diagnostic server and its writer thread share.

The node publishes, once per cycle, a :class:`Live` value (one reference assignment) and feeds
the DTC monitor under :attr:`DiagLink.lock`; the server reads and clears the DTC memory and
the writer thread copies it for the state file under the same lock. Requests that change the
controller (a hard ECUReset, a calibration write) are handed over as a *restart* the node takes
at the start of its next cycle: a calibrated :class:`Controller` is built by the writer thread
(building one takes 20-40 ms, more than the loop may spend), the node only swaps it in.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import threading
from dataclasses import dataclass
from typing import Any

from lcacc_ecu.core.params import Params
from lcacc_ecu.diag.dtc import DtcMemory
from lcacc_ecu.diag.monitor import DtcMonitor


@dataclass(frozen=True, slots=True)
class Live:
    """The node's latest cycle as the DIDs show it."""

    mode: int = 0
    a_des_mps2: float = 0.0
    time_gap_s: float = 0.0
    input_valid: int = 0
    speed_mps: float = 0.0
    t_s: float = 0.0


@dataclass(frozen=True, slots=True)
class Identity:
    """Identification DIDs: F190, F18C, F195."""

    vin: str
    serial: str
    software_version: str


def params_hash(params: Params) -> bytes:
    """First 8 bytes of SHA-256 over the parameter set as canonical JSON (DID 0x0100)."""
    text = json.dumps(dataclasses.asdict(params), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).digest()[:8]


@dataclass
class Restart:
    """A controller restart for the node: ``controller`` None = reset the running one."""

    params: Params
    controller: Any = None
    new_operation_cycle: bool = True


class DiagLink:
    """Shared state of one ECU's node loop and diagnostic server."""

    def __init__(self, memory: DtcMemory, monitor: DtcMonitor, identity: Identity,
                 params: Params) -> None:
        self.lock = threading.Lock()
        self.memory = memory
        self.monitor = monitor
        self.identity = identity
        self.params = params
        self.params_hash = params_hash(params)
        self.live = Live(time_gap_s=params.following.tau)
        self._restart: Restart | None = None
        self.counters = {"requests": 0, "negative": 0, "resets": 0, "calibration_writes": 0}

    # -- node side ---------------------------------------------------------------------------

    def take_restart(self) -> Restart | None:
        """The pending restart, if any (called by the node at the start of a cycle)."""
        if self._restart is None:
            return None
        with self.lock:
            restart, self._restart = self._restart, None
        if restart.new_operation_cycle:
            with self.lock:
                self.memory.start_operation_cycle()
        return restart

    # -- server side -------------------------------------------------------------------------

    def request_restart(self, restart: Restart) -> None:
        with self.lock:
            self._restart = restart
        self.set_params(restart.params)

    def set_params(self, params: Params) -> None:
        self.params, self.params_hash = params, params_hash(params)
