"""Sweep spec files: a base scenario, controllers and axes -> the variants to run.

A spec (docs/sweeps.md) names a base scenario (built-in name, or a scenario file relative to
the spec's folder), the controllers, and axes: dotted paths into the scenario's TOML data
(``vehicles.rd.speed_kmh`` addresses the vehicle named ``rd``; a number addresses a list
entry: ``vehicles.lo.events.0.at_s``). ``values`` axes form a cartesian grid; ``range`` (uniform)
and ``choice`` axes are drawn ``samples`` times from ``seed``, and every grid point gets the
same draws. Every variant is validated as a scenario here, so a bad value fails the spec
(:class:`SpecError`, naming the file and the field) before anything runs.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from hil.scenario.schema import ScenarioError, builtin_names, scenario_data, scenario_from_dict
from lcacc_ecu.core.params import PROFILES
from lcacc_ecu.tomlfile import Table, read_toml

CONTROLLERS = ("lcacc", "acc")
AXIS_KINDS = ("values", "range", "choice")
MAX_SAMPLES = 100_000  # random draws per spec: about a day of runs on a 2-core machine


class SpecError(ValueError):
    """A spec file is unusable; the message names the file, the field and the problem."""

    def __init__(self, file: str, field: str, problem: str) -> None:
        super().__init__(f"{file}: {field}: {problem}" if field else f"{file}: {problem}")


@dataclass(frozen=True)
class Axis:
    path: str
    kind: str  # values | range | choice
    spec: tuple[Any, ...]  # the values, (lo, hi), or the choices


@dataclass(frozen=True)
class Variant:
    """One scenario of the sweep: its id, the axis values and the scenario file's data."""

    id: str
    values: dict[str, Any]  # axis path -> value
    data: dict[str, Any]  # the scenario as TOML data (``name`` = the id)

    def toml(self) -> str:
        return tomli_w.dumps(self.data)


@dataclass(frozen=True)
class SweepSpec:
    file: str
    base: str
    base_data: dict[str, Any]
    controllers: tuple[str, ...]
    samples: int
    seed: int
    axes: tuple[Axis, ...]
    profile: str = "product"  # the ECU's calibration in every run (lcacc_ecu/profiles/)

    def variants(self) -> list[Variant]:
        """Grid x draws, in a fixed order; each validated as a scenario (SpecError if not)."""
        grid = [a for a in self.axes if a.kind == "values"]
        drawn = [a for a in self.axes if a.kind != "values"]
        rng = random.Random(self.seed)
        draws: list[dict[str, Any]] = [{}]
        if drawn:
            draws = [{a.path: _draw(rng, a) for a in drawn} for _ in range(self.samples)]
        out = []
        for point in itertools.product(*(a.spec for a in grid)):
            for draw in draws:
                values = {a.path: v for a, v in zip(grid, point, strict=True)} | draw
                out.append(self._variant({a.path: values[a.path] for a in self.axes}))
        return out

    def _variant(self, values: dict[str, Any]) -> Variant:
        data = copy.deepcopy(self.base_data)
        for i, axis in enumerate(self.axes):
            try:
                set_path(data, axis.path, values[axis.path])
            except KeyError as exc:
                raise SpecError(self.file, f"axes[{i}].path", exc.args[0]) from None
        data.pop("name", None)
        digest = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
        vid = f"v{digest[:10]}"
        data = {"name": vid, **data}
        try:
            scenario_from_dict(data, f"{self.file} variant {vid}")
        except ScenarioError as exc:
            where = ", ".join(f"{k} = {v!r}" for k, v in values.items())
            raise SpecError(self.file, "axes", f"the variant {where} is no valid scenario: "
                            f"{exc}") from None
        return Variant(vid, values, data)


def _draw(rng: random.Random, axis: Axis) -> Any:
    if axis.kind == "range":
        return rng.uniform(*axis.spec)
    return rng.choice(axis.spec)


def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``path`` (dotted; list entries by ``name`` or index) in TOML data; a missing last
    key or table is created (the scenario's validation rejects unknown ones)."""
    parts = path.split(".")
    node: Any = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        here = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            node_item = _list_entry(node, part, here)
            if last:
                raise KeyError(f"{path!r} ends at a list entry, not a value")
            node = node_item
            continue
        if not isinstance(node, dict):
            raise KeyError(f"{here!r}: {'.'.join(parts[:depth])!r} is a value, not a table")
        if last:
            node[part] = value
        else:
            node = node.setdefault(part, {})


def _list_entry(items: list[Any], key: str, here: str) -> Any:
    if key.isdigit():
        if int(key) < len(items):
            return items[int(key)]
        raise KeyError(f"{here!r}: only {len(items)} entries")
    for item in items:
        if isinstance(item, dict) and item.get("name") == key:
            return item
    names = [i.get("name") for i in items if isinstance(i, dict) and "name" in i]
    raise KeyError(f"{here!r}: no entry named {key!r} (names: {', '.join(map(str, names))})")


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _axis(t: Table) -> Axis:
    path = t.value("path", None)
    if not isinstance(path, str) or not path or any(not p for p in path.split(".")):
        raise t.error("path", f"must be a dotted path like 'host.speed_kmh' (got {path!r})")
    kinds = [k for k in AXIS_KINDS if t.has(k)]
    if len(kinds) != 1:
        raise t.error("", "needs exactly one of values = [...], range = [lo, hi], "
                      f"choice = [...] (got {', '.join(kinds) or 'none'})")
    kind = kinds[0]
    spec = t.value(kind)
    t.done()
    if not isinstance(spec, list) or not spec:
        raise t.error(kind, "must be a non-empty list")
    if kind == "range":
        if len(spec) != 2 or not all(_number(v) for v in spec) or not spec[0] < spec[1]:
            raise t.error("range", f"must be [lo, hi] numbers with lo < hi (got {spec!r})")
        spec = [float(v) for v in spec]
    return Axis(path, kind, tuple(spec))


def _base(file: Path, base: Any) -> dict[str, Any]:
    """The base scenario's TOML data (a built-in, or a file beside the spec), validated."""
    if not isinstance(base, str) or not base:
        raise SpecError(str(file), "base", "must be a built-in scenario name or a scenario file")
    ref: str | Path = base
    if base not in builtin_names():
        ref = file.parent / base
        if not ref.is_file():
            raise SpecError(str(file), "base", f"{base!r} is no built-in scenario and no file "
                            f"{ref} (built-ins: {', '.join(builtin_names())})")
    try:
        data, where = scenario_data(ref)
        scenario_from_dict(data, where)
    except ScenarioError as exc:
        raise SpecError(str(file), "base", f"{base!r} is no valid scenario: {exc}") from None
    return data


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a spec file; :class:`SpecError` names the file and the field."""
    file = Path(path)
    name = str(file)
    root = Table(read_toml(file, name, SpecError), "", name, SpecError)
    base = root.value("base", None)
    if base is None:
        raise root.error("base", "is required (a built-in scenario name or a file)")
    controllers = _controllers(root)
    profile = root.str_("profile", "product", PROFILES)
    samples = root.int_("samples", 0, ge=0)
    seed = root.int_("seed", 0, ge=0)
    if samples > MAX_SAMPLES:  # 1e8 ended in a MemoryError while the variants were drawn
        raise root.error("samples", f"must be at most {MAX_SAMPLES} (got {samples}): split a "
                         "larger space into several specs")
    axes = _axes(root, samples)
    root.str_("description", "")
    root.done()
    return SweepSpec(name, base, _base(file, base), controllers, samples, seed, axes, profile)


def _controllers(root: Table) -> tuple[str, ...]:
    controllers = root.value("controllers", ["lcacc"])
    if (not isinstance(controllers, list) or not controllers
            or any(c not in CONTROLLERS for c in controllers)
            or len(set(controllers)) != len(controllers)):
        raise root.error("controllers", f"must be a non-empty list of distinct "
                         f"{' / '.join(CONTROLLERS)} (got {controllers!r})")
    return tuple(controllers)


def _axes(root: Table, samples: int) -> tuple[Axis, ...]:
    """The [[axes]]: distinct paths; drawn axes need samples, samples need a drawn axis."""
    tables = root.tables("axes")
    axes = tuple(_axis(t) for t in tables)
    seen: set[str] = set()
    for t, a in zip(tables, axes, strict=True):
        if a.path in seen:
            raise t.error("path", f"{a.path!r} is already an axis")
        seen.add(a.path)
    drawn = [t for t, a in zip(tables, axes, strict=True) if a.kind != "values"]
    if drawn and samples == 0:
        raise drawn[0].error("", "a range/choice axis is drawn `samples` times: set "
                             "samples > 0 (or use values = [...])")
    if samples and not drawn:
        raise root.error("samples", "has no range/choice axis to draw")
    return axes
