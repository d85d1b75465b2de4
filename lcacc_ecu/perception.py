"""The ECU shell's perception stage: supervised radar and V2V frames in, fused tracks out.

One owner for what the fusion keeps between cycles: each role's radar filter and blind-zone
memory (``core.fusion.RoleMemory``), the V2V loss meter (ECU_DIAG.V2V_LOSS) and the last
cycle's tracks (their V2V ages and sources go out on ECU_DIAG).

Two filters in series, by choice: the fusion's radar filter (``core.fusion``) estimates an
object's acceleration from its radar speed, per radar frame at the frame's measurement time,
for the cycles V2V is stale; the controller's track filter (``core.tracks``) smooths the fused
track per control cycle and coasts a lost leader. They filter different quantities on
different clocks, and the core's contract is fused tracks (the replay, the benchmarks and the
unit tests feed it tracks directly), so fusion stays a stage of the shell in front of it.
"""

from __future__ import annotations

from lcacc_ecu.can.contract import sources_from
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.core.fusion import RoleMemory, V2VLossMeter, fuse_role
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import ROLES, ObjectTrack, Role


class Perception:
    """Fuses each role's OBJ_xx and V2V_xx into one track per cycle (docs/v2v.md)."""

    def __init__(self, params: Params, v2v_period_s: float) -> None:
        self.params = params
        self._memory: tuple[RoleMemory | None, ...] = (None,) * len(Role)
        self._meter = V2VLossMeter(v2v_period_s, params.fusion.loss_window_s)
        self.tracks: tuple[ObjectTrack, ...] = ()
        self.loss = 0.0  # fraction of the expected V2V messages that did not come

    def forget(self) -> None:
        """Start over (a lock-step run's first sync: what came before depends on load)."""
        self._memory = (None,) * len(Role)
        self._meter = V2VLossMeter(self._meter.period_s, self._meter.window_s)

    def update(self, sup: Supervisor, now_s: float, v2v_frames: int) -> tuple[ObjectTrack, ...]:
        """This cycle's fused tracks, from the supervised frames and ``v2v_frames`` accepted
        V2V frames (expected: one per role with a track)."""
        host = sup.get("HOST_STATE", now_s)
        v_h, a_h = host.values.get("SPEED", 0.0), host.values.get("ACCEL", 0.0)
        fp = self.params.fusion
        tracks, memory = [], []
        for role, (radar, v2v), kept in zip(ROLES, sources_from(sup, now_s), self._memory,
                                            strict=True):
            track, new = fuse_role(kept, radar, v2v, v_h, a_h, now_s, role, fp)
            tracks.append(track)
            memory.append(new)
        self._memory = tuple(memory)
        self.tracks = tuple(tracks)
        self.loss = self._meter.update(now_s, self.params.timing.T,
                                       sum(t.usable for t in tracks), v2v_frames)
        return self.tracks
