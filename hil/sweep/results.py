"""A sweep's results files: results.parquet/.csv, sweep.json, report.md and its figures.

The table has one row per variant x controller: ``variant``, ``controller``, one column per
axis path, ``passed``, ``collision``, ``error``, ``failed_checks``, every check's value
(``check.NAME``) and the summary's metrics (dicts flattened: ``min_gap_m.lo``,
``iso15622.decel_2s_max_mps2``, ``comfort.*``...). ``wall_s`` / ``run_wall_s`` are the only
columns a rerun does not reproduce. The report: a pass/fail map over the first two axes per
controller, distributions of the key metrics, and the worst runs with the command that reruns
each one.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Any

from hil.sweep.spec import SweepSpec

#: Metrics whose distributions the report shows (those present in the results).
KEY_METRICS = ("min_gap_m.lo", "min_accel_mps2", "max_abs_jerk_cmd_step_mps3",
               "iso15622.decel_2s_max_mps2", "iso15622.jerk_1s_max_mps3", "min_speed_kmh")
WORST_SHOWN = 10
FIRST_COLUMNS = ("variant", "controller")


def rerun_command(out: Path, variant: str, controller: str) -> str:
    return shlex.join(["lcacc", "run", str(out / "variants" / f"{variant}.toml"),
                       "--controller", controller, "--inproc"])


def frame(spec: SweepSpec, rows: list[dict[str, Any]]) -> Any:
    """The results table, columns in a stable order (ids, axes, verdict, checks, metrics)."""
    import pandas as pd

    df = pd.DataFrame(rows)
    axes = [a.path for a in spec.axes]
    lead = [*FIRST_COLUMNS, *axes, "passed", "collision", "error", "failed_checks"]
    lead = [c for c in lead if c in df.columns]
    checks = sorted(c for c in df.columns if c.startswith("check."))
    rest = sorted(c for c in df.columns if c not in {*lead, *checks, "key"})
    return df[[*lead, *checks, *rest, "key"]]


def write_results(spec: SweepSpec, out: Path, rows: list[dict[str, Any]],
                  stats: dict[str, Any]) -> None:
    df = frame(spec, rows)
    df.to_parquet(out / "results.parquet", index=False)
    df.to_csv(out / "results.csv", index=False)
    (out / "sweep.json").write_text(json.dumps(stats, indent=1))
    figures = _figures(spec, df, out)
    (out / "report.md").write_text(_report(spec, df, stats, figures, out))


def _figures(spec: SweepSpec, df: Any, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made = []
    axes = [a.path for a in spec.axes][:2]
    controllers = list(spec.controllers)
    if axes and len(df):
        fig, subs = plt.subplots(1, len(controllers), figsize=(5 * len(controllers), 4),
                                 squeeze=False)
        for sub, ctrl in zip(subs[0], controllers, strict=True):
            part = df[df["controller"] == ctrl]
            x = _numeric(part[axes[0]])
            y = _numeric(part[axes[1]]) if len(axes) > 1 else x * 0.0
            err = part["error"].notna()
            ok = part["passed"].astype(bool) & ~err
            sub.scatter(x[ok], y[ok], marker="o", color="tab:green", label="passed")
            sub.scatter(x[~ok & ~err], y[~ok & ~err], marker="x", color="tab:red",
                        label="failed")
            if err.any():
                sub.scatter(x[err], y[err], marker="s", color="black", label="error")
            sub.set_title(ctrl)
            sub.set_xlabel(axes[0])
            sub.set_ylabel(axes[1] if len(axes) > 1 else "")
            sub.legend(loc="best", fontsize="small")
        fig.suptitle("pass/fail map")
        fig.tight_layout()
        fig.savefig(out / "passfail_map.png", dpi=90)
        plt.close(fig)
        made.append("passfail_map.png")
    metrics = [m for m in KEY_METRICS if m in df.columns and df[m].notna().any()]
    if metrics:
        fig, subs = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3),
                                 squeeze=False)
        for sub, metric in zip(subs[0], metrics, strict=True):
            for ctrl in controllers:
                values = df[df["controller"] == ctrl][metric].dropna().astype(float)
                if len(values):
                    sub.hist(values, bins=min(20, max(3, len(values))), alpha=0.6, label=ctrl)
            sub.set_title(metric, fontsize="small")
            sub.legend(fontsize="x-small")
        fig.tight_layout()
        fig.savefig(out / "metrics.png", dpi=90)
        plt.close(fig)
        made.append("metrics.png")
    return made


def worst(df: Any, n: int = WORST_SHOWN) -> Any:
    """Errors first, then failed runs by number of failed checks, then the smallest gap."""
    ranked = df.assign(
        _err=df["error"].notna(),
        _nfail=df["failed_checks"].fillna("").map(lambda s: len(s.split())),
        _gap=df["min_gap_m.lo"] if "min_gap_m.lo" in df.columns else 0.0,
    )
    ranked = ranked[~ranked["passed"].astype(bool)]
    if ranked.empty:
        ranked = df.assign(_err=False, _nfail=0,
                           _gap=df["min_gap_m.lo"] if "min_gap_m.lo" in df.columns else 0.0)
    ranked = ranked.sort_values(["_err", "_nfail", "_gap"], ascending=[False, False, True])
    return ranked.head(n)


def _report(spec: SweepSpec, df: Any, stats: dict[str, Any], figures: list[str],
            out: Path) -> str:
    axes = [a.path for a in spec.axes]
    lines = [
        f"# Sweep {Path(spec.file).name}",
        "",
        f"Base scenario `{spec.base}`, controllers {', '.join(spec.controllers)}, "
        f"{stats['variants']} variants, {stats['runs']} runs: **{stats['passed']} passed, "
        f"{stats['failed']} failed, {stats['errors']} errors**. {stats['workers']} workers "
        f"({stats['scheduler']}), {stats['wall_s']:.1f} s wall, "
        f"{stats['runs_per_min'] or 0:.1f} runs/min.",
        "",
        "| controller | runs | passed | failed | errors |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for ctrl in spec.controllers:
        part = df[df["controller"] == ctrl]
        err = int(part["error"].notna().sum())
        ok = int((part["passed"].astype(bool) & part["error"].isna()).sum())
        lines.append(f"| {ctrl} | {len(part)} | {ok} | {len(part) - ok - err} | {err} |")
    lines.append("")
    for fig in figures:
        lines += [f"![{fig[:-4]}]({fig})", ""]
    lines += ["## Worst runs", "",
              f"| variant | controller | {' | '.join(axes)} | failed checks | rerun |",
              f"| --- | --- |{' --- |' * len(axes)} --- | --- |"]
    for _, r in worst(df).iterrows():
        failed = "error: " + str(r["error"]).splitlines()[0] if r["error"] is not None \
            and r["error"] == r["error"] else (r["failed_checks"] or "(passed)")
        vals = " | ".join(_fmt(r[a]) for a in axes)
        lines.append(f"| {r['variant']} | {r['controller']} | {vals}{' | ' if axes else ''}"
                     f"{failed} | `{rerun_command(out, r['variant'], r['controller'])}` |")
    lines.append("")
    return "\n".join(lines)


def _numeric(values: Any) -> Any:
    """Numbers as floats; any other axis (a choice of words) as category codes."""
    try:
        return values.astype(float)
    except (TypeError, ValueError):
        return values.astype("category").cat.codes.astype(float)


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)
