"""A check as a person reads it: ``PASS min_speed_kmh: lowest speed 75.6 km/h (>= 60 km/h)``.

One owner for the wording of a check (a summary.json ``checks`` entry) in the terminal, the
battery table and report.html: what the value is, its unit, the side of the limit that passes,
figures rounded to three significant digits, and "not judged (why)" for a check that found
nothing to measure - never a PASS with no figure.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

MARKS = {"pass": "PASS", "fail": "FAIL", "not judged": "--  "}


def figure(value: float | None, unit: str = "") -> str:
    """``value`` to three significant digits, no trailing zeros, then its unit."""
    if value is None:
        return "none"
    if not math.isfinite(value):
        text = str(value)
    elif value == int(value) and abs(value) < 1e6:
        text = str(int(value))
    else:
        digits = min(6, max(0, 2 - math.floor(math.log10(abs(value)))))
        text = f"{round(value, digits):.{digits}f}"
        if "." in text:
            text = text.rstrip("0").rstrip(".")
        if float(text) == 0.0:
            text = text.lstrip("-")
    return f"{text} {unit}" if unit else text


def outcome(check: Mapping[str, Any]) -> str:
    """"pass", "fail" or "not judged"."""
    if not check["passed"]:
        return "fail"
    return "pass" if check.get("judged", True) else "not judged"


def limit_text(check: Mapping[str, Any]) -> str:
    """``>= 60 km/h``; "no limit" for a check that only needs the event (a lane change)."""
    if check.get("limit") is None:
        return "no limit"
    return f"{check.get('sense', '<=')} {figure(check['limit'], check.get('unit', ''))}"


def reading(check: Mapping[str, Any]) -> str:
    """The check without its mark: what was measured against what, or why nothing was."""
    what, unit = check.get("what", "value"), check.get("unit", "")
    value = f"{what} {figure(check['value'], unit)}"
    why = check.get("why") or ""
    if outcome(check) == "not judged":
        return f"not judged ({why})" + (f"; {value}" if check["value"] is not None else "")
    if check["value"] is None:
        return f"{why or 'no value'} ({what} {limit_text(check)})"
    return f"{value} ({limit_text(check)})"


def check_line(check: Mapping[str, Any]) -> str:
    """``PASS name: reading`` (FAIL, or ``--`` for not judged); a failure that knows when it
    happened ends ``, at T s`` (simulated time)."""
    at = check.get("at_s")
    when = f", at {figure(at, 's')}" if at is not None and not check["passed"] else ""
    return f"{MARKS[outcome(check)]} {check['name']}: {reading(check)}{when}"
