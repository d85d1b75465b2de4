"""The one typed parameter set of the controller, with the source of every value.

Each field carries ``source`` ("paper" or "chosen") and a one-line ``reason``; ``describe()``
renders them (the docs page is generated from it). Defaults live here; :func:`params_from_dict`
overrides any subset from a nested mapping with the same section/field names (a TOML file:
``lcacc_ecu.config.load_params``). Invalid values raise :class:`ParamError` naming the field
and the rule it broke.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import operator
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from lcacc_ecu.units import mps

#: The shipped calibrations (lcacc_ecu/profiles/NAME.toml); the first is the default.
PROFILES = ("product", "paper")


class ParamError(ValueError):
    """A parameter value broke a rule; ``field`` is the dotted name (``mss.tau_re``)."""

    def __init__(self, field_name: str, problem: str) -> None:
        super().__init__(f"{field_name}: {problem}")
        self.field = field_name
        self.problem = problem


def p(
    default: Any,
    source: str,
    reason: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[Any, ...] | None = None,
) -> Any:
    """Declare a parameter: default, provenance and simple bound rules.

    Every numeric parameter has an upper bound as well as a lower one (a test pins it): the
    DBC's range where the value goes on the bus, a physical limit of a passenger car (10 m/s^2
    of braking, 90 deg of throttle, 20 MPa of brake pressure), or about ten times the largest
    value any calibration here has used. Beyond it a value is a typo or an attack, not a
    calibration: ``envelope.takeover_on = 1e9`` meant no takeover and a collision."""
    if source not in ("paper", "chosen"):
        raise ValueError(f"source must be 'paper' or 'chosen', not {source!r}")
    rules = {"gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices}
    meta = {"source": source, "reason": reason, "rules": rules}
    if isinstance(default, (list, tuple)):
        return field(default=tuple(default), metadata=meta)
    return field(default=default, metadata=meta)


def _check_rules(name: str, value: Any, rules: Mapping[str, Any]) -> None:
    values = value if isinstance(value, tuple) else (value,)
    if rules.get("choices") is not None:
        if value not in rules["choices"]:
            raise ParamError(name, f"must be one of {list(rules['choices'])} (got {value!r})")
        return
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        if not math.isfinite(v):
            raise ParamError(name, f"must be finite (got {v!r})")
        for key, ok, word in (
            ("gt", operator.gt, ">"),
            ("ge", operator.ge, ">="),
            ("lt", operator.lt, "<"),
            ("le", operator.le, "<="),
        ):
            bound = rules.get(key)
            if bound is not None and not ok(v, bound):
                raise ParamError(name, f"must be {word} {bound} (got {v!r})")


class _Section:
    """Base of every section: per-field rules on construction, then cross-field ``_rules``."""

    _prefix: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            _check_rules(f"{self._prefix}.{f.name}", getattr(self, f.name), f.metadata["rules"])
        for check, field_name, problem in self._rules():
            if not check:
                raise ParamError(f"{self._prefix}.{field_name}", problem)

    def _rules(self) -> Iterator[tuple[bool, str, str]]:
        return iter(())


@dataclass(frozen=True)
class Timing(_Section):
    _prefix = "timing"
    T: float = p(0.05, "paper", "sampling time of the MPC loop (20 Hz)", gt=0.0, ge=0.001,
                  le=0.1)
    P: int = p(10, "paper", "prediction horizon in samples (of T)", ge=1, le=50)
    tail_steps: int = p(12, "chosen", "coarse steps after the P of T (move blocking: one input "
                        "each): the paper's 0.5 s cannot see a stop at d_safe or plan a gentle "
                        "gap recovery; 0 is the paper's horizon (the paper profile)", ge=0, le=40)
    tail_dt_s: float = p(0.25, "chosen", "length of a tail step: 12 x 0.25 s makes a 3.5 s "
                         "horizon, about the time to stop from 50 km/h at ISO's 3.5 m/s^2 "
                         "authority", gt=0.0, le=1.0)
    accel_tau_s: float = p(0.75, "chosen", "in the prediction the surrounding vehicles' "
                           "acceleration decays with this time constant (as openpilot's "
                           "longitudinal MPC decays its lead's): eq. 7's constant acceleration "
                           "extrapolates 0.3 m/s^2 of sensor noise to 1.8 m over a 3.5 s "
                           "horizon; at 1.5 s noisy_sensors' a_des std was 0.051 (limit 0.05), "
                           "at 0.01 s stop_and_go stopped 1.7 m short of the leader (AEB): "
                           "the braking leader must be foreseen; 0 is eq. 7 (the paper)",
                           ge=0.0, le=10.0)


@dataclass(frozen=True)
class Powertrain(_Section):
    """a_x = K_g / (T_g s + 1) * a_x_des (eq. 3)."""

    _prefix = "powertrain"
    K_g: float = p(1.0, "chosen", "unity gain: the inverse model aims to realise a_x_des", gt=0.0,
                   le=2.0)
    T_g: float = p(
        0.45, "chosen", "typical lag of a throttle/brake-by-wire passenger car (0.3-0.6 s)", gt=0.0,
        le=3.0
    )
    accel_ki: float = p(
        0.5, "chosen", "integral gain (1/s) of the inner acceleration loop on (lag-model minus "
        "measured acceleration): removes a persistent calibration error (idle creep, grade, "
        "mass) in ~2 s, far slower than the 3 Hz shift/bus noise", ge=0.0, le=10.0
    )
    accel_corr_max: float = p(
        1.5, "chosen", "the loop's correction of a_x_des is clamped here; it does not integrate "
        "while the throttle (brake) is at its stop and the car falls short (anti-windup: full "
        "throttle at 108 km/h wound it up and overshot the set speed by 2.3 km/h)", ge=0.0, le=5.0
    )


@dataclass(frozen=True)
class Following(_Section):
    """d_des = max(tau * v_h, d_safe) (eq. 6 read as ISO 15622's time gap, see docs), or eq. 6
    as written, tau * v_h + d_safe (``gap_model = "eq6"``, the paper profile)."""

    _prefix = "following"
    gap_model: str = p("time_gap", "chosen", "'time_gap': d_des = max(tau v, d_safe), ISO "
                       "15622's time gap as the driver selects it; 'eq6': the paper's tau v + "
                       "d_safe (the paper profile)", choices=("time_gap", "eq6"))
    tau: float = p(1.5, "chosen", "default time gap; the driver's time-gap setting overrides it",
                   gt=0.0, le=5.0)
    tau_min_s: float = p(0.8, "chosen", "shortest supported time gap: ISO 15622's minimum "
                         "steady-state time gap (0.8 s)", gt=0.0, le=5.0)
    tau_max_s: float = p(2.2, "chosen", "longest supported time gap: ISO 15622 asks for one "
                         "setting in 1.5-2.2 s; longer selections are clamped here", gt=0.0, le=5.0)
    tau_step_s: float = p(0.1, "chosen", "the driver's selection is rounded to this (the "
                          "resolution ECU_STATUS_TIME_GAP reports)", gt=0.0, le=1.0)
    d_safe: float = p(5.0, "chosen", "standstill distance, typical of production ACC; at speed "
                      "the time gap alone sets the distance (paper: tau v + d_safe, which held "
                      "0.18 s more than selected at 100 km/h, 0.36 s at 50 km/h); at most 20 m "
                      "(1e12 braked to a stop with every check passing)", ge=0.0, le=20.0)

    def _rules(self) -> Iterator[tuple[bool, str, str]]:
        yield self.tau_min_s <= self.tau <= self.tau_max_s, "tau", \
            "must lie within following.tau_min_s..tau_max_s"


@dataclass(frozen=True)
class Tracking(_Section):
    """Tracking index and the driver's desired error range (eq. 9, 10)."""

    _prefix = "tracking"
    w_dd: float = p(0.543, "chosen", "with w_a = 1 over the 3.5 s horizon: first-input gain "
                    "0.205 m/s^2 per m of distance error, the 10-step MPC's with w_dd = 6 (fitted "
                    "by tools/fit_horizon_gains.py; the paper profile keeps 6 and 4)", ge=0.0,
                    le=1000.0)
    w_dv: float = p(1.718, "chosen", "with w_a = 1: first-input gain 0.83 m/s^2 per m/s of "
                    "speed error (ACC and CC), the 10-step MPC's with w_dv = 4", ge=0.0, le=1000.0)
    w_a: float = p(1.0, "chosen", "comfort weight on a_x_des^2, the scale of w_dd/w_dv", ge=0.0,
                   le=1000.0)
    max_close_error_m: float = p(3.0, "chosen", "the tracking term sees at most this much "
                                 "shortfall of the followed leader's gap now (d_des capped at "
                                 "gap + this), growing along the horizon at close_rate_mps: a "
                                 "reference gap that reopens at a stated pace instead of braking "
                                 "for the whole shortfall at once", gt=0.0, le=1000.0)
    closing_decel_mps2: float = p(1.0, "chosen", "a followed leader beyond d_des is closed on "
                                  "at no more than the speed that still matches its speed at "
                                  "d_des at this deceleration: the excess e the tracking term "
                                  "sees is min(e, sqrt(2 b e) / k), k the MPC's own closing "
                                  "speed per m of excess (~0.25 /s). Eq. 9 alone is linear: "
                                  "closing at 0.25 /s x e asked 18 m/s at 75 m (then braked "
                                  "3.3 m/s^2 at 20 m) and, towards a standing car, crawled the "
                                  "last 15 m; 0: eq. 9 as written (the paper profile)", ge=0.0,
                                  le=10.0)
    standing_mps: float = p(5.0, "chosen", "towards a leader slower than this (fading in "
                            "linearly to whole at a standstill) eq. 9's speed reference is the "
                            "closing speed of the nominal approach at closing_decel_mps2, not "
                            "the leader's speed: v - 0 asked to lose the whole speed at once "
                            "(3.9 m/s^2 for a car standing 40 m ahead at 10 m/s where 1.45 "
                            "stops at d_safe)", gt=0.0, le=30.0)
    close_rate_mps: float = p(2.5, "chosen", "the pace of that reference: the shortfall seen "
                              "at t_i is max_close_error_m + this x t_i (a flat cap over a "
                              "3.5 s horizon braked cut_in_60 at 3.4 m/s^2 to close it within "
                              "the horizon); 0 keeps the cap flat", ge=0.0, le=20.0)
    dd_min: float = p(-10.0, "chosen", "driver accepts 10 m closer than d_des", lt=0.0)
    dd_max: float = p(15.0, "chosen", "driver accepts 15 m farther than d_des", gt=0.0, le=100.0)
    dv_min: float = p(-3.0, "chosen", "driver accepts the leader 3 m/s faster", lt=0.0)
    dv_max: float = p(3.0, "chosen", "driver accepts closing at 3 m/s", gt=0.0, le=30.0)
    S_DE: float = p(1.0, "chosen", "nominal distance-error sensitivity", gt=0.0, le=100.0)
    S_VE: float = p(1.0, "chosen", "nominal speed-error sensitivity", gt=0.0, le=100.0)


@dataclass(frozen=True)
class Tracks(_Section):
    """Alpha-beta smoothing of the object tracks (tracks.py): gains per 50 ms cycle."""

    _prefix = "tracks"
    gap_gain: float = p(0.1, "chosen", "gap correction per cycle (~0.5 s), predicted with the "
                        "estimated relative speed: radar gap noise of 0.5 m reached the MPC as "
                        "+-0.1 m/s^2 unfiltered", gt=0.0, le=1.0)
    speed_gain: float = p(0.05, "chosen", "object speed correction per cycle (~1 s), predicted "
                          "with the estimated acceleration: 0.2 m/s of speed noise made a_des "
                          "chatter at the MPC's 0.75 (m/s^2)/(m/s); with accel_gain below, "
                          "noisy_sensors' a_des std over its whole 35 s follow 0.060 -> 0.044 "
                          "m/s^2 (was 0.08)", gt=0.0, le=1.0)
    accel_gain: float = p(0.07, "chosen", "object acceleration correction per cycle (~0.7 s; "
                          "was 0.15): 0.3 m/s^2 of V2V noise leaves ~0.06 m/s^2 in the estimate; "
                          "a braking leader's onset is a jump, taken by accel_jump_* at once "
                          "(lead_emergency_brake's minimum gap 4.36 -> 4.23 m)",
                          gt=0.0, le=1.0)
    gap_gate_m: float = p(5.0, "chosen", "a gap this far from the prediction is another object "
                          "(10 sigma of 0.5 m radar noise): the estimate restarts", gt=0.0,
                          le=100.0)
    speed_gate_mps: float = p(2.0, "chosen", "the same for the object's speed (10 sigma of "
                              "0.2 m/s)", gt=0.0, le=30.0)
    accel_jump_mps2: float = p(1.0, "chosen", "an acceleration measurement this far from the "
                               "estimate is a manoeuvre, not noise (> 3 sigma of 0.3 m/s^2 V2V "
                               "noise) ...", gt=0.0, le=20.0)
    accel_jump_gain: float = p(0.6, "chosen", "... and is taken with this gain: s2's Lo brake "
                               "at 1.5 m/s^2 is followed within two cycles", gt=0.0, le=1.0)
    coast_s: float = p(2.0, "chosen", "a lost Lo track is predicted on braking as it was (modes "
                       "rule 5) for this long: a dropout; a 5 m/s^2 leader whose track dropped "
                       "0.3 s into its braking was hit at 1.0 s time gap without it", ge=0.0,
                       le=10.0)
    unseen_decel_mps2: float = p(3.5, "chosen", "... then, until Lo is seen again, it is assumed "
                                 "to brake at least this hard to a stop, under a takeover "
                                 "request: ISO 15622's ACC deceleration limit at speed, the "
                                 "hardest braking the ACC answers on its own (harder is the "
                                 "driver's). Forgetting it drove at 90 km/h into a leader that "
                                 "stopped 12 s into a loss", ge=0.0, le=10.0)
    host_speed_gain: float = p(0.1, "chosen", "host speed correction per cycle, predicted with "
                               "the measured acceleration: noisy_sensors' a_des std 0.13 -> "
                               "0.05 m/s^2 with the track gains above", gt=0.0, le=1.0)


@dataclass(frozen=True)
class Fusion(_Section):
    """Radar + V2V fusion per role (fusion.py, docs/v2v.md)."""

    _prefix = "fusion"
    v2v_max_age_s: float = p(0.6, "chosen", "V2V values older than this are stale: the bus "
                             "timeout (2.5 x 100 ms) plus the largest age V2V_xx_AGE carries "
                             "(0.35 s)", gt=0.0, le=5.0)
    v2v_only_margin_m: float = p(3.0, "chosen", "a vehicle seen by V2V alone (outside the radar's "
                                 "view) is placed this much closer: 3 sigma of a 1 m relative GNSS "
                                 "error, so its safety constraints hold with a wider margin",
                                 ge=0.0, le=50.0)
    blind_zone_m: float = p(10.0, "chosen", "a V2V-only vehicle this close (beside the host, "
                            "where no radar looks; the corner radars see from ~1 m behind, the "
                            "front beams from ~3.5 m ahead, plus v2v_only_margin_m and the GNSS "
                            "error) whose V2V goes silent is unverified, not gone", ge=0.0,
                            le=50.0)
    radar_front_view_m: float = p(180.0, "chosen", "the front radar looks this far (its beams "
                                  "reach 200 m; 20 m left for the GNSS error and "
                                  "v2v_only_margin_m): a V2V-only vehicle claimed nearer, "
                                  "outside the blind zone, where the radar sees nothing is "
                                  "implausible", gt=0.0, le=1000.0)
    radar_rear_view_m: float = p(70.0, "chosen", "... and the rear corner radars (80 m)", gt=0.0,
                                 le=1000.0)
    radar_alpha: float = p(0.2, "chosen", "radar-only object speed filter (alpha-beta on host "
                           "speed + relative speed): position gain per radar frame", gt=0.0,
                           le=1.0)
    radar_beta: float = p(0.022, "chosen", "... and its rate gain, Benedict-Bordner "
                          "alpha^2/(2-alpha): ~0.35 s time constant, 0.15 m/s^2 std of the "
                          "acceleration estimate at 0.2 m/s relative-speed noise", gt=0.0, le=1.0)
    loss_window_s: float = p(2.0, "chosen", "window of the V2V loss rate in ECU_DIAG (20 "
                             "messages at 10 Hz)", gt=0.0, le=30.0)
    speed_max_mps: float = p(69.45, "chosen", "a fused object speed is clamped to [0, this]: "
                             "V2V_xx_SPEED's range (250 km/h); a V2V extrapolation or host + "
                             "relative speed beyond it is a measurement error, not a car",
                             gt=0.0, le=69.45)
    gap_max_m: float = p(250.0, "chosen", "a V2V-only gap extrapolated by its age is clamped "
                         "to [0, this]: V2V_xx_GAP's range (a car 247 m ahead, 10 m/s faster "
                         "and 0.3 s old was handed on at 250.07 m, outside every range the "
                         "ECU checks its inputs against)", gt=0.0, le=250.0)


@dataclass(frozen=True)
class Safety(_Section):
    """Safe THW/TTC per car-following pair (eq. 11, Table II means)."""

    _prefix = "safety"
    leader_thw_fraction: float = p(0.8, "chosen", "the leaders' THW floor is min(Table II, this "
                                   "x the driver's time gap): the safety bound stays below the "
                                   "tracking target, so the two never fight (a floor above the "
                                   "setting held 1.41 s at 0.8-1.0 s and chattered)",
                                   gt=0.0, le=1.0)
    thw_lo: float = p(1.41, "paper", "Table II CSVA mean THW (H-Lo)", gt=0.0, le=10.0)
    ttc_lo: float = p(8.41, "paper", "Table II CSVA mean TTC (H-Lo)", gt=0.0, le=30.0)
    thw_ld: float = p(1.39, "paper", "Table II RLVB mean THW (H-Ld)", gt=0.0, le=10.0)
    ttc_ld: float = p(8.24, "paper", "Table II RLVB mean TTC (H-Ld)", gt=0.0, le=30.0)
    thw_ro: float = p(1.78, "paper", "Table II cut-in mean THW (Ro-H)", gt=0.0, le=10.0)
    ttc_ro: float = p(10.67, "paper", "Table II cut-in mean TTC (Ro-H)", gt=0.0, le=30.0)
    thw_rd: float = p(1.78, "paper", "Table II cut-in mean THW (Rd-H)", gt=0.0, le=10.0)
    ttc_rd: float = p(10.67, "paper", "Table II cut-in mean TTC (Rd-H)", gt=0.0, le=30.0)
    w_slack: float = p(1.0e4, "chosen", "quadratic slack weight: constraints hold unless "
                       "infeasible", gt=0.0, le=1e+07)
    w_slack_lin: float = p(1.0e3, "chosen", "linear slack weight: exact penalty for small "
                           "violations", ge=0.0, le=1e+06)
    secondary_slack_factor: float = p(0.01, "chosen", "slacks of rear-vehicle, tracking-range "
                                      "and speed constraints weigh this fraction of the leaders' "
                                      "safety slacks: a tailgater must not push H into Lo",
                                      gt=0.0, le=1.0)
    approach_decel_mps2: float = p(2.0, "chosen", "eq. 11's TTC bound admits at least the "
                                   "closing speed that still matches the leader's speed at "
                                   "d_safe at this deceleration, sqrt(2 b (gap - d_safe)), "
                                   "unless the leader brakes that hard itself: TTC_lo = 8.41 s "
                                   "alone caps the closing speed at gap / 8.41 - an exponential "
                                   "crawl behind a standing car (37 m -> 5 m in 20 s) and 1.1 s "
                                   "braking pulses riding the bound while closing from far; "
                                   "above the tracking term's closing_decel_mps2, so the "
                                   "approach it asks for stays inside; 0: eq. 11 as written "
                                   "(the paper profile)", ge=0.0, le=10.0)
    recovery_rate_mps: float = p(1.0, "chosen", "constraint management: a distance bound the "
                                 "current state already violates must shrink at least this fast "
                                 "(the relative speed recovery_decel builds in 1 s)", gt=0.0,
                                 le=10.0)
    recovery_decel_mps2: float = p(1.0, "chosen", "constraint management: a speed bound already "
                                   "violated (e.g. a lowered set speed) must shrink at this rate; "
                                   "comfortable ACC deceleration, well inside ISO 15622's 3.5",
                                   gt=0.0, le=10.0)
    recovery_brake_mps2: float = p(1.5, "chosen", "constraint management of a leader's safety "
                                   "bound a cut-in violated: the recovery plan brakes no harder "
                                   "than this and the violation may grow along it (cut-ins at "
                                   "0.5 s, 10 km/h slower: peak 2.0 instead of 2.7 m/s^2, minimum "
                                   "gap 0.2 m less); more is the takeover request's", gt=0.0,
                                   le=10.0)
    recovery_jerk_mps3: float = p(2.5, "chosen", "constraint management: a violated bound never "
                                  "demands more than the last command tightened at this jerk "
                                  "(half of comfort.j_max: a comfortable onset)", gt=0.0, le=20.0)
    set_speed_margin_mps: float = p(0.5, "chosen", "the soft bound v <= v_set sits this far above "
                                    "the set speed, so the quadratic tracking term governs at "
                                    "v_set (a bound at the target made CC limit-cycle)", ge=0.0,
                                    le=5.0)
    set_speed_margin_acc_mps: float = p(0.3, "chosen", "the same bound while following: at v_set "
                                        "exactly, plant noise made a_des chatter (S1: 175 "
                                        "reversals > 0.1 m/s^2 in 35 s, 53 with it)", ge=0.0,
                                        le=5.0)


@dataclass(frozen=True)
class Comfort(_Section):
    """Acceleration and jerk limits (eq. 12, 13)."""

    _prefix = "comfort"
    a_min: float = p(-5.0, "chosen", "ISO 15622 low-speed ACC deceleration limit", lt=0.0)
    a_max: float = p(2.0, "chosen", "ISO 15622 ACC acceleration limit", gt=0.0, le=4.0)
    j_max: float = p(5.0, "chosen", "ISO 15622 low-speed jerk limit; lets the ACC reach a_min "
                     "within 1 s", gt=0.0, le=10.0)

    def _rules(self) -> Iterator[tuple[bool, str, str]]:
        yield self.a_min < self.a_max, "a_min", "must be < comfort.a_max"


@dataclass(frozen=True)
class Envelope(_Section):
    """ISO 15622:2018 limits on automatic commands; the takeover request and the emergency-brake
    function beyond them."""

    _prefix = "envelope"
    iso_limits: bool = p(True, "chosen", "the ACC's commands inside ISO 15622's "
                         "speed-dependent limits, a takeover request and the emergency-brake "
                         "function beyond them; false (the paper profile): comfort.a_min..a_max "
                         "and j_max alone, neither (the paper has none)")
    rd_brake_bound: bool = p(True, "chosen", "bound H's braking mid-manoeuvre in front of a "
                             "closing Rd (rd_brake_mps2); false (the paper profile): the paper "
                             "has no such bound")
    v_low_mps: float = p(5.0, "chosen", "ISO 15622: the low-speed limits apply below 5 m/s",
                         ge=0.0, le=30.0)
    v_high_mps: float = p(20.0, "chosen", "ISO 15622: the high-speed limits apply above 20 m/s; "
                          "linear in between", gt=0.0, le=60.0)
    decel_low_mps2: float = p(5.0, "chosen", "ISO 15622 max deceleration below 5 m/s", gt=0.0,
                              le=10.0)
    decel_high_mps2: float = p(3.5, "chosen", "ISO 15622 max deceleration above 20 m/s", gt=0.0,
                               le=10.0)
    accel_low_mps2: float = p(4.0, "chosen", "ISO 15622 max acceleration below 5 m/s", gt=0.0,
                              le=10.0)
    accel_high_mps2: float = p(2.0, "chosen", "ISO 15622 max acceleration above 20 m/s", gt=0.0,
                               le=10.0)
    jerk_low_mps3: float = p(5.0, "chosen", "ISO 15622 max jerk below 5 m/s", gt=0.0, le=20.0)
    jerk_high_mps3: float = p(2.5, "chosen", "ISO 15622 max jerk above 20 m/s", gt=0.0, le=20.0)
    margin: float = p(0.95, "chosen", "commands stay this fraction inside the ISO limits: the "
                      "limits are judged on 1-2 s averages over which the speed, hence the "
                      "limit, changes", gt=0.0, le=1.0)
    hard_decel_mps2: float = p(7.0, "chosen", "the emergency-brake function (aeb.py) brakes up "
                               "to this: most of a dry road's ~9 m/s^2, short of wheel lock",
                               gt=0.0, le=12.0)
    hard_jerk_mps3: float = p(10.0, "chosen", "jerk of the emergency-brake function: reaches "
                              "the hard deceleration in 0.7 s", gt=0.0, le=50.0)
    min_gap_m: float = p(2.0, "chosen", "the required deceleration keeps at least this gap to a "
                         "leader (constant decelerations, the leader's own braking included)",
                         gt=0.0, le=20.0)
    takeover_on: float = p(0.8, "chosen", "takeover request when the required deceleration "
                           "exceeds this fraction of the ECU's limit at the current speed: the "
                           "actuator lag makes the real need larger than the kinematic one; at "
                           "most 1: a request beyond the ECU's own limit comes too late (1e9 "
                           "meant none, and a collision)", gt=0.0, le=1.0)
    takeover_brake_factor: float = p(1.3, "chosen", "the emergency-brake function brakes at this "
                                     "x the required deceleration, the ACC's kinematic floor at "
                                     "this x the one to stop at d_safe (lag and the leader's own "
                                     "braking; a 60 -> 35 km/h cut-in at 10 m kept 0.5 m with "
                                     "the MPC alone)", gt=0.0, le=5.0)
    stop_brake_factor: float = p(1.2, "chosen", "behind a standing leader the ACC brakes at "
                                 "least this x the deceleration that stops at following.d_safe: "
                                 "1.0 is one constant-deceleration stop on paper, but the "
                                 "powertrain's lag and low-speed error make it fall behind and "
                                 "brake hardest at the end (approach_stopped_50: 2.9 m/s^2 "
                                 "commanded in the last 0.5 s at 1.1; 1.7 m/s^2 peak at 1.2); "
                                 "more brakes early and crawls the rest (speed ~ room^(f/2))",
                                 ge=1.0, le=5.0)
    stopped_leader_mps: float = p(0.5, "chosen", "an in-path leader slower than this stands: "
                                  "the ACC brakes at least takeover_brake_factor x the "
                                  "deceleration that stops at following.d_safe and never asks "
                                  "for acceleration towards it (the MPC's quadratic cost alone "
                                  "came to rest 3.0 m behind in stop_and_go, 2 m inside d_safe)",
                                  ge=0.0, le=5.0)
    standstill_hold_mps2: float = p(0.5, "chosen", "at rest (below stopped_leader_mps) behind a "
                                    "standing leader the ACC commands at least this much "
                                    "braking until the leader moves: the car is held, not "
                                    "balanced between creep and brake (at 0 the command "
                                    "toggled 0 / -0.48 m/s^2 at rest in cut_out_stopped)",
                                    ge=0.0, le=5.0)
    kinematic_floor_off: float = p(0.25, "chosen", "from a takeover request on, the ACC brakes "
                                   "at least takeover_brake_factor x the deceleration that stops "
                                   "at following.d_safe (inside its limit) until that is below "
                                   "this x the limit: ending with the request (takeover_off), "
                                   "the MPC's 0.5 s horizon alone under-braked and "
                                   "lead_emergency_brake ended in FULL braking 1.77 m behind the "
                                   "stopped car; on min_gap_m's need it stopped at 1.99 m, on "
                                   "d_safe's at 4.98 m", gt=0.0, le=1.0)
    ld_in_path_progress: float = p(0.25, "chosen", "Ld is an in-path leader of the takeover "
                                   "request and the emergency-brake function once H's "
                                   "lane-change progress reaches this: ~0.9 m of lateral "
                                   "offset in a 3.5 m lane, where a 1.8 m-wide car's side "
                                   "reaches the line. Before it H is inside its own lane: an Rd "
                                   "overtaking H while the driver waited out a refused change "
                                   "became Ld at 0 m and drew 7 m/s^2 of emergency braking for "
                                   "a car in the other lane (robustness_lane_change, seed "
                                   "9001)", ge=0.0, le=1.0)
    aeb_on: float = p(1.0, "chosen", "emergency braking starts when the required deceleration "
                      "exceeds this x the ACC's ISO deceleration limit at the current speed: the "
                      "ACC alone can no longer keep min_gap_m (UN R152: braking only when the "
                      "collision cannot be avoided otherwise)", gt=0.0, le=2.0)
    aeb_off: float = p(0.7, "chosen", "... and ends once it is below this x the limit: the ACC "
                       "takes over with room (takeover_brake_factor x the need is then inside "
                       "its limit), no on/off flicker at the threshold", gt=0.0, le=2.0)
    aeb_full_mps2: float = p(5.0, "chosen", "emergency braking beyond this is the FULL stage, "
                             "below it PARTIAL (Euro NCAP AEB's partial braking stays under "
                             "~5 m/s^2; the stage is reported, the demand follows the need)",
                             gt=0.0, le=12.0)
    takeover_off: float = p(0.5, "chosen", "the request ends when the required deceleration is "
                            "below this fraction of the limit ...", gt=0.0, le=1.0)
    takeover_hold_s: float = p(2.0, "chosen", "... and it was on for at least this long (a "
                               "request that flickers is no request)", ge=0.0, le=30.0)
    rd_brake_mps2: float = p(1.0, "chosen", "mid-manoeuvre, with Rd closing inside its eq. 11 "
                             "distance, H brakes at most this (unless takeover): Rd's driver "
                             "follows that without alarm, a third of eq. 1's a_rd = 3 m/s^2 "
                             "that the MSS granted Rd", gt=0.0, le=10.0)

    def _rules(self) -> Iterator[tuple[bool, str, str]]:
        yield self.v_low_mps < self.v_high_mps, "v_low_mps", "must be < envelope.v_high_mps"
        yield self.takeover_off < self.takeover_on, "takeover_off", \
            "must be < envelope.takeover_on"
        yield self.aeb_off < self.aeb_on, "aeb_off", "must be < envelope.aeb_on"
        yield self.takeover_on <= self.aeb_on, "aeb_on", \
            "must be >= envelope.takeover_on (the warning comes first)"


@dataclass(frozen=True)
class Mss(_Section):
    """Lane-change warning: minimum safety spacing (eq. 1, 2)."""

    _prefix = "mss"
    tau_re: float = p(0.8, "chosen", "driver + brake system reaction time of Rd's driver", ge=0.0,
                      le=5.0)
    tau_lo: float = p(1.0, "chosen", "minimum safe THW to Lo: below the 1.4 s comfort THW of "
                      "Table II since the MSS judges safety", gt=0.0, le=10.0)
    tau_ld: float = p(1.0, "chosen", "minimum safe THW to Ld (as tau_lo)", gt=0.0, le=10.0)
    tau_ro: float = p(1.0, "chosen", "minimum safe THW of Ro to H (as tau_lo)", gt=0.0, le=10.0)
    tau_rd: float = p(1.0, "chosen", "minimum safe THW of Rd to H (as tau_lo)", gt=0.0, le=10.0)
    a_rd: float = p(-3.0, "chosen", "moderate braking Rd's driver applies when H cuts in", lt=0.0)
    a_max_brake: float = p(-6.0, "chosen", "full braking of a passenger car on dry road "
                           "(eq. 1 a_max)", lt=0.0)
    slower_threshold_mps: float = p(mps(5.0), "paper", "Rd 'obviously slower' than H: 5 km/h",
                                    ge=0.0, le=20.0)
    est_accel_margin_mps2: float = p(0.5, "chosen", "a vehicle whose acceleration is estimated "
                                     "(radar only, no fresh V2V) enters eq. 1 with its speed "
                                     "after tau_re at that acceleration made this much worse (a "
                                     "leader braking, a rear vehicle accelerating harder): ~3 "
                                     "sigma of the estimate (fusion.py)", ge=0.0, le=10.0)
    hold_gap_fraction: float = p(0.9, "chosen", "the Lo term never demands more than this x the "
                                 "gap the ECU itself holds (time gap x speed): following at the "
                                 "ECU's own distance must not refuse a change (0.9: the +-10 % "
                                 "steady-state tolerance)", gt=0.0, le=1.0)
    hold_gap_closing_mps: float = p(1.0, "chosen", "... while H closes on Lo no faster than this: "
                                    "closing faster, H is not at a gap it holds and the gap "
                                    "shrinks through the manoeuvre, so eq. 1's Lo term counts "
                                    "whole (closing at 8 m/s 0.95 s behind at the 1.0 s "
                                    "setting was let change lanes)", ge=0.0, le=20.0)
    escape_clear_s: float = p(4.5, "chosen", "a change that leaves a too-close Lo (an escape) "
                              "must keep H clear of Lo this long, until H is out of Lo's lane: "
                              "~1.5 s for the driver to steer after the signal, then ~60 % of a "
                              "5 s lateral move (the plant's driver)", ge=0.0, le=20.0)
    escape_gap_m: float = p(2.0, "chosen", "... by this gap, at H's speed, Lo braking on as it "
                            "brakes (envelope.min_gap_m's 2 m)", ge=0.0, le=50.0)
    style_min: float = p(0.5, "chosen", "most aggressive c_style accepted", gt=0.0, le=5.0)
    style_max: float = p(2.0, "chosen", "most conservative c_style accepted", gt=0.0, le=5.0)

    def _rules(self) -> Iterator[tuple[bool, str, str]]:
        yield self.style_min <= 1.0 <= self.style_max, "style_min", "range must contain 1.0"


@dataclass(frozen=True)
class Fuzzy(_Section):
    """Membership-function breakpoints of the car-following weight system (section 4)."""

    _prefix = "fuzzy"
    gap_near_m: float = p(20.0, "chosen", "Lo 'near' peak", gt=0.0, le=250.0)
    gap_medium_m: float = p(45.0, "chosen", "Lo 'medium' peak", gt=0.0, le=250.0)
    gap_far_m: float = p(80.0, "chosen", "Lo 'far' from here on", gt=0.0, le=250.0)
    rel_close_m: float = p(10.0, "chosen", "|s_ld - s_lo| below this: Ld 'close' to Lo", gt=0.0,
                           le=100.0)
    grid_phase: int = p(41, "chosen", "lookup table points over lane progress [0, 1]", ge=5,
                        le=101)
    grid_gap: int = p(41, "chosen", "lookup table points over Lo gap", ge=5, le=101)
    grid_rel: int = p(41, "chosen", "lookup table points over s_ld - s_lo", ge=5,
                      le=101)
    phase_points: tuple[float, ...] = p(
        (0.05, 0.3, 0.45, 0.55, 0.7, 0.95), "chosen", "progress breakpoints of the phase sets "
        "start/before/after/finish; before and after overlap symmetrically around the line (0.5)",
        ge=0.0, le=1.0,
    )

    def _rules(self) -> Iterator[tuple[bool, str, str]]:
        yield self.gap_near_m < self.gap_medium_m, "gap_near_m", "must be < fuzzy.gap_medium_m"
        yield self.gap_medium_m < self.gap_far_m, "gap_medium_m", "must be < fuzzy.gap_far_m"
        pts = self.phase_points
        yield len(pts) == 6, "phase_points", "must have 6 points"
        yield (
            all(pts[i] < pts[i + 1] for i in range(5)) and pts[2] < 0.5 < pts[3],
            "phase_points",
            "must be strictly increasing with the line (0.5) between the 3rd and 4th point",
        )


@dataclass(frozen=True)
class Modes(_Section):
    """Mode logic thresholds (section 1)."""

    _prefix = "modes"
    plan_arbitration: bool = p(True, "chosen", "while following, a plan that cruises at the set "
                               "speed is solved beside the following one and the smaller first "
                               "input wins (a production ACC's min(a_cc, a_follow)); false (the "
                               "paper profile): the paper's one dual-target MPC")
    plan_hysteresis_mps2: float = p(0.1, "chosen", "the plan applied last cycle yields only to "
                                    "one asking this much less acceleration (first input, then "
                                    "horizon mean): without it the two plans' first inputs "
                                    "crossed every few cycles closing on a standing car (13 "
                                    "flips in 3 s, a_des sawing by 0.25 m/s^2)", ge=0.0, le=5.0)
    acc_range_m: float = p(120.0, "chosen", "ACC work range: a leader beyond it is not followed "
                           "(typical radar follow range)", gt=0.0, le=250.0)
    work_range: str = p("distance", "chosen", "'distance' (both profiles): a leader within "
                        "acc_range_m is followed; 'state' (an alternative reading of the "
                        "paper): its 'H-Ld state is beyond the ACC work range' of the LCACC "
                        "process read in the state the MPC tracks - a leader farther than "
                        "d_des + tracking.dd_max/S_DE and pulling away is not followed in "
                        "LCACC nor taken up from CC (enough space: CC); one the ACC follows "
                        "is kept within acc_range_m", choices=("distance", "state"))
    work_range_hysteresis_mps: float = p(0.5, "chosen", "with work_range 'state': a followed "
                                         "leader is let go only when pulling away faster than "
                                         "this, a let-go one is followed again once H closes "
                                         "on it (no mode flapping at equal speeds)", ge=0.0,
                                         le=10.0)
    commit_offset_m: float = p(0.3, "chosen", "a lane change that turns unsafe before H has "
                               "moved this far from its lane centre towards the line is no "
                               "longer assisted: warning on and following Lo, as an unsafe "
                               "request (the paper's 'the warning signal will switch on, and "
                               "the system will keep following the vehicle Lo'); Rd's rear "
                               "constraint had H ease its braking for Lo while Rd drew level "
                               "beside a waiting H, then brake again once Rd was past",
                               ge=0.0, le=2.0)
    lane_done_offset_m: float = p(0.3, "chosen", "lane change complete when within this of the "
                                  "destination lane centre", gt=0.0, le=2.0)
    min_speed_mps: float = p(mps(30), "chosen", "ACC engages above 30 km/h (ISO 15622 FSRA not "
                             "claimed)", ge=0.0, le=30.0)
    v_set_max_mps: float = p(mps(180), "chosen", "largest accepted set speed", gt=0.0,
                               le=mps(250))
    max_input_age_s: float = p(0.25, "chosen", "essential input older than 5 cycles is stale "
                               "(FAULT)", gt=0.0, le=5.0)
    fault_decel_mps2: float = p(-3.0, "chosen", "FAULT ramps the brake to this: firm but "
                                "controllable for following traffic", lt=0.0)
    hold_cycles: int = p(6, "chosen", "host/driver inputs lost this many cycles (0.3 s) are held "
                         "(coast, keep braking) before FAULT: rides out the ~130 ms whole-bus "
                         "stalls measured in real-time HIL runs", ge=0, le=20)
    fault_recover_cycles: int = p(20, "chosen", "FAULT recovers after host and driver inputs "
                                  "are OK for 1 s in a row (the driver has not intervened)",
                                  ge=1, le=1000)
    fault_max_recoveries: int = p(3, "chosen", "automatic FAULT recoveries per switch-on; then "
                                  "FAULT latches until the driver acts (a flapping input must "
                                  "not brake and resume forever)", ge=0, le=100)


@dataclass(frozen=True)
class Solver(_Section):
    """QP backend and tolerances (see shared recipe on QP solvers)."""

    _prefix = "solver"
    backend: str = p("daqp", "chosen", "DAQP: exact, 0 fallbacks in the benchmark, ~65 us a "
                     "step; OSQP (selectable) still falls back on ~1 % of steps",
                     choices=("osqp", "daqp"))
    eps_abs: float = p(1e-3, "chosen", "OSQP's first, coarse ADMM solve: enough for polishing "
                       "to find the active set on ~90 % of the benchmark's steps", gt=0.0, le=1.0)
    eps_rel: float = p(1e-3, "chosen", "relative tolerance of that first solve", ge=0.0, le=1.0)
    max_iter: int = p(4000, "chosen", "OSQP iteration budget per step, refinements included "
                      "(~8 ms); DAQP's iteration limit; at most 100000 (~200 ms, beyond any "
                      "cycle; 1e15 overflowed the solver's integer)", ge=1, le=100_000)
    refine_eps: tuple[float, ...] = p(
        (1e-4, 1e-5, 1e-6), "chosen", "OSQP eps_abs (eps_rel 0) of the continued ADMM solves "
        "tried in turn while a polished solution fails its KKT certificate", gt=0.0, le=1.0)
    certificate_tol: float = p(1e-6, "chosen", "largest KKT residual (primal, dual, "
                               "complementarity) of an accepted OSQP solution: polished ones "
                               "reach ~1e-9, a wrong active set ~1e-2", gt=0.0, le=1.0)
    plan_tie_mps2: float = p(1e-3, "chosen", "ACC arbitration: first inputs of the following "
                             "and the cruising plan closer than this are a tie and the plan "
                             "applied last cycle stays; a tenth of A_DES's 0.01 m/s^2 bus "
                             "resolution, far above solver noise (DAQP ~1e-12, the BLAS kernel "
                             "of the CPU ~1e-13): which plan applies never hinges on rounding",
                             gt=0.0, le=0.01)


@dataclass(frozen=True)
class Vehicle(_Section):
    """The ECU's calibration of the host for the inverse longitudinal model."""

    _prefix = "vehicle"
    mass_kg: float = p(1600.0, "chosen", "mid-size passenger car incl. driver", gt=0.0,
                       ge=300.0, le=10000.0)
    cd_a_m2: float = p(0.68, "chosen", "Cd 0.30 x 2.27 m^2 frontal area", ge=0.0, le=10.0)
    air_density: float = p(1.2, "chosen", "sea level, 20 degC", gt=0.0, le=2.0)
    f_roll: float = p(0.012, "chosen", "passenger tyre on asphalt", ge=0.0, le=0.1)
    wheel_radius_m: float = p(0.31, "chosen", "205/55 R16 dynamic radius", gt=0.0, le=1.5)
    final_drive: float = p(3.9, "chosen", "typical front-drive final ratio", gt=0.0, le=20.0)
    gear_ratios: tuple[float, ...] = p(
        (3.6, 2.1, 1.4, 1.05, 0.85, 0.7), "chosen", "six-speed automatic", gt=0.0, le=10.0
    )
    driveline_eff: float = p(0.9, "chosen", "gearbox + final drive efficiency", gt=0.0, le=1.0)
    rot_inertia_factor: float = p(1.05, "chosen", "rotating-mass factor on mass", ge=1.0, le=2.0)
    engine_rpm: tuple[float, ...] = p(
        (800, 1500, 2500, 3500, 4500, 5500, 6500), "chosen", "torque-map speed axis", gt=0.0,
        le=20000
    )
    engine_max_torque_nm: tuple[float, ...] = p(
        (140, 220, 250, 250, 240, 220, 190), "chosen", "full-throttle torque curve, 2.0 l petrol",
        ge=0.0, le=5000,
    )
    engine_drag_torque_nm: float = p(25.0, "chosen", "closed-throttle engine braking", ge=0.0,
                                     le=1000.0)
    throttle_max_deg: float = p(90.0, "chosen", "throttle plate fully open", gt=0.0, le=90.0)
    throttle_exponent: float = p(1.5, "chosen", "torque fraction = (angle/max)^exp: progressive "
                                 "throttle", gt=0.0, le=5.0)
    brake_gain_n_per_pa: float = p(1.6e-3, "chosen", "total wheel brake force per line pressure: "
                                   "10 m/s^2 at 100 bar", gt=0.0, le=0.1)
    brake_max_pa: float = p(1.5e7, "chosen", "150 bar line pressure limit", gt=0.0, le=2e+07)
    switch_hysteresis_mps2: float = p(0.15, "chosen", "throttle/brake switching band around "
                                      "the coast deceleration", ge=0.0, le=2.0)
    creep_line: bool = p(True, "chosen", "first gear's closed-throttle line is the creep "
                         "line below (the torque converter is open in 1st: the idle torque "
                         "drives the car instead of the engine's drag); false (the paper "
                         "profile): the paper's drag model in every gear")
    creep_speed_mps: tuple[float, ...] = p(
        (0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.25, 3.75, 4.25), "chosen", "first gear's creep "
        "line, speed axis", ge=0.0, le=30.0
    )
    creep_accel_mps2: tuple[float, ...] = p(
        (0.42, 0.35, 0.01, -0.15, -0.36, -0.38, -0.41, -0.44, -0.46), "chosen", "first gear's "
        "closed-throttle acceleration on the flat at creep_speed_mps (coast-down of the plant's "
        "car, tools/coastdown.py: it creeps at 1.45 m/s; the drag model said -0.72 m/s^2 at "
        "any speed, so a_des of -0.2..-0.5 while stopping got no brake for seconds)",
        ge=-5.0, le=5.0
    )
    gear_est_min_rpm: float = p(1500.0, "chosen", "gear unknown: assume the highest gear that "
                                "keeps the engine above this (moderate shift schedule)", gt=0.0,
                                le=10000.0)

    def _rules(self) -> Iterator[tuple[bool, str, str]]:
        yield (
            len(self.engine_rpm) == len(self.engine_max_torque_nm),
            "engine_max_torque_nm",
            "must have as many points as vehicle.engine_rpm",
        )
        yield (
            list(self.engine_rpm) == sorted(self.engine_rpm),
            "engine_rpm",
            "must be increasing",
        )
        yield (
            len(self.creep_speed_mps) == len(self.creep_accel_mps2),
            "creep_accel_mps2",
            "must have as many points as vehicle.creep_speed_mps",
        )
        yield (
            all(a < b for a, b in itertools.pairwise(self.creep_speed_mps)),
            "creep_speed_mps",
            "must be increasing",
        )


@dataclass(frozen=True)
class Params:
    """All controller parameters; ``controller`` selects LCACC or the conventional-ACC baseline."""

    profile: str = p("product", "chosen", "the calibration's name, reported on the bus "
                     "(ECU_WEIGHTS.PROFILE), in the summary and the trace: 'product' (these "
                     "defaults) or 'paper' (the shipped lcacc_ecu/profiles/paper.toml: the "
                     "paper's controller as written)", choices=PROFILES)
    controller: str = p("lcacc", "chosen", "the paper's system; 'acc' is its section-8 baseline",
                        choices=("lcacc", "acc"))
    timing: Timing = field(default_factory=Timing)
    powertrain: Powertrain = field(default_factory=Powertrain)
    following: Following = field(default_factory=Following)
    tracking: Tracking = field(default_factory=Tracking)
    tracks: Tracks = field(default_factory=Tracks)
    fusion: Fusion = field(default_factory=Fusion)
    safety: Safety = field(default_factory=Safety)
    comfort: Comfort = field(default_factory=Comfort)
    envelope: Envelope = field(default_factory=Envelope)
    mss: Mss = field(default_factory=Mss)
    fuzzy: Fuzzy = field(default_factory=Fuzzy)
    modes: Modes = field(default_factory=Modes)
    solver: Solver = field(default_factory=Solver)
    vehicle: Vehicle = field(default_factory=Vehicle)

    def __post_init__(self) -> None:
        for name in _TOP_LEVEL:
            f = next(f for f in fields(self) if f.name == name)
            _check_rules(name, getattr(self, name), f.metadata["rules"])

    def replace(self, **changes: Any) -> Params:
        """Copy with top-level fields or whole sections replaced."""
        return dataclasses.replace(self, **changes)


#: The parameters that are no section: plain values at the top of a parameter file.
_TOP_LEVEL = ("profile", "controller")
_SECTION_TYPES: dict[str, type] = {
    f.name: f.default_factory  # type: ignore[misc]
    for f in fields(Params)
    if f.name not in _TOP_LEVEL
}


def _coerce(name: str, value: Any, default: Any) -> Any:
    """TOML value -> the default's type, or a ParamError naming the field."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParamError(name, f"must be true or false (got {value!r})")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, list) or not value:
            raise ParamError(name, f"must be a non-empty list of numbers (got {value!r})")
        return tuple(_coerce(f"{name}[{i}]", v, default[0]) for i, v in enumerate(value))
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(name, f"must be an integer (got {value!r})")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(name, f"must be a number (got {value!r})")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ParamError(name, f"must be a string (got {value!r})")
        return value
    raise ParamError(name, "unsupported type")


def params_from_dict(data: Mapping[str, Any], base: Params | None = None) -> Params:
    """Override ``base`` (default: package defaults) with a nested mapping; strict on names."""
    base = base or Params()
    changes: dict[str, Any] = {}
    for key, value in data.items():
        if key in _TOP_LEVEL:
            changes[key] = _coerce(key, value, getattr(base, key))
            continue
        if key not in _SECTION_TYPES:
            known = ", ".join([*_TOP_LEVEL, *_SECTION_TYPES])
            raise ParamError(key, f"unknown section (known: {known})")
        if not isinstance(value, Mapping):
            raise ParamError(key, "must be a table of parameters")
        section = getattr(base, key)
        known_fields = {f.name for f in fields(section)}
        sub: dict[str, Any] = {}
        for fname, fvalue in value.items():
            if fname not in known_fields:
                raise ParamError(f"{key}.{fname}", f"unknown parameter (known: "
                                 f"{', '.join(sorted(known_fields))})")
            sub[fname] = _coerce(f"{key}.{fname}", fvalue, getattr(section, fname))
        changes[key] = dataclasses.replace(section, **sub)
    return dataclasses.replace(base, **changes)


def describe(params: Params | None = None) -> Iterator[tuple[str, Any, str, str]]:
    """Yield (dotted name, value, source, reason) for every parameter, for docs and ``--help``."""
    params = params or Params()
    for name in _TOP_LEVEL:
        f = next(f for f in fields(params) if f.name == name)
        yield name, getattr(params, name), f.metadata["source"], f.metadata["reason"]
    for sname in _SECTION_TYPES:
        section = getattr(params, sname)
        for f in fields(section):
            yield f"{sname}.{f.name}", getattr(section, f.name), f.metadata["source"], \
                f.metadata["reason"]


