"""Live ``lcacc inject`` commands at the plant: a decoded HIL_INJECT applied to the run.

A driver input goes to the simulation's driver model as the typed command it arrived as
(:class:`~lcacc_ecu.can.contract.InjectCommand`, value in SI units as on the bus); a frame fault
goes to the plant's frame faults (``hil.rig.frame_faults``) from now for its duration (0: until
released by kind none on the same message). Every injection is logged for plant.json; one that
cannot apply is counted and logged as rejected, never fatal (bad input never stops the plant).
"""

from __future__ import annotations

from typing import Any

from cantools.database.can import Database

from hil.plant.simulation import Simulation
from hil.rig.frame_faults import FrameFaults
from hil.scenario.faults import FaultError, FaultSpec
from lcacc_ecu.can.contract import FaultKind, InjectCommand, Injection


class LiveInjections:
    """Applies injections to ``sim`` and ``faults``; ``log`` and ``rejected`` for plant.json."""

    def __init__(self, sim: Simulation, faults: FrameFaults, db: Database,
                 seed: int) -> None:
        self.sim = sim
        self.faults = faults
        self._db = db
        self._seed = seed
        self.log: list[list[Any]] = []
        self.rejected = 0

    def apply(self, inj: Injection, now_s: float) -> None:
        if inj.command is InjectCommand.FAULT:
            self._fault(inj, now_s)
            return
        entry: list[Any] = [round(now_s, 3), inj.command.name.lower(), inj.value]
        try:
            self.sim.inject(inj.command, inj.value)
        except ValueError as exc:
            self._reject(entry, exc)
        self.log.append(entry)

    def _fault(self, inj: Injection, now_s: float) -> None:
        kind = inj.fault_kind
        entry: list[Any] = [round(now_s, 3), "fault", kind.name.lower(), inj.target_id,
                            inj.duration_s]
        try:
            name = self._db.get_message_by_frame_id(inj.target_id).name
            entry[3] = name
            if kind is FaultKind.NONE:
                self.faults.release(name, now_s)
            else:
                seed = self._seed * 1000 + len(self.log)
                self.faults.add(FaultSpec(name, kind, now_s, inj.duration_s, inj.value, seed))
        except (KeyError, FaultError) as exc:
            self._reject(entry, exc)
        self.log.append(entry)

    def _reject(self, entry: list[Any], exc: Exception) -> None:
        self.rejected += 1
        entry.append(f"rejected: {exc}")
