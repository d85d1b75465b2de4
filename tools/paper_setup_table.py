#!/usr/bin/env python3
"""The paper's S1/S2 set-up, literally: every initial condition and event time as a table -
the paper's words, our value read from the built-in scenario file, and why (issue 24 item 3).

The values are read from hil/scenario/builtin/s1.toml and s2.toml, so the table cannot drift
from what runs; the words and reasons are written here once.

    python tools/paper_setup_table.py                          # print the tables
    python tools/paper_setup_table.py --check docs/scenarios.md  # exit 1 if stale
    python tools/paper_setup_table.py --write docs/scenarios.md  # rewrite the region
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lcacc_ecu.can.table import replace_between
from lcacc_ecu.units import kmh

ROOT = Path(__file__).resolve().parents[1]
BUILTIN = ROOT / "hil" / "scenario" / "builtin"
BEGIN, END = "<!-- BEGIN PAPER SETUP -->", "<!-- END PAPER SETUP -->"
Doc = dict[str, Any]


def _vehicle(doc: Doc, name: str) -> Doc:
    return next(v for v in doc["vehicles"] if v["name"] == name)


def _events(doc: Doc, name: str) -> str:
    out = []
    for e in _vehicle(doc, name).get("events", []):
        if e["kind"] == "speed":
            out.append(f"at {e['at_s']:g} s to {e['speed_kmh']:g} km/h at {e['accel_mps2']:g} "
                       "m/s^2")
        elif e["kind"] == "brake":
            out.append(f"at {e['at_s']:g} s brakes at {e['decel_mps2']:g} m/s^2 for "
                       f"{e['duration_s']:g} s")
    return "; ".join(out) or "none"


def _place(doc: Doc, *names: str) -> str:
    def one(n: str) -> str:
        v = _vehicle(doc, n)
        return f"{n.title()} lane {v['lane']}, gap {v['gap_m']:g} m at {v['speed_kmh']:g} km/h"
    return ", ".join(one(n) for n in names)


def _brake_to(doc: Doc, name: str) -> str:
    """The speed a brake event ends at (km/h), from the file's numbers."""
    v = _vehicle(doc, name)
    e = next(e for e in v["events"] if e["kind"] == "brake")
    lost_kmh = kmh(e["decel_mps2"] * e["duration_s"])
    return f"{v['speed_kmh']:g} -> {v['speed_kmh'] - lost_kmh:g}"


def _driver(doc: Doc) -> str:
    lc = doc["driver"]["lane_change"]
    return (f"Lo below {lc['accel_threshold_mps2']:g} m/s^2 -> signal {lc['reaction_s']:g} s "
            f"later, steering {lc['steer_delay_s']:g} s after it, {lc['duration_s']:g} s "
            f"manoeuvre to the {lc['direction']}; waits on a warning, gives up after "
            f"{lc['give_up_s']:g} s")


Row = tuple[str, str, Callable[[Doc], str], str]
S1: list[Row] = [
    ("H", "H first cruises at 80 km/h", lambda d: f"lane {d['host']['lane']} (right) at "
     f"{d['host']['speed_kmh']:g} km/h", "as written; two lanes, H in the right one"),
    ("the driver's settings", "(not given)", lambda d: f"set speed "
     f"{d['driver']['set_speed_kmh']:g} km/h, time gap {d['driver']['time_gap_s']:g} s",
     "chosen: the cruise speed as set speed, a typical time gap"),
    ("Lo", "Lo is 40 m behind H", lambda d: _place(d, "lo"),
     "wrong as written: read as 40 m ahead (Lo is the leader by definition)"),
    ("Ld", "Ld is 30 m ahead of Lo", lambda d: _place(d, "ld"),
     "bumper to bumper: 40 + 4.5 (Lo's length) + 30 = 74.5 m"),
    ("Ro, Rd", "both Ro and Rd are 30 m behind Lo", lambda d: _place(d, "ro", "rd"),
     "wrong as written: read as 30 m behind H (behind Lo but ahead of H is no rear vehicle)"),
    ("their speeds", "all of the surrounding vehicles drive at the same speed as H",
     lambda d: ", ".join(f"{n.title()} {_vehicle(d, n)['speed_kmh']:g}"
                         for n in ("lo", "ld", "ro", "rd")) + " km/h", "as written"),
    ("Lo's change", "the speed of Lo changes to 70 km/h", lambda d: _events(d, "lo"),
     "time and rate not given: after 5 s of steady cruise, at 1 m/s^2"),
    ("the others' change", "the speeds of the other three vehicles change to 75 km/h",
     lambda d: "; ".join(f"{n.title()} {_events(d, n)}" for n in ("ld", "ro", "rd")),
     "as Lo's"),
    ("the driver", "When the driver realizes that the speed of Lo is reduced, he begins to "
     "change lane", _driver, "the paper's human; this driver model's timing is typical "
     "(lane changes take 4-7 s)"),
    ("window", "from the moment when Lo changes to 70 km/h to the moment 30 s after",
     lambda d: f"{_vehicle(d, 'lo')['events'][0]['at_s']:g}-{d['duration_s']:g} s "
     f"(`duration_s` = {d['duration_s']:g})", "as written"),
]
S2: list[Row] = [
    ("H", "H first cruises at 90 km/h", lambda d: f"lane {d['host']['lane']} (right) at "
     f"{d['host']['speed_kmh']:g} km/h; set speed {d['driver']['set_speed_kmh']:g} km/h, "
     f"time gap {d['driver']['time_gap_s']:g} s", "as written; set speed and time gap chosen"),
    ("Lo", "Lo being 35 m in front of H ... drive at 80 km/h", lambda d: _place(d, "lo"),
     "as written: H starts 10 km/h faster and first slows to follow Lo"),
    ("Ld", "Ld 1 m in front of H", lambda d: _place(d, "ld"),
     "taken literally, bumper to bumper in the next lane"),
    ("Ro, Rd", "the two rear vehicles are 40 m behind H and drive at 90 km/h",
     lambda d: _place(d, "ro", "rd"), "as written"),
    ("their first speeds", "(not given before 60 s)",
     lambda d: "; ".join(f"{n.title()} {_events(d, n).split(';')[0]}" for n in ("ro", "rd")),
     "wrong as written if kept at 90 km/h: a scripted Ro ran into H at 13.5 s while H "
     "followed Lo at 80; read: slow with the traffic from the start"),
    ("at 60 s", "the speed of Ld changes to 85 km/h, the speed of Ro changes to 70 km/h, and "
     "the speed of Rd changes to 75 km/h",
     lambda d: "; ".join(f"{n.title()} {_events(d, n).split('; ')[-1]}"
                         for n in ("ld", "ro", "rd")), "rate not given: 1 m/s^2"),
    ("Lo's brake", "After another 10 s, Lo begins to brake with a deceleration of 1.5 m/s^2 "
     "for 10 s and then resumes uniform driving",
     lambda d: f"{_events(d, 'lo')} ({_brake_to(d, 'lo')} km/h), then holds",
     "as written; 'uniform driving' read as holding the speed reached"),
    ("the driver", "When the driver detects that Lo has braked, he begins to change lane",
     _driver, "as in S1, with a longer give-up"),
    ("window", "from 10 s before the lane change [to] 20 s after",
     lambda d: f"the lane change starts near 72 s; `duration_s` = {d['duration_s']:g}",
     "covers 20 s after it"),
]


def table(name: str, rows: list[Row]) -> str:
    doc = tomllib.loads((BUILTIN / f"{name}.toml").read_text(encoding="utf-8"))
    lines = [f"**{name.upper()}** (`hil/scenario/builtin/{name}.toml`)", "",
             "| what | the paper's words | our value (from the file) | why |",
             "| --- | --- | --- | --- |"]
    for what, words, value, why in rows:
        lines.append(f"| {what} | \"{words}\" | {value(doc)} | {why} |")
    return "\n".join(lines)


def render() -> str:
    return table("s1", S1) + "\n\n" + table("s2", S2)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--check", type=Path, metavar="FILE")
    group.add_argument("--write", type=Path, metavar="FILE")
    args = ap.parse_args(argv)
    content = render()
    if args.check is None and args.write is None:
        print(content)
        return 0
    path = args.check or args.write
    text = path.read_text(encoding="utf-8")
    new = replace_between(text, BEGIN, END, content)
    if args.write is not None:
        path.write_text(new, encoding="utf-8")
        return 0
    if new != text:
        print(f"{path}: the paper set-up table is stale: python tools/paper_setup_table.py "
              f"--write {path}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
