"""Figures of the comparison, LCACC and ACC on the same axes (matplotlib, Agg, headless).

Three PNGs per scenario, each with the paper's window shaded and the lane-change start
marked: ``motion.png`` (speed, acceleration), ``tracking.png`` (distance error and relative
speed to Lo and Ld with the driver's desired range shaded), ``safety_modes.png`` (gaps to Ro
and Rd against their eq. 11 safe distances; mode and the effective weights the MPC's tracking
cost carried, :func:`hil.analysis.metrics.effective_weights`).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from hil.analysis.metrics import RunAnalysis
from lcacc_ecu.units import kmh

STYLE = {"lcacc": {"color": "tab:blue", "label": "LCACC"},
         "acc": {"color": "tab:orange", "label": "ACC"}}
MODE_LEVELS = {"OFF": 0, "FAULT": 0, "CC": 1, "ACC": 2, "LCACC": 3}
DPI = 90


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


def _each(ax: Axes, runs: dict[str, RunAnalysis], get, **kw) -> None:
    for name, a in runs.items():
        ax.plot(a.t, get(a), lw=1.2, **STYLE[name], **kw)


def _title(fig, scenario: str, what: str) -> None:
    fig.suptitle(f"{scenario}: {what}  (dotted: trigger, dashed: lane-change start)",
                 fontsize=10)


def motion_figure(scenario: str, runs: dict[str, RunAnalysis], path: Path) -> Path:
    """Speed (km/h) and acceleration (smoothed, m/s^2) of H."""
    fig, (ax_v, ax_a) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    _each(ax_v, runs, lambda a: kmh(a.v_h))
    ax_v.set_ylabel("speed (km/h)")
    _each(ax_a, runs, lambda a: a.a_smooth)
    ax_a.set_ylabel("acceleration (m/s$^2$)\n0.5 s mean")
    ax_a.set_xlabel("time (s)")
    for ax in (ax_v, ax_a):
        _frame(ax, runs)
    ax_v.legend(loc="best", fontsize=8)
    _title(fig, scenario, "host speed and acceleration")
    return _save(fig, path)


def tracking_figure(scenario: str, runs: dict[str, RunAnalysis], path: Path) -> Path:
    """Distance error and relative speed to Lo and Ld, the desired ranges shaded."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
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
    return _save(fig, path)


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


def safety_modes_figure(scenario: str, runs: dict[str, RunAnalysis], path: Path) -> Path:
    """Gaps to Ro and Rd vs eq. 11 safe distances; mode and the car-following weights."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for col, role in enumerate(("ro", "rd")):
        ax = axes[0, col]
        for name, a in runs.items():
            ax.plot(a.t, a.roles[role].gap_m, lw=1.2, **STYLE[name])
            ax.plot(a.t, a.safe[role], lw=0.9, ls="--", color=STYLE[name]["color"],
                    label=f"{STYLE[name]['label']} safe distance (eq. 11)")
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
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_figures(scenario: str, runs: dict[str, RunAnalysis], out_dir: Path) -> list[Path]:
    """All figures of one comparison into ``out_dir``; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        motion_figure(scenario, runs, out_dir / "motion.png"),
        tracking_figure(scenario, runs, out_dir / "tracking.png"),
        safety_modes_figure(scenario, runs, out_dir / "safety_modes.png"),
    ]
