"""The emergency-brake function judged on every run, against the plant's truth.

The ECU says on the bus (ECU_AEB, trace ``aeb_stage``) when it brakes beyond the ACC's ISO
15622 authority. Whether it should have is decided here from what the ECU cannot see: the true
gaps, speeds and accelerations of the in-path leaders (Lo, and Ld during a manoeuvre), whose
required deceleration to keep ``min_gap_m`` is computed as the ECU does
(:func:`lcacc_ecu.core.envelope.required_decel`), from the truth.

- ``aeb.unjustified``: an activation (a row where braking starts, stage >= PARTIAL) at which
  the true need, at its highest over the ``LOOKBACK_S`` before, was below ``need_fraction`` x
  ISO 15622's deceleration limit at the host's speed: the ACC could have handled it. Value:
  such activations (a run without any judges that none was false).
- ``aeb.overbraking``: while braking and moving, the command beyond ``brake_factor`` x the true
  need (its highest over the ``LOOKBACK_S`` before, for the actuator lag) + ``margin_mps2``.
  Value: worst excess, m/s^2 (<= 0 passes; not judged without emergency braking).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hil.judge.drive import V_HIGH_MPS, V_LOW_MPS, speed_limit
from hil.judge.registry import Field, Kind, Part, Reading, Report, register
from hil.trace import Row, number, text
from lcacc_ecu.core.envelope import required_decel
from lcacc_ecu.core.types import AebStage

LOOKBACK_S = 1.0  # the need judged at an activation / a braking row: its highest over this
MOVING_MPS = 1.0  # braking at standstill holds the car; overbraking is judged above this
MANOEUVRE = frozenset({"intent", "steering", "crossed"})


def _col(rows: Sequence[Row], key: str) -> np.ndarray:
    return np.array([number(r, key) for r in rows])


def true_need(rows: Sequence[Row], min_gap_m: float) -> np.ndarray:
    """Per row, the in-path leaders' required deceleration from the truth (0: none)."""
    t = _col(rows, "t_s")
    v_h = _col(rows, "v_host_mps")
    gap_lo, v_lo, a_lo = _col(rows, "gap_lo_m"), _col(rows, "v_lo_mps"), _col(rows, "a_lo_mps2")
    gap_ld, v_ld = _col(rows, "gap_ld_m"), _col(rows, "v_ld_mps")
    a_ld = np.gradient(v_ld, t) if len(t) > 1 else np.zeros_like(v_ld)  # the truth has no a_ld
    need = np.zeros(len(rows))
    for i, r in enumerate(rows):
        legs = [(gap_lo[i], v_lo[i], a_lo[i])]
        if text(r, "lc_phase") in MANOEUVRE:
            legs.append((gap_ld[i], v_ld[i], a_ld[i]))
        for gap, v_l, a_l in legs:
            if math.isfinite(gap) and math.isfinite(v_l):
                a = a_l if math.isfinite(a_l) else 0.0
                need[i] = max(need[i], min(required_decel(gap, v_h[i], v_l, a, min_gap_m), 99.0))
    return need


def aeb(rows: Sequence[Row], p: Mapping[str, Any], ctx: Any = None) -> Report:
    """The two parts of the module docstring, and the activations for the summary."""
    t = _col(rows, "t_s")
    stage = np.nan_to_num(_col(rows, "aeb_stage"))
    braking = stage >= AebStage.PARTIAL
    a_des, v_h = _col(rows, "a_des_mps2"), _col(rows, "v_host_mps")
    need = true_need(rows, p["min_gap_m"])
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.05
    k = max(1, round(LOOKBACK_S / dt))

    def recent(i: int) -> float:
        return float(need[max(0, i - k):i + 1].max())

    activations = []
    for i in np.flatnonzero(braking & ~np.concatenate(([False], braking[:-1]))):
        limit = speed_limit(v_h[i], p["decel_low_mps2"], p["decel_high_mps2"])
        true_need_now = recent(int(i))
        ratio = true_need_now / limit
        activations.append({"t_s": round(float(t[i]), 3), "true_need_mps2": round(true_need_now, 3),
                            "iso_limit_mps2": round(limit, 3), "need_ratio": round(ratio, 3),
                            "justified": ratio >= p["need_fraction"]})
    unjustified = sum(1 for a in activations if not a["justified"])
    worst, worst_at = -math.inf, None
    for i in np.flatnonzero(braking & (v_h > MOVING_MPS)):
        excess = -a_des[i] - (p["brake_factor"] * recent(int(i)) + p["margin_mps2"])
        if excess > worst:
            worst, worst_at = excess, float(t[i])
    over = round(worst, 3) if math.isfinite(worst) else None
    first_unjustified = next((a["t_s"] for a in activations if not a["justified"]), None)
    parts = [Part("unjustified", unjustified <= p["max_unjustified"], float(unjustified),
                  float(p["max_unjustified"]), Reading("activations without a true need"),
                  first_unjustified),
             Part("overbraking", over is None or over <= 0.0, over, 0.0,
                  Reading("worst braking beyond the true need", "m/s^2",
                          absent="no emergency braking"), worst_at)]
    detail = {
        "activations": activations,
        "braking_s": round(float(braking.sum()) * dt, 3),
        "peak_decel_mps2": round(float(max(0.0, -a_des[braking].min())), 3)
        if braking.any() else None,
        "worst_overbraking_mps2": over,
        "passed": all(x.passed for x in parts),
    }
    return Report(parts, detail)


register(Kind(
    "aeb",
    "the emergency-brake function (`aeb_stage` >= 2: braking beyond the ACC's ISO 15622 "
    "authority) against the truth: each activation needs the in-path leaders' true required "
    "deceleration (to keep `min_gap_m`, Lo and, during a manoeuvre, Ld; its highest over the "
    "1 s before) >= `need_fraction` x ISO 15622's deceleration limit at the host speed (part "
    "`.unjustified`, value: activations that were not; 0 without any); while braking above "
    "1 m/s the command stays within `brake_factor` x that need + `margin_mps2` (part "
    "`.overbraking`, value: worst excess, <= 0 passes; not judged without emergency braking)",
    (
        Field("max_unjustified", "integer", "activations the ACC could have handled",
              default=0, ge=0, tighten="le"),
        Field("need_fraction", "number", "an activation is justified from this x the ISO "
              "limit (the ECU starts at envelope.aeb_on x 0.95 of it, from its estimates)",
              default=0.8, gt=0.0),
        Field("brake_factor", "number", "braking may be this x the true need ...",
              default=1.3, gt=0.0, tighten="le"),
        Field("margin_mps2", "number", "... plus this", default=1.0, unit="m/s^2", ge=0.0,
              tighten="le"),
        Field("min_gap_m", "number", "the gap the required deceleration keeps", default=2.0,
              unit="m", gt=0.0),
        Field("decel_low_mps2", "number", f"ISO 15622 deceleration limit below {V_LOW_MPS:g} m/s",
              default=5.0, unit="m/s^2", gt=0.0),
        Field("decel_high_mps2", "number",
              f"ISO 15622 deceleration limit above {V_HIGH_MPS:g} m/s", default=3.5,
              unit="m/s^2", gt=0.0),
    ),
    aeb, default=True,
))
