"""Scenario files: TOML schema, loader and validation (schema reference: docs/scenarios.md).

``load_scenario(name_or_path)`` reads a built-in (``hil/scenario/builtin/<name>.toml``) or a
file and returns a frozen :class:`Scenario` whose parts are the plant's own spec types
(traffic, driver, sensors). Every problem raises :class:`ScenarioError` naming the file, the
field as a dotted path (``vehicles[2].events[0].at_s``) and what is wrong; unknown keys are
errors, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from hil.judge.expectations import Expectation
from hil.judge.registry import (
    Context,
    OptOut,
    ParamProblem,
    default_kinds,
    parse_expectation,
    with_defaults,
)
from hil.plant.driver import (
    OBEDIENCE,
    SETTINGS,
    TRIGGERS,
    DriverEvent,
    DriverSpec,
    LaneChangePlan,
)
from hil.plant.radar import RadarSpec
from hil.plant.sensors import SensorSpec
from hil.plant.traffic import BrakeEvent, IdmParams, LaneChangeEvent, SpeedEvent, VehicleSpec
from hil.plant.v2v import V2VSpec
from hil.scenario.faults import FaultError, FaultSpec, check_fault
from lcacc_ecu.can import limits
from lcacc_ecu.can.contract import FaultKind, InjectCommand
from lcacc_ecu.tomlfile import REQUIRED, Table, read_toml
from lcacc_ecu.units import KMH_PER_MPS, kmh, mps

PLANT_FACTORS = ("mass_factor", "drag_factor", "roll_factor", "torque_factor", "brake_factor")
FAULT_KINDS = tuple(k.name.lower() for k in FaultKind if k is not FaultKind.NONE)
SETTING_NAMES = tuple(s.name.lower() for s in SETTINGS)


class ScenarioError(ValueError):
    """A scenario file is unusable; the message names the file, the field and the problem."""

    def __init__(self, file: str, field_path: str, problem: str) -> None:
        where = f"{file}: {field_path}" if field_path else file
        super().__init__(f"{where}: {problem}")
        self.file = file
        self.field = field_path
        self.problem = problem


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Host starts at x = 0; vehicle positions are centres."""

    name: str
    description: str
    duration_s: float
    step_s: float
    seed: int
    lanes: int
    lane_width_m: float
    grade_pct: float
    host_lane: int
    host_speed_mps: float
    host_length_m: float
    host_width_m: float
    driver: DriverSpec
    vehicles: tuple[VehicleSpec, ...]
    sensors: SensorSpec
    plant: Mapping[str, float]
    expectations: tuple[Expectation, ...]
    source: str = ""
    watchdog_s: float = 0.3  # plant watchdog: no ECU command this long -> throttle released
    faults: tuple[FaultSpec, ...] = ()
    opt_outs: tuple[OptOut, ...] = ()  # default expectation kinds switched off, with reasons
    # [compare] rear_traffic: the rear vehicles `lcacc compare` uses (REAR_TRAFFIC)
    compare_rear_traffic: str = "reactive"


def _direction(t: Table, key: str, default: str) -> int:
    return 1 if t.str_(key, default, ("left", "right")) == "left" else -1


# ---------------------------------------------------------------------------- sections
def _vehicle_event(t: Table, duration_s: float, lanes: int) -> Any:
    kind = t.str_("kind", choices=("speed", "brake", "lane_change"))
    at = t.num("at_s", ge=0.0, le=duration_s)
    if kind == "speed":
        ev: Any = SpeedEvent(at, mps(t.num("speed_kmh", ge=0.0, le=250.0)),
                             t.num("accel_mps2", gt=0.0, le=12.0))
    elif kind == "brake":
        ev = BrakeEvent(at, t.num("decel_mps2", gt=0.0, le=12.0),
                        t.num("duration_s", gt=0.0, le=duration_s))
    else:
        ev = LaneChangeEvent(at, t.int_("to_lane", ge=0, lt=lanes), t.num("duration_s", gt=0.0))
    t.done()
    return ev


def _idm(t: Table) -> IdmParams:
    d = IdmParams()
    idm = IdmParams(
        time_gap_s=t.num("time_gap_s", d.time_gap_s, gt=0.0),
        min_gap_m=t.num("min_gap_m", d.min_gap_m, ge=0.0),
        accel_mps2=t.num("accel_mps2", d.accel_mps2, gt=0.0),
        comfort_decel_mps2=t.num("comfort_decel_mps2", d.comfort_decel_mps2, gt=0.0),
        max_decel_mps2=t.num("max_decel_mps2", d.max_decel_mps2, gt=0.0, le=12.0),
        speed_gain_s=t.num("speed_gain_s", d.speed_gain_s, gt=0.0),
    )
    t.done()
    return idm


def _vehicles(root: Table, sc: dict[str, Any]) -> tuple[VehicleSpec, ...]:
    out: list[VehicleSpec] = []
    names: set[str] = set()
    for t in root.tables("vehicles"):
        name = t.str_("name")
        if not name or name in names:
            raise t.error("name", f"must be a unique non-empty name (got {name!r})")
        names.add(name)
        lane = t.int_("lane", ge=0, lt=sc["lanes"])
        gap = t.num("gap_m", ge=-1000.0, le=1000.0)
        if gap == 0.0:
            raise t.error("gap_m", "must be > 0 (ahead of the host) or < 0 (behind), not 0")
        speed = mps(t.num("speed_kmh", ge=0.0, le=250.0))
        length = t.num("length_m", 4.5, gt=0.0, le=25.0)
        width = t.num("width_m", 1.8, gt=0.0, le=sc["lane_width_m"])
        half = (length + sc["host_length_m"]) / 2.0
        x = half + gap if gap > 0 else -half + gap
        events = tuple(_vehicle_event(e, sc["duration_s"], sc["lanes"]) for e in t.tables("events"))
        idm = _idm(t.table("idm"))
        reacts = t.bool_("reacts_to_host", True)
        v2v = t.bool_("v2v", True)
        t.done()
        out.append(VehicleSpec(name, lane, x, speed, length, width, events, idm, reacts, v2v))
    _check_overlaps(root, out, sc)
    return tuple(out)


def _check_overlaps(root: Table, vehicles: list[VehicleSpec], sc: dict[str, Any]) -> None:
    """No two bodies (host included, at x = 0) may start overlapping in the same lane."""
    bodies = [("host", sc["host_lane"], 0.0, sc["host_length_m"])]
    bodies += [(v.name, v.lane, v.x_m, v.length_m) for v in vehicles]
    for i, (n1, l1, x1, len1) in enumerate(bodies):
        for j in range(i + 1, len(bodies)):
            n2, l2, x2, len2 = bodies[j]
            if l1 == l2 and abs(x1 - x2) < (len1 + len2) / 2.0:
                raise ScenarioError(root.file, f"vehicles[{j - 1}].gap_m",
                                    f"{n2!r} starts overlapping {n1!r} in lane {l1}")


def _lane_change(t: Table, sc: dict[str, Any], vehicle_names: set[str]) -> LaneChangePlan:
    d = LaneChangePlan()
    trigger = t.str_("trigger", "none", TRIGGERS)
    vehicle = None
    if trigger == "vehicle_decelerating":
        vehicle = t.str_("vehicle")
        if vehicle not in vehicle_names:
            raise t.error("vehicle", f"unknown vehicle {vehicle!r} (known: "
                          f"{', '.join(sorted(vehicle_names)) or 'none'})")
    plan = LaneChangePlan(
        trigger=trigger,
        at_s=t.num("at_s", 0.0, ge=0.0, le=sc["duration_s"]),
        direction=_direction(t, "direction", "left"),
        accel_threshold_mps2=t.num("accel_threshold_mps2", d.accel_threshold_mps2, lt=0.0),
        reaction_s=t.num("reaction_s", d.reaction_s, ge=0.0),
        steer_delay_s=t.num("steer_delay_s", d.steer_delay_s, ge=0.0),
        duration_s=t.num("duration_s", d.duration_s, gt=0.0),
        obedience=t.str_("obedience", d.obedience, OBEDIENCE),
        give_up_s=t.num("give_up_s", d.give_up_s, gt=0.0),
        cancel_at_s=t.num("cancel_at_s", None, ge=0.0, le=sc["duration_s"]),
        watch=vehicle,
    )
    t.done()
    return plan


def _driver(t: Table, sc: dict[str, Any], vehicle_names: set[str]) -> DriverSpec:
    events = []
    for e in t.tables("events"):
        kind = e.str_("kind", choices=SETTING_NAMES)
        at = e.num("at_s", ge=0.0, le=sc["duration_s"])
        value = _setting_value(e, kind)
        dur = e.num("duration_s", None, gt=0.0) if kind.startswith("pedal_") else None
        e.done()
        events.append(DriverEvent(at, InjectCommand[kind.upper()], value, dur))
    spec = DriverSpec(
        acc_main=t.bool_("acc_main", True),
        set_speed_mps=mps(t.on_bus("set_speed_kmh", kmh(sc["host_speed_mps"]),
                                   limits.set_speed(), KMH_PER_MPS, "km/h")),
        time_gap_s=t.on_bus("time_gap_s", 1.5, limits.time_gap()),
        style=t.on_bus("style", 1.0, limits.style()),
        events=tuple(events),
        lane_change=_lane_change(t.table("lane_change"), sc, vehicle_names),
    )
    t.done()
    return spec


def _setting_value(e: Table, kind: str) -> float:
    if kind == "acc_main":
        return 1.0 if e.bool_("value") else 0.0
    if kind == "set_speed":  # km/h in the file, m/s in the driver
        return mps(e.on_bus("value", REQUIRED, limits.set_speed(), KMH_PER_MPS, "km/h"))
    if kind == "time_gap":
        return e.on_bus("value", REQUIRED, limits.time_gap())
    if kind == "style":
        return e.on_bus("value", REQUIRED, limits.style())
    if kind.startswith("pedal_"):
        return e.num("value", ge=0.0, le=1.0)
    return e.num("value", gt=0.0)


def _radar(t: Table) -> RadarSpec:
    d = RadarSpec()
    spec = RadarSpec(
        front_range_m=t.num("front_range_m", d.front_range_m, gt=0.0, le=1000.0),
        front_fov_deg=t.num("front_fov_deg", d.front_fov_deg, gt=0.0, le=180.0),
        near_range_m=t.num("near_range_m", d.near_range_m, ge=0.0, le=1000.0),
        near_fov_deg=t.num("near_fov_deg", d.near_fov_deg, gt=0.0, le=180.0),
        rear_range_m=t.num("rear_range_m", d.rear_range_m, ge=0.0, le=1000.0),
        rear_fov_deg=t.num("rear_fov_deg", d.rear_fov_deg, gt=0.0, le=180.0),
        gap_noise_m=t.num("gap_noise_m", d.gap_noise_m, ge=0.0, le=50.0),
        rel_speed_noise_mps=t.num("rel_speed_noise_mps", d.rel_speed_noise_mps, ge=0.0, le=10.0),
        latency_s=t.num("latency_s", d.latency_s, ge=0.0, le=2.0),
        dropout=t.num("dropout", d.dropout, ge=0.0, lt=1.0),
    )
    t.done()
    return spec


def _v2v(t: Table) -> V2VSpec:
    d = V2VSpec()
    spec = V2VSpec(
        rate_hz=t.num("rate_hz", d.rate_hz, ge=1.0, le=50.0),
        latency_s=t.num("latency_s", d.latency_s, ge=0.0, le=2.0),
        latency_jitter_s=t.num("latency_jitter_s", d.latency_jitter_s, ge=0.0, le=2.0),
        loss=t.num("loss", d.loss, ge=0.0, lt=1.0),
        burst_length=t.num("burst_length", d.burst_length, ge=1.0, le=1000.0),
        distance_loss=t.num("distance_loss", d.distance_loss, ge=0.0, le=1.0),
        range_m=t.num("range_m", d.range_m, gt=0.0, le=5000.0),
        gnss_error_m=t.num("gnss_error_m", d.gnss_error_m, ge=0.0, le=50.0),
        gnss_tau_s=t.num("gnss_tau_s", d.gnss_tau_s, gt=0.0, le=3600.0),
        speed_noise_mps=t.num("speed_noise_mps", d.speed_noise_mps, ge=0.0, le=10.0),
        accel_noise_mps2=t.num("accel_noise_mps2", d.accel_noise_mps2, ge=0.0, le=10.0),
    )
    t.done()
    return spec


def _sensors(t: Table) -> SensorSpec:
    d = SensorSpec()
    spec = SensorSpec(
        host_speed_noise_mps=t.num("host_speed_noise_mps", d.host_speed_noise_mps, ge=0.0),
        host_accel_noise_mps2=t.num("host_accel_noise_mps2", d.host_accel_noise_mps2, ge=0.0),
        default_side=t.str_("default_side", d.default_side, ("left", "right")),
        radar=_radar(t.table("radar")),
        v2v=_v2v(t.table("v2v")),
    )
    t.done()
    return spec


def _plant(t: Table) -> dict[str, float]:
    out = {k: t.num(k, 1.0, gt=0.0, le=5.0) for k in PLANT_FACTORS}
    t.done()
    return out


# ---------------------------------------------------------------------------- faults
_FAULT_PARAMS = {"delay": ("steps",), "noise": ("bits",)}


def _faults(root: Table, duration_s: float, seed: int) -> tuple[FaultSpec, ...]:
    """``[[faults]]``: message, kind, at_s, duration_s (0: to the end), params (delay: steps,
    noise: bits; every kind: seed)."""
    out = []
    for i, t in enumerate(root.tables("faults")):
        message = t.str_("message")
        kind = t.str_("kind", choices=FAULT_KINDS)
        at = t.num("at_s", ge=0.0, le=duration_s)
        dur = t.num("duration_s", 0.0, ge=0.0)
        params = t.table("params")
        value = 0.0
        for key in _FAULT_PARAMS.get(kind, ()):
            value = float(params.int_(key, 0, ge=1))
        fault_seed = params.int_("seed", seed * 1000 + i, ge=0)
        params.done()
        t.done()
        spec = FaultSpec(message, FaultKind[kind.upper()], at, dur, value, fault_seed)
        try:
            check_fault(spec)
        except FaultError as exc:
            raise t.error(exc.field, str(exc)) from None
        out.append(spec)
    return tuple(out)


# ---------------------------------------------------------------------------- expectations
def _expectations(root: Table, duration_s: float, faults: tuple[FaultSpec, ...] = ()
                  ) -> tuple[tuple[Expectation, ...], tuple[OptOut, ...]]:
    """``[[expectations]]`` through the judge's registry, plus the default kinds the file
    neither lists nor opts out of (each kind at most once when it is a default kind)."""
    listed: list[Expectation] = []
    opt_outs: list[OptOut] = []
    ctx = Context(duration_s=duration_s, faults=faults)
    seen_defaults: dict[str, str] = {}
    for e in root.tables("expectations"):
        try:  # the registry also rejects unknown keys
            got = parse_expectation(e.data, ctx)
        except ParamProblem as exc:
            raise e.error(exc.field, exc.problem) from None
        if got.kind in {k.name for k in default_kinds()}:
            if got.kind in seen_defaults:
                raise e.error("kind", f"default kind {got.kind!r} already given at "
                              f"{seen_defaults[got.kind]}")
            seen_defaults[got.kind] = e.path
        (opt_outs if isinstance(got, OptOut) else listed).append(got)  # type: ignore[arg-type]
    return with_defaults(listed, opt_outs, ctx), tuple(opt_outs)


# ---------------------------------------------------------------------------- entry points
def scenario_from_dict(data: Mapping[str, Any], file: str = "<scenario>") -> Scenario:
    """Validate a parsed TOML document into a :class:`Scenario`."""
    root = Table(data, "", file, ScenarioError)
    name = root.str_("name")
    description = root.str_("description", "")
    duration = root.num("duration_s", gt=0.0, le=3600.0)
    step = root.num("step_s", 0.05, ge=0.001, le=0.1)  # 1 kHz .. 10 Hz
    seed = root.int_("seed", 0, ge=0)
    watchdog = root.num("watchdog_s", 0.3, gt=0.0, le=30.0)
    road = root.table("road")
    lanes = road.int_("lanes", 2, ge=1, lt=9)
    sc: dict[str, Any] = {
        "duration_s": duration,
        "lanes": lanes,
        "lane_width_m": road.num("lane_width_m", 3.5, ge=2.0, le=6.0),
    }
    grade = road.num("grade_pct", 0.0, ge=-15.0, le=15.0)
    road.done()
    host = root.table("host", required=True)
    sc["host_lane"] = host.int_("lane", 0, ge=0, lt=lanes)
    sc["host_speed_mps"] = mps(host.num("speed_kmh", ge=0.0, le=250.0))
    sc["host_length_m"] = host.num("length_m", 4.5, gt=0.0, le=25.0)
    host_width = host.num("width_m", 1.8, gt=0.0, le=sc["lane_width_m"])
    host.done()
    vehicles = _vehicles(root, sc)
    driver = _driver(root.table("driver"), sc, {v.name for v in vehicles})
    sensors = _sensors(root.table("sensors"))
    plant = _plant(root.table("plant"))
    faults = _faults(root, duration, seed)
    expectations, opt_outs = _expectations(root, duration, faults)
    cmp = root.table("compare")
    rear_traffic = cmp.str_("rear_traffic", "reactive", choices=REAR_TRAFFIC)
    cmp.done()
    root.done()
    return Scenario(
        name=name, description=description, duration_s=duration, step_s=step, seed=seed,
        lanes=lanes, lane_width_m=sc["lane_width_m"], grade_pct=grade,
        host_lane=sc["host_lane"], host_speed_mps=sc["host_speed_mps"],
        host_length_m=sc["host_length_m"], host_width_m=host_width, driver=driver,
        vehicles=vehicles, sensors=sensors, plant=plant, expectations=expectations,
        source=file, watchdog_s=watchdog, faults=faults, opt_outs=opt_outs,
        compare_rear_traffic=rear_traffic,
    )


#: How the vehicles behind the host treat it: "reactive" (IDM, they brake for H: the default
#: of every run) or "scripted" (they keep their scripted speeds whatever H does, as the
#: paper's Ro and Rd do: "the speed of Ro changes to 70 km/h ..." and nothing else).
REAR_TRAFFIC = ("reactive", "scripted")


def with_rear_traffic(scenario: Scenario, rear_traffic: str) -> Scenario:
    """``scenario`` with every vehicle starting behind the host reacting to it or not."""
    if rear_traffic not in REAR_TRAFFIC:
        raise ValueError(f"rear traffic must be one of {', '.join(REAR_TRAFFIC)}, "
                         f"got {rear_traffic!r}")
    scripted = rear_traffic == "scripted"
    vehicles = tuple(dataclasses.replace(v, reacts_to_host=not scripted, scripted=scripted)
                     if v.x_m < 0 else v for v in scenario.vehicles)
    return dataclasses.replace(scenario, vehicles=vehicles)


def _builtin_dir() -> Any:
    return resources.files("hil.scenario") / "builtin"


def builtin_names() -> list[str]:
    """Names of the shipped scenarios (``hil/scenario/builtin/*.toml``), sorted."""
    return sorted(p.name[:-5] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def scenario_data(name_or_path: str | Path) -> tuple[dict[str, Any], str]:
    """A built-in scenario's or a file's TOML data, and its name in messages."""
    ref = str(name_or_path)
    if ref in builtin_names():
        file = f"{ref}.toml (built-in)"
        text = (_builtin_dir() / f"{ref}.toml").read_text(encoding="utf-8")
        return read_toml(text, file, ScenarioError), file
    path = Path(ref)
    if not path.is_file():
        raise ScenarioError(ref, "", "no such built-in scenario or file (built-ins: "
                            f"{', '.join(builtin_names())})")
    return read_toml(path, ref, ScenarioError), ref


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name, or a scenario file by path."""
    data, file = scenario_data(name_or_path)
    return scenario_from_dict(data, file)
