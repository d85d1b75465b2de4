#!/usr/bin/env python3
"""Generate the tables of docs/algorithm.md: parameters (from params.describe()), fuzzy
membership functions and the fuzzy rule base (from lcacc_ecu.core.weights); and the plant's
vehicle parameters of docs/plant-vehicle.md (from hil.plant.vehicle.PlantVehicleParams).

    python tools/gen_param_table.py                          # print every table
    python tools/gen_param_table.py --check docs/algorithm.md  # exit 1 if a region is stale
    python tools/gen_param_table.py --write docs/algorithm.md  # rewrite the regions
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

from hil.plant.vehicle import PlantVehicleParams
from lcacc_ecu.core.params import Fuzzy, Params, describe
from lcacc_ecu.core.weights import membership_sets, rule_table_markdown


def _fmt(value: Any) -> str:
    if isinstance(value, tuple):
        return ", ".join(_fmt(v) for v in value)
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")  # a literal | would end the Markdown cell


def _rules(params: Params, dotted: str) -> dict[str, Any]:
    obj: Any = params
    *path, last = dotted.split(".")
    for part in path:
        obj = getattr(obj, part)
    return next(f for f in fields(obj) if f.name == last).metadata["rules"]


def _range(rules: dict[str, Any]) -> str:
    """``(0, 0.1]``-style accepted range of a parameter (a file's value outside it is an
    error naming the field), or its choices."""
    if rules.get("choices") is not None:
        return " / ".join(str(c) for c in rules["choices"])
    lo = ("(", rules["gt"]) if rules.get("gt") is not None else ("[", rules.get("ge"))
    hi = (")", rules["lt"]) if rules.get("lt") is not None else ("]", rules.get("le"))
    if lo[1] is None and hi[1] is None:
        return "-"
    left, low = ("(", "-inf") if lo[1] is None else (lo[0], _fmt(lo[1]))
    right, high = (")", "inf") if hi[1] is None else (hi[0], _fmt(hi[1]))
    return f"{left}{low}, {high}{right}"


def param_table(params: Params | None = None) -> str:
    """Every parameter: dotted name, default, accepted range, source, reason."""
    params = params or Params()
    lines = ["| parameter | value | range | source | reason |",
             "| --- | --- | --- | --- | --- |"]
    for name, value, source, reason in describe(params):
        lines.append(f"| `{name}` | {_fmt(value)} | {_cell(_range(_rules(params, name)))} | "
                     f"{source} | {_cell(reason)} |")
    return "\n".join(lines)


def plant_vehicle_table() -> str:
    """Every PlantVehicleParams field: value, the ECU's calibration of the same name, source,
    reason (the engine map as its size: its values are in hil/plant/powertrain.py)."""
    plant, ecu = PlantVehicleParams(), Params().vehicle
    ecu_names = {f.name for f in fields(ecu)}
    lines = ["| parameter | plant | ECU | source | reason |", "| --- | --- | --- | --- | --- |"]
    for f in fields(plant):
        value = getattr(plant, f.name)
        nested = isinstance(value, tuple) and value and isinstance(value[0], tuple)
        shown = (f"{len(value)} x {len(value[0])} table" if nested
                 else _fmt(value))
        ecu_value = _fmt(getattr(ecu, f.name)) if f.name in ecu_names else "-"
        lines.append(f"| `{f.name}` | {shown} | {ecu_value} | {f.metadata['source']} | "
                     f"{_cell(f.metadata['reason'])} |")
    return "\n".join(lines)


def membership_table(p: Fuzzy | None = None) -> str:
    """The input membership functions with their breakpoints (trapezoids a, b, c, d)."""
    p = p or Fuzzy()
    titles = {
        "phase": "phase (lane progress, 0..1)",
        "gap": f"gap Lo-H (m, clipped to 0..{p.gap_far_m:g})",
        "rel": f"s_ld - s_lo (m, clipped to +-{2 * p.rel_close_m:g})",
    }
    lines = ["| input | set | a | b | c | d |", "| --- | --- | --- | --- | --- | --- |"]
    for var, sets in membership_sets(p).items():
        for label, pts in sets:
            lines.append(f"| {titles[var]} | {label} | " + " | ".join(f"{x:g}" for x in pts)
                         + " |")
    return "\n".join(lines)


REGIONS: dict[str, Callable[[], str]] = {
    "PARAM TABLE": param_table,
    "MEMBERSHIP TABLE": membership_table,
    "RULE TABLE": rule_table_markdown,
    "PLANT VEHICLE TABLE": plant_vehicle_table,
}


def _pattern(name: str) -> re.Pattern[str]:
    return re.compile(rf"(<!-- BEGIN {name} -->\n)(.*?)(<!-- END {name} -->)", re.S)


def render(text: str) -> str:
    """``text`` with every generated region it has replaced by the current table."""
    found = [name for name in REGIONS if _pattern(name).search(text)]
    if not found:
        raise ValueError(f"no region markers found (known: {', '.join(REGIONS)})")
    for name in found:
        pat = _pattern(name)
        table = REGIONS[name]()
        text = pat.sub(lambda m, t=table: m.group(1) + t + "\n" + m.group(3), text)
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--check", metavar="FILE", help="exit 1 if FILE's tables are stale")
    group.add_argument("--write", metavar="FILE", help="rewrite FILE's table regions")
    args = parser.parse_args(argv)
    if args.check:
        text = Path(args.check).read_text(encoding="utf-8")
        if render(text) == text:
            return 0
        print(f"{args.check}: tables out of date; run python tools/gen_param_table.py "
              f"--write {args.check}", file=sys.stderr)
        return 1
    if args.write:
        path = Path(args.write)
        path.write_text(render(path.read_text(encoding="utf-8")), encoding="utf-8")
        return 0
    for name, make in REGIONS.items():
        print(f"## {name.lower()}\n\n{make()}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
