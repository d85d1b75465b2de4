"""Figures of the comparison, LCACC and ACC on the same axes (matplotlib, Agg, headless).

Three PNGs per scenario, each with the paper's window shaded and the lane-change start
marked: ``motion.png`` (speed, acceleration), ``tracking.png`` (distance error and relative
speed to Lo and Ld with the driver's desired range shaded), ``safety_modes.png`` (gaps to Ro
and Rd against their eq. 11 safe distances and the lane-change warning's eq. 1 MSS; mode and
the effective weights the MPC's tracking cost carried,
:func:`hil.analysis.metrics.effective_weights`).

The paper's quantitative statements are drawn on them: its numbers as levels in each run's
colour (S1's peak accelerations 0.4 / 0.9 m/s^2, S2's minimum speeds 58 / 55 km/h), and each
claim of that figure as a caption line, the paper's words beside our two values and whether
it holds (``hil.analysis.claims``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from hil.analysis.metrics import RunAnalysis
from lcacc_ecu.core.params import Mss
from lcacc_ecu.core.warning import mss_rd, mss_ro
from lcacc_ecu.units import kmh

STYLE: dict[str, dict[str, Any]] = {"lcacc": {"color": "tab:blue", "label": "LCACC"},
         "acc": {"color": "tab:orange", "label": "ACC"}}
MODE_LEVELS = {"OFF": 0, "FAULT": 0, "CC": 1, "ACC": 2, "LCACC": 3}
DPI = 90
#: The paper's numbers, drawn as levels: (scenario, axis) -> (value, run, label)
PAPER_LEVELS = {
    ("s1", "accel"): ((0.4, "lcacc", "paper: peak 0.4 (LCACC)"),
                      (0.9, "acc", "paper: peak 0.9 (ACC)")),
    ("s2", "speed"): ((58.0, "lcacc", "paper: minimum 58 (LCACC)"),
                      (55.0, "acc", "paper: minimum 55 (ACC)")),
}
Claims = Sequence[dict]


def _paper_levels(ax: Axes, scenario: str, axis: str, runs: dict[str, RunAnalysis]) -> None:
    lo, hi = _xlim(runs["lcacc"])
    for value, run, label in PAPER_LEVELS.get((scenario, axis), ()):
        ax.hlines(value, lo, hi, colors=STYLE[run]["color"], linestyles="dashdot", lw=0.9,
                  label=label)


def figure_of(claim: str) -> str:
    """Which figure a claim row belongs on: tracking (H-Lo, H-Ld), safety (rear gaps, modes),
    else motion."""
    if claim.startswith(("H-Ld", "H-Lo")):
        return "tracking"
    if claim.startswith(("Gap to", "Mode sequence")):
        return "safety"
    return "motion"


def _caption(fig, claims: Claims, kind: str) -> float:
    """The figure's claims as lines under it; returns the bottom margin they need (0-1)."""
    rows = [c for c in claims if figure_of(c["claim"]) == kind]
    if not rows:
        return 0.0

    def show(v) -> str:
        return "not in window" if v is None else f"{v:g}" if isinstance(v, float) else str(v)

    verdict = {True: "holds", False: "does not hold", None: "not counted"}
    lines = [f"{c['claim']}: paper {c['paper']}; here LCACC {show(c['lcacc'])}, ACC "
             f"{show(c['acc'])} ({verdict[c['holds']]})" for c in rows]
    fig.text(0.01, 0.01, "\n".join(lines), fontsize=6.5, va="bottom", ha="left",
             family="monospace", wrap=True)
    return min(0.45, 0.03 + 0.022 * len(lines))


def _frame(ax: Axes, runs: dict[str, RunAnalysis]) -> None:
    ref = runs["lcacc"]
    ax.set_xlim(*_xlim(ref))
    if ref.t_lc_s is not None:
        ax.axvline(ref.t_lc_s, color="grey", ls="--", lw=0.8)
    ax.axvline(ref.t_trigger_s, color="grey", ls=":", lw=0.8)
    ax.grid(alpha=0.3)


def _xlim(a: RunAnalysis) -> tuple[float, float]:
    """The paper's window plus 2 s of context before it."""
    return max(float(a.t[0]), a.window[0] - 2.0), a.window[1]


def _each(ax: Axes, runs: dict[str, RunAnalysis], get, **kw: Any) -> None:
    for name, a in runs.items():
        ax.plot(a.t, get(a), lw=1.2, **STYLE[name], **kw)


def _title(fig, scenario: str, what: str) -> None:
    fig.suptitle(f"{scenario}: {what}  (dotted: trigger, dashed: lane-change start)",
                 fontsize=10)


def motion_figure(scenario: str, runs: dict[str, RunAnalysis], path: Path,
                  claims: Claims = ()) -> Path:
    """Speed (km/h) and acceleration (smoothed, m/s^2) of H, with the paper's numbers."""
    fig, (ax_v, ax_a) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    _each(ax_v, runs, lambda a: kmh(a.v_h))
    _paper_levels(ax_v, scenario, "speed", runs)
    ax_v.set_ylabel("speed (km/h)")
    _each(ax_a, runs, lambda a: a.a_smooth)
    _paper_levels(ax_a, scenario, "accel", runs)
    ax_a.set_ylabel("acceleration (m/s$^2$)\n0.5 s mean")
    ax_a.set_xlabel("time (s)")
    for ax in (ax_v, ax_a):
        _frame(ax, runs)
        ax.legend(loc="best", fontsize=7)
    _title(fig, scenario, "host speed and acceleration")
    return _save(fig, path, _caption(fig, list(claims), "motion"))


def tracking_figure(scenario: str, runs: dict[str, RunAnalysis], path: Path,
                    claims: Claims = ()) -> Path:
    """Distance error and relative speed to Lo and Ld, the desired ranges shaded."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    ref = runs["lcacc"]
    for col, role in enumerate(("lo", "ld")):
        name = role.capitalize()
        ax_d, ax_v = axes[0, col], axes[1, col]
        ax_d.axhspan(*ref.dd_range, color="green", alpha=0.1, label="desired range")
        ax_v.axhspan(*ref.dv_range, color="green", alpha=0.1, label="desired range")
        _each(ax_d, runs, lambda a, r=role: a.dd[r])
        _each(ax_v, runs, lambda a, r=role: a.dv[r])
        ax_d.set_ylabel(f"H-{name} distance error (m)")
        ax_v.set_ylabel(f"H-{name} rel. speed $v_h - v_l$ (m/s)")
        ax_v.set_xlabel("time (s)")
        for ax in (ax_d, ax_v):
            _frame(ax, runs)
            _clip_y(ax, runs, role, ax is ax_d)
    axes[0, 0].legend(loc="best", fontsize=8)
    _title(fig, scenario, "tracking of Lo and Ld (vehicles as named at the lane change)")
    return _save(fig, path, _caption(fig, list(claims), "tracking"))


def _clip_y(ax: Axes, runs: dict[str, RunAnalysis], role: str, distance: bool) -> None:
    """Keep the desired range readable when an error runs far off (clip at 3 range widths)."""
    a = runs["lcacc"]
    lo, hi = a.dd_range if distance else a.dv_range
    width = hi - lo
    values = np.concatenate([(r.dd if distance else r.dv)[role] for r in runs.values()])
    values = values[np.isfinite(values)]
    if values.size:
        ax.set_ylim(max(values.min(), lo - 3 * width) - 0.05 * width,
                    min(values.max(), hi + 3 * width) + 0.05 * width)


def lane_change_mss(a: RunAnalysis, role: str, mss: Mss) -> np.ndarray:
    """The lane-change warning's eq. 1 requirement for a rear vehicle (``mss.tau_ro/rd``:
    1.0 s), beside eq. 11's Table II cut-in THW/TTC that the MPC keeps (the paper states
    both; docs/compare.md says which does what)."""
    v_x = a.roles[role].v_mps
    if role == "ro":
        return np.array([mss_ro(float(v), mss) for v in v_x])
    return np.array([mss_rd(float(h), float(v), mss) for h, v in zip(a.v_h, v_x, strict=True)])


def safety_modes_figure(scenario: str, runs: dict[str, RunAnalysis], path: Path,
                        claims: Claims = (), mss: Mss | None = None) -> Path:
    """Gaps to Ro and Rd vs eq. 11 safe distances (and the warning's eq. 1 MSS); mode and
    the car-following weights."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    for col, role in enumerate(("ro", "rd")):
        ax = axes[0, col]
        for name, a in runs.items():
            ax.plot(a.t, a.roles[role].gap_m, lw=1.2, **STYLE[name])
            ax.plot(a.t, a.safe[role], lw=0.9, ls="--", color=STYLE[name]["color"],
                    label=f"{STYLE[name]['label']} safe distance (eq. 11)")
        if mss is not None:
            a = runs["lcacc"]
            ax.plot(a.t, lane_change_mss(a, role, mss), lw=0.9, ls=":", color="black",
                    label="LCACC lane-change MSS (eq. 1, tau 1.0 s)")
        ax.set_ylabel(f"gap {role.capitalize()}-H (m)")
        _frame(ax, runs)
    axes[0, 0].legend(loc="best", fontsize=7)
    ax_m = axes[1, 0]
    for name, a in runs.items():  # ACC drawn 0.08 lower so equal modes stay visible
        level = np.array([MODE_LEVELS.get(x, 0) for x in a.modes], dtype=float)
        ax_m.plot(a.t, level - (0.08 if name == "acc" else 0.0), lw=1.2,
                  drawstyle="steps-post", **STYLE[name])
    ax_m.set_yticks(list(range(4)), ["OFF", "CC", "ACC", "LCACC"])
    ax_m.set_ylabel("ECU mode")
    ax_w = axes[1, 1]
    for name, a in runs.items():
        w = a.weights_eff
        ax_w.plot(a.t, w["lo"], lw=1.2, **STYLE[name])
        ax_w.plot(a.t, w["ld"], lw=1.2, ls="--", color=STYLE[name]["color"])
        ax_w.plot(a.t, w["cc"], lw=0.9, ls=":", color=STYLE[name]["color"])
    ax_w.set_ylabel("effective MPC weights: $\\lambda_{lo}$ solid,\n$\\lambda_{ld}$ dashed, "
                    "$\\lambda_{cc}$ dotted")
    ax_w.set_ylim(-0.05, 1.05)
    for ax in (ax_m, ax_w):
        ax.set_xlabel("time (s)")
        _frame(ax, runs)
    _title(fig, scenario, "rear safety, modes and car-following weights")
    return _save(fig, path, _caption(fig, list(claims), "safety"))


def _save(fig, path: Path, bottom: float = 0.0) -> Path:
    fig.tight_layout(rect=(0.0, bottom, 1.0, 0.96))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_figures(scenario: str, runs: dict[str, RunAnalysis], out_dir: Path,
                  claims: Claims = (), mss: Mss | None = None) -> list[Path]:
    """All figures of one comparison into ``out_dir``, the claims (``evaluate_claims``'s
    rows) as captions; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        motion_figure(scenario, runs, out_dir / "motion.png", claims),
        tracking_figure(scenario, runs, out_dir / "tracking.png", claims),
        safety_modes_figure(scenario, runs, out_dir / "safety_modes.png", claims, mss),
    ]
