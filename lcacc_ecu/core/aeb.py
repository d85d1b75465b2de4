"""Emergency braking: the function beyond the ACC's authority, staged like UN R152 / Euro NCAP AEB.

The ACC (the MPC) never commands more deceleration than ISO 15622 allows at the current speed
(envelope.py), whatever the situation. When a leader in H's path needs more than that to keep
``envelope.min_gap_m`` (:func:`~lcacc_ecu.core.envelope.required_decel`), that is a different
function's job, with a state of its own (:class:`AebStage`, ECU_AEB on the bus):

- WARNING: the takeover request to the driver (the need exceeds ``envelope.takeover_on`` x the
  ACC's deceleration limit); the ACC still brakes within its limit, nothing more.
- PARTIAL / FULL: the need exceeds ``envelope.aeb_on`` x the ACC's limit - the ACC alone can
  no longer avoid the collision. The ECU then brakes at ``envelope.takeover_brake_factor`` x
  the need (the actuator lag and the leader's own braking make the real need larger than the
  kinematic one), at least as much as the ACC, at most ``envelope.hard_decel_mps2``: braking
  follows the need, not the hard limit. PARTIAL while that demand is within
  ``envelope.aeb_full_mps2``, FULL beyond.
- The braking ends once the need is below ``envelope.aeb_off`` x the ACC's limit (the ACC can
  take over with room), the warning as the takeover request ends (envelope.py).

Pure functions of plain values, as envelope.py; time enters only through the takeover request.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lcacc_ecu.core.params import Envelope
from lcacc_ecu.core.types import AebStage


@dataclass(frozen=True, slots=True)
class Aeb:
    """This cycle's emergency function: its stage, the deceleration it demands (m/s^2, > 0
    while braking, else 0), the leaders' required deceleration and the time to collision
    with the closest in-path leader (inf when nobody closes)."""

    stage: AebStage = AebStage.OFF
    demand_mps2: float = 0.0
    need_mps2: float = 0.0
    ttc_s: float = math.inf

    @property
    def braking(self) -> bool:
        return self.stage >= AebStage.PARTIAL


def next_aeb(prev: Aeb, need_mps2: float, acc_decel_mps2: float, takeover: bool,
             ttc_s: float, e: Envelope) -> Aeb:
    """The stage after ``prev`` for a required deceleration ``need_mps2``, the ACC's own
    deceleration limit ``acc_decel_mps2`` at the current speed and the takeover request. An
    infinite need (already inside min_gap_m and closing) brakes at the hard limit."""
    if prev.braking:
        braking = need_mps2 >= e.aeb_off * acc_decel_mps2
    else:
        braking = need_mps2 > e.aeb_on * acc_decel_mps2
    if not braking:
        stage = AebStage.WARNING if takeover else AebStage.OFF
        return Aeb(stage, 0.0, need_mps2, ttc_s)
    demand = min(max(e.takeover_brake_factor * need_mps2, acc_decel_mps2), e.hard_decel_mps2)
    stage = AebStage.FULL if demand > e.aeb_full_mps2 else AebStage.PARTIAL
    return Aeb(stage, demand, need_mps2, ttc_s)


def time_to_collision(gap_m: float, v_h: float, v_l: float) -> float:
    """Gap over closing speed (inf when not closing or not finite)."""
    closing = v_h - v_l
    if not (math.isfinite(gap_m) and math.isfinite(closing)) or closing <= 0.0:
        return math.inf
    return max(gap_m, 0.0) / closing
