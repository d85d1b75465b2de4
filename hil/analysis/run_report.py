"""report.html: one run for a person, self-contained (inline SVG, no scripts), opens offline.

The verdict table in words (:mod:`hil.judge.verdict`: value, unit, the passing side, why a
check judged nothing), and the run drawn: speeds, the gaps to the four roles against the
distances they are held to, the acceleration against ISO 15622's envelope, and the mode,
warning, takeover and lane-change bands. Every failed check that knows when it failed is a
numbered red line on every plot and the same number in the table.

Everything from a file (scenario name and description, check names) is HTML-escaped: a
scenario file is input, and input is hostile.
"""

from __future__ import annotations

import html
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from hil.analysis.metrics import leader_safe_distance, rear_safe_distance
from hil.judge.drive import speed_limit
from hil.judge.verdict import figure, limit_text, outcome
from hil.trace import number, text
from lcacc_ecu.core.params import Params
from lcacc_ecu.fsutil import write_text_atomic
from lcacc_ecu.units import kmh

REPORT_FILE = "report.html"
ROLE_JUMP_M, ROLE_JUMP_KMH = 3.0, 3.0  # in one step: another vehicle took the role
MAX_POINTS = 4000  # per line: a long real-time run is thinned for the picture, never the data
MODE_COLORS = {"OFF": "#d9d9d9", "CC": "#9ecae1", "ACC": "#4292c6", "LCACC": "#08519c",
               "FAULT": "#e6550d", "NONE": "#ffffff"}
ROLES = (("lo", "Lo", "tab:blue"), ("ld", "Ld", "tab:green"), ("ro", "Ro", "tab:purple"),
         ("rd", "Rd", "tab:brown"))
CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 1.5em auto; max-width: 1100px;
       color: #222; padding: 0 1em; }
h1 { font-size: 1.4em; margin-bottom: 0.2em; } .sub { color: #555; margin-top: 0; }
.verdict { display: inline-block; padding: 0.15em 0.6em; border-radius: 4px; color: #fff;
           font-weight: 600; } .passed { background: #2a7d2e; } .failed { background: #b42318; }
table { border-collapse: collapse; width: 100%; margin: 0.8em 0 1.5em; }
th, td { border-bottom: 1px solid #ddd; padding: 0.3em 0.5em; text-align: left;
         vertical-align: top; }
th { background: #f4f4f4; } td.num { text-align: right; white-space: nowrap; }
tr.fail td { background: #fdecea; } tr.skip td { color: #777; }
.mark { font-weight: 700; } .pass .mark { color: #2a7d2e; } .fail .mark { color: #b42318; }
dl { display: grid; grid-template-columns: max-content 1fr; gap: 0.2em 1em; }
dt { color: #555; } dd { margin: 0; } svg { max-width: 100%; height: auto; }
"""


def _col(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    return np.array([number(r, key) for r in rows], dtype=float)


def _broken(x: np.ndarray, jump: float) -> np.ndarray:
    """``x`` with a gap where it jumps by more than ``jump`` in one step: a role that passes
    to another vehicle (a lane change relabels Lo, Ld, Ro, Rd) is not drawn as a wall."""
    out = x.copy()
    if len(x) > 1:
        out[1:][np.abs(np.diff(x)) > jump] = np.nan
    return out


def _thin(n: int) -> slice:
    return slice(None, None, max(1, math.ceil(n / MAX_POINTS)))


def _safe_distance(rows: Sequence[Mapping[str, Any]], role: str, params: Params) -> np.ndarray:
    """Eq. 11 with the run's THW/TTC (:mod:`hil.analysis.metrics`): what ``min_gap_ge_safe``
    holds the gap to, where the role exists."""
    s = params.safety
    thw, ttc = getattr(s, f"thw_{role}"), getattr(s, f"ttc_{role}")
    v_h, v_x = _col(rows, "v_host_mps"), _col(rows, f"v_{role}_mps")
    safe = (leader_safe_distance(v_h, v_x, thw, ttc) if role in ("lo", "ld")
            else rear_safe_distance(v_x, v_h, thw, ttc))
    return np.where(np.isfinite(_col(rows, f"gap_{role}_m")), safe, np.nan)


def _spans(t: np.ndarray, labels: Sequence[str]) -> list[tuple[float, float, str]]:
    """(start, width, label) for each run of equal labels."""
    out: list[tuple[float, float, str]] = []
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.05
    start = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            out.append((float(t[start]), float(t[i - 1] - t[start]) + dt, labels[start]))
            start = i
    return out


def _plot_speeds(ax: Axes, t: np.ndarray, rows, keep: slice) -> None:
    ax.plot(t[keep], kmh(_col(rows, "v_host_mps"))[keep], color="black", lw=1.4, label="H")
    for role, name, color in ROLES[:2]:
        v = _broken(kmh(_col(rows, f"v_{role}_mps")), ROLE_JUMP_KMH)
        if np.isfinite(v).any():
            ax.plot(t[keep], v[keep], color=color, lw=1.0, label=name)
    ax.plot(t[keep], kmh(_col(rows, "set_speed_mps"))[keep], color="grey", ls="--", lw=0.9,
            label="set speed")
    ax.set_ylabel("speed (km/h)")


def _plot_gaps(ax: Axes, t: np.ndarray, rows, keep: slice, roles, params: Params,
               target: bool) -> None:
    drawn = False
    for role, name, color in roles:
        gap = _col(rows, f"gap_{role}_m")
        if not np.isfinite(gap).any():
            continue
        drawn = True
        ax.plot(t[keep], _broken(gap, ROLE_JUMP_M)[keep], color=color, lw=1.3,
                label=f"gap {name}")
        safe = _broken(_safe_distance(rows, role, params), ROLE_JUMP_M)
        ax.plot(t[keep], safe[keep], color=color, lw=0.9, ls=":",
                label=f"{name} eq. 11 safe distance")
    if target:  # the ECU's own target: its effective time gap x v
        d_des = _col(rows, "time_gap_eff_s") * _col(rows, "v_host_mps")
        d_des = np.where(np.isfinite(_col(rows, "gap_lo_m")), d_des, np.nan)
        ax.plot(t[keep], d_des[keep], color="tab:blue", lw=0.9, ls="--",
                label="Lo target (time gap x v)")
    ax.set_ylabel("front gaps (m)" if target else "rear gaps (m)")
    if not drawn:
        names = " or ".join(name for _, name, _ in roles)
        ax.text(0.5, 0.5, f"no {names} in this run", transform=ax.transAxes, ha="center",
                va="center", color="grey")


def _plot_accel(ax: Axes, t: np.ndarray, rows, keep: slice) -> None:
    v = _col(rows, "v_host_mps")
    ax.plot(t[keep], _col(rows, "a_des_mps2")[keep], color="tab:red", lw=1.0,
            label="a_des (command)")
    ax.plot(t[keep], _col(rows, "a_host_mps2")[keep], color="black", lw=1.0, label="a (host)")
    decel = np.array([speed_limit(x, 5.0, 3.5) for x in v])
    accel = np.array([speed_limit(x, 4.0, 2.0) for x in v])
    ax.plot(t[keep], -decel[keep], color="grey", lw=0.9, ls="--",
            label="ISO 15622 limits (2 s mean)")
    ax.plot(t[keep], accel[keep], color="grey", lw=0.9, ls="--")
    ax.set_ylabel("acceleration (m/s$^2$)")


def _plot_bands(ax: Axes, t: np.ndarray, rows) -> None:
    lanes = {"mode": 3.0, "warning": 2.0, "takeover": 1.0, "lane change": 0.0}
    for start, width, mode in _spans(t, [text(r, "mode") for r in rows]):
        ax.broken_barh([(start, width)], (2.6 + 0.5, 0.8),
                       color=MODE_COLORS.get(mode, "#ffffff"))
        if width > 0.06 * (t[-1] - t[0] + 1e-9):
            ax.text(start + width / 2, 3.5, mode, ha="center", va="center", fontsize=7,
                    color="white" if mode in ("ACC", "LCACC", "FAULT") else "black")
    for key, y, color in (("warning", 2.0, "#fdae6b"), ("takeover", 1.0, "#e6550d")):
        on = [str(int(number(r, key))) for r in rows]
        for start, width, v in _spans(t, on):
            if v != "0":
                ax.broken_barh([(start, width)], (y - 0.4 + 0.5, 0.8), color=color)
    phases = [text(r, "lc_phase") for r in rows]
    for start, width, phase in _spans(t, phases):
        if phase not in ("none", "done"):
            ax.broken_barh([(start, width)], (0.1, 0.8), color="#74c476")
            ax.text(start + width / 2, 0.5, phase, ha="center", va="center", fontsize=7)
    ax.set_yticks([y + 0.5 for y in lanes.values()], list(lanes))
    ax.set_ylim(0, 4.2)
    ax.set_xlabel("time (s)")


def run_figure(rows: Sequence[Mapping[str, Any]], params: Params,
               failures: Sequence[tuple[int, float]]) -> str:
    """The run as one SVG (text), failures ``(number, t)`` marked on every axis."""
    t = _col(rows, "t_s")
    keep = _thin(len(t))
    fig = Figure(figsize=(11, 12))  # no pyplot: no global figure state, no GUI backend
    axes = fig.subplots(5, 1, sharex=True, gridspec_kw={"height_ratios": [1, 1.1, 0.8, 1, 0.7]})
    _plot_speeds(axes[0], t, rows, keep)
    _plot_gaps(axes[1], t, rows, keep, ROLES[:2], params, target=True)
    _plot_gaps(axes[2], t, rows, keep, ROLES[2:], params, target=False)
    _plot_accel(axes[3], t, rows, keep)
    _plot_bands(axes[4], t, rows)
    for ax in axes[:4]:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize=7, ncol=3, framealpha=0.8)
    for label, at in failures:
        for ax in axes:
            ax.axvline(at, color="#b42318", lw=1.0)
        axes[0].annotate(f"[{label}]", (at, 1.0), xycoords=("data", "axes fraction"),
                         xytext=(2, 2), textcoords="offset points", color="#b42318",
                         fontsize=8, fontweight="bold")
    axes[-1].set_xlim(float(t[0]), float(t[-1]) if len(t) > 1 else float(t[0]) + 1.0)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.98, bottom=0.05, hspace=0.12)
    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # text as text: small and fast
        fig.savefig(buf, format="svg")
    text = buf.getvalue()
    return text[text.index("<svg"):]  # drop the XML prolog and doctype: inline in HTML


def _check_rows(checks: Sequence[Mapping[str, Any]]) -> tuple[str, list[tuple[int, float]]]:
    """The verdict table's body and the numbered failures that have a time."""
    out: list[str] = []
    failures: list[tuple[int, float]] = []
    for c in checks:
        state = outcome(c)
        mark = {"pass": "PASS", "fail": "FAIL", "not judged": "not judged"}[state]
        at = c.get("at_s")
        number = ""
        if state == "fail" and at is not None:
            failures.append((len(failures) + 1, float(at)))
            number = f"[{len(failures)}] "
        if state == "not judged" or c.get("value") is None:
            measured = html.escape(c.get("why") or "no value")
        else:
            measured = html.escape(figure(c["value"], c.get("unit", "")))
        when = f"{number}{figure(at, 's')}" if state == "fail" and at is not None else ""
        css = {"pass": "pass", "fail": "fail", "not judged": "skip"}[state]
        out.append(f'<tr class="{css}"><td class="mark">{mark}</td>'
                   f"<td>{html.escape(c['name'])}</td>"
                   f"<td>{html.escape(c.get('what', 'value'))}</td>"
                   f'<td class="num">{measured}</td>'
                   f'<td class="num">{html.escape(limit_text(c))}</td>'
                   f'<td class="num">{html.escape(when)}</td></tr>')
    return "\n".join(out), failures


def render(summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], params: Params,
           description: str = "") -> str:
    """The whole page."""
    e = html.escape
    body, failures = _check_rows(summary.get("checks", []))
    passed = bool(summary.get("passed"))
    who = ("external ECU" if summary.get("ecu") == "external"
           else summary.get("controller") or "?")
    facts = [("scenario", summary.get("scenario")), ("driven by", who),
             ("profile", summary.get("profile")), ("clock", summary.get("clock")),
             ("bus", f"{summary.get('interface')} {summary.get('channel') or ''}"),
             ("simulated", f"{summary.get('sim_time_s')} s in {summary.get('wall_time_s')} s "
                           f"({summary.get('realtime_factor')}x real time)"),
             ("completed", summary.get("completed"))]
    if summary.get("error"):
        facts.append(("error", summary["error"]))
    ident = (summary.get("device") or {}).get("identification")
    if ident is not None:
        said = ", ".join(f"{k} {ident[k]}" for k in ("vin", "software_version", "serial")
                         if ident.get(k)) or "nothing over UDS"
        facts.append(("device", said))
    dl = "\n".join(f"<dt>{e(str(k))}</dt><dd>{e(str(v))}</dd>" for k, v in facts)
    picture = (run_figure(rows, params, failures) if rows
               else "<p>No trace rows: nothing to draw.</p>")
    n_fail = sum(1 for c in summary.get("checks", []) if outcome(c) == "fail")
    n_skip = sum(1 for c in summary.get("checks", []) if outcome(c) == "not judged")
    verdict = "PASSED" if passed else "FAILED"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{e(str(summary.get('scenario')))}: {verdict}</title>
<style>{CSS}</style></head><body>
<h1>{e(str(summary.get('scenario')))}
<span class="verdict {'passed' if passed else 'failed'}">{verdict}</span></h1>
<p class="sub">{e(description)}</p>
<dl>{dl}</dl>
<h2>Checks</h2>
<p>{len(summary.get('checks', []))} checks: {n_fail} failed, {n_skip} not judged (nothing to
measure: the reason is given). "Limit" is the side of it that passes; a failed check that knows
when it failed has its time and a numbered red line in the plots.</p>
<table><thead><tr><th></th><th>check</th><th>what is measured</th><th>value</th>
<th>limit</th><th>failed at</th></tr></thead><tbody>
{body}
</tbody></table>
<h2>The run</h2>
<p>Speeds; the gaps to the vehicles ahead (Lo, Ld) and behind (Ro, Rd), each dotted line the
paper's eq. 11 safe distance with this run's THW/TTC, dashed the ECU's own target to Lo; the
commanded and the measured acceleration against ISO 15622's limits for the 2 s mean; the
mode, warning, takeover and lane-change bands.</p>
{picture}
<p class="sub">Beside this page: trace.csv (every step), summary.json (this verdict and the
run's statistics) and, for a run on a bus, bus.blf (every frame).</p>
</body></html>
"""


def write_report(folder: Path, summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]],
                 params: Params, description: str = "") -> Path:
    """``folder/report.html`` (replaced atomically); returns its path."""
    path = folder / REPORT_FILE
    write_text_atomic(path, render(summary, rows, params, description), durable=False)
    return path
