"""``report.md`` of a comparison: the claim table, the run facts, the figures, the commands.

Pure rendering: ``comparison.json``'s dict in, markdown text out, so a stored run renders
the same report without running anything.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from hil.analysis.claims import MAGNITUDE_TOLERANCE

HOLDS = {True: "yes", False: "**no**", None: "n/a"}


def fmt_value(value: Any) -> str:
    """A claim value for a table cell: numbers as given, None as 'not in window'."""
    if value is None:
        return "not in window"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def md_cell(text: str) -> str:
    """``text`` safe inside a Markdown table cell (a literal | would end the cell)."""
    return text.replace("|", "\\|")


def verdict(c: Mapping[str, Any]) -> str:
    """The holds cell: yes / **no** / n/a, or "undecidable" for a row that cannot differ."""
    if not c.get("decidable", True):
        return "undecidable"
    return HOLDS.get(c["holds"], str(c["holds"]))


def claims_table(claims: Sequence[Mapping[str, Any]]) -> str:
    """The markdown table with a row per claim: paper, LCACC, ACC, direction, magnitude ratio,
    holds and why."""
    lines = ["| claim | paper | LCACC | ACC | direction | ratio | holds | why |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in claims:
        ratio = c.get("magnitude_ratio")
        shown = "" if ratio is None else f"{ratio:g}"
        lines.append(
            f"| {md_cell(c['claim'])} | {md_cell(str(c['paper']))} | "
            f"{md_cell(fmt_value(c['lcacc']))} | {md_cell(fmt_value(c['acc']))} | "
            f"{HOLDS.get(c.get('direction_holds'), '?')} | {shown} | {verdict(c)}"
            f" | {md_cell(c.get('why') or '')} |"
        )
    return "\n".join(lines)


def tally(claims: Sequence[Mapping[str, Any]]) -> tuple[int, int, int]:
    """(held, counted, undecidable): counted rows are decidable with a verdict."""
    counted = [c for c in claims if c.get("decidable", True) and c["holds"] is not None]
    undecidable = sum(1 for c in claims if not c.get("decidable", True))
    return sum(1 for c in counted if c["holds"]), len(counted), undecidable


def _runs_table(runs: Mapping[str, Mapping[str, Any]],
                reports: Mapping[str, str] | None = None) -> str:
    """One row per run; the run's name links its report.html where it has one."""
    lines = ["| run | completed | checks passed | simulated (s) | wall (s) | lane change "
             "start (s) | modes |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, s in runs.items():
        link = (reports or {}).get(name)
        checks = s.get("checks", [])
        passed = sum(1 for c in checks if c.get("passed"))
        modes = "->".join(m[1] for m in s.get("modes", []))
        lc = (s.get("lane_change") or {}).get("start_s")
        shown = f"[{name}]({link})" if link else name
        lines.append(f"| {shown} | {s.get('completed')} | {passed}/{len(checks)} | "
                     f"{s.get('sim_time_s')} | {s.get('wall_time_s')} | {fmt_value(lc)} | "
                     f"{modes} |")
    return "\n".join(lines)


def render_report(comparison: Mapping[str, Any], figures: Sequence[str],
                  commands: Sequence[str], notes: Sequence[str] = ()) -> str:
    """The whole report; ``figures`` are paths relative to the report's folder."""
    sc = comparison["scenario"]
    claims = comparison["claims"]
    held, counted, undecidable = tally(claims)
    lo, hi = MAGNITUDE_TOLERANCE
    parts = [
        f"# {sc}: LCACC vs conventional ACC",
        "",
        f"Claims of the paper (spec section 9) that hold here: **{held} of {counted}** "
        f"counted ({undecidable} undecidable by construction, not counted). *direction*: "
        "the paper's direction (LCACC earlier / smaller / higher than ACC); *ratio*: our "
        "LCACC-vs-ACC difference over the paper's; *holds* needs the direction and, where "
        f"the paper gives a number, a ratio from {lo:g} to {hi:g}. ECU profile: "
        f"{comparison.get('profile') or 'not recorded'}; rear traffic: "
        f"{comparison.get('rear_traffic') or 'not recorded'}. Definitions: "
        "`hil/analysis/metrics.py`, `hil/analysis/claims.py`, docs/compare.md.",
        "",
        claims_table(claims),
        "",
        "## Runs",
        "",
        _runs_table(comparison.get("runs", {}), comparison.get("reports")),
    ]
    if notes:
        parts += ["", "## Notes", "", *[f"- {n}" for n in notes]]
    if figures:
        parts += ["", "## Figures", ""]
        parts += [f"![{f}]({f})" for f in figures]
    parts += ["", "## Produced by", "", "```", *commands, "```", ""]
    return "\n".join(parts)
