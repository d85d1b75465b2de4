"""V2V loss/latency study: LCACC under a degraded V2V channel vs the radar-only ACC baseline.

One command reproduces docs/v2v.md's table and figures:

    python tools/v2v_study.py --out out/v2v-study [--jobs 2] [--docs docs] [--reuse]

For each scenario (S1, S2 and the close cut-in ``cut_in``) it runs, in lock-step on the
embedded bus (``lcacc run``, ``--jobs`` at a time):

- LCACC with V2V loss 0, 10, 30, 60 % in bursts (Gilbert-Elliott, mean burst 4 messages) at
  100 ms latency, and with latency 0, 100, 200, 300 ms without loss;
- LCACC without any V2V (every vehicle ``v2v = false``: the fusion's radar-only fallback);
- the paper's conventional ACC (``--controller acc``) without V2V: the radar-only ACC baseline.

Each variant is the built-in scenario file with a ``[sensors.v2v]`` table appended (and
``v2v = false`` in every ``[[vehicles]]``), so the scenario's own expectations judge it. From
each trace: the smallest time headway and time-to-collision to the in-path leader, ISO 15622's
2 s deceleration and 1 s jerk windows, the RMS host acceleration, the share of LCACC cycles with
cooperative (V2V) weights, and whether all checks passed. Results: ``study.json``,
``study.csv``, ``v2v-<scenario>.png`` per scenario and, with ``--docs``, the table region in
``docs/v2v.md`` and the figures in ``docs/img/``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hil.trace import read_trace
from lcacc_ecu.can.table import replace_between

SCENARIOS = ("s1", "s2", "cut_in")
BURST = 4.0  # mean messages per loss burst
LOSS_LATENCY_S = 0.1
BEGIN, END = "<!-- v2v-study:begin -->", "<!-- v2v-study:end -->"


@dataclass(frozen=True)
class Variant:
    """One condition of the study."""

    key: str
    label: str
    controller: str = "lcacc"
    loss: float = 0.0
    latency_s: float = 0.1
    v2v: bool = True

    def sensors_toml(self) -> str:
        return (f"\n[sensors.v2v]\nloss = {self.loss}\nburst_length = {BURST}\n"
                f"latency_s = {self.latency_s}\nlatency_jitter_s = 0.0\n")


def variants() -> list[Variant]:
    out = [Variant(f"loss{int(100 * x)}", f"loss {int(100 * x)} %", loss=x,
                   latency_s=LOSS_LATENCY_S) for x in (0.0, 0.1, 0.3, 0.6)]
    out += [Variant(f"lat{int(1000 * x)}", f"latency {int(1000 * x)} ms", latency_s=x)
            for x in (0.0, 0.2, 0.3)]  # 100 ms is loss0
    out += [Variant("nov2v", "no V2V", v2v=False),
            Variant("acc", "radar ACC (baseline)", controller="acc", v2v=False)]
    return out


def scenario_text(name: str, v: Variant) -> str:
    """The built-in scenario with the variant's V2V channel (and unequipped vehicles)."""
    text = (resources.files("hil.scenario") / "builtin" / f"{name}.toml").read_text("utf-8")
    if "[sensors.v2v]" in text:
        raise SystemExit(f"{name}: already has a [sensors.v2v] table; the study sets its own")
    if not v.v2v:
        text = text.replace("[[vehicles]]\n", "[[vehicles]]\nv2v = false\n")
    return text + v.sensors_toml()


def run_one(name: str, v: Variant, out: Path, reuse: bool = False) -> dict:
    """Run one variant (``reuse``: keep a finished run of the same scenario text); its
    metrics and the run's verdict."""
    folder = out / "runs" / f"{name}-{v.key}"
    folder.mkdir(parents=True, exist_ok=True)
    scenario = folder / f"{name}-{v.key}.toml"
    text = scenario_text(name, v)
    done = folder / "result" / "summary.json"
    if not (reuse and done.is_file() and scenario.is_file()
            and scenario.read_text(encoding="utf-8") == text):
        scenario.write_text(text, encoding="utf-8")
        proc = subprocess.run([sys.executable, "-m", "hil", "run", str(scenario), "--quiet",
                               "--controller", v.controller, "--out", str(folder / "result")],
                              capture_output=True, text=True, timeout=900)
        if proc.returncode not in (0, 1):
            raise SystemExit(f"{name} {v.key}: lcacc run exited {proc.returncode}:\n"
                             f"{proc.stderr}")
    summary = json.loads(done.read_text())
    return {"scenario": name, "variant": v.key, "label": v.label, "controller": v.controller,
            "loss": v.loss, "latency_s": v.latency_s, "v2v": v.v2v,
            **metrics(folder / "result" / "trace.csv", summary)}


def metrics(trace: Path, summary: dict) -> dict:
    """The study's figures of one run (module docstring)."""
    rows = read_trace(trace)
    thw, ttc, coop, lcacc = math.inf, math.inf, 0, 0
    for r in rows:
        v, gap, v_lo = r["v_host_mps"], r["gap_lo_m"], r["v_lo_mps"]
        if math.isfinite(gap) and v > 1.0:
            thw = min(thw, gap / v)
            if v - v_lo > 0.05:
                ttc = min(ttc, gap / (v - v_lo))
        if r["mode"] == "LCACC":
            lcacc += 1
            coop += r["coop"] > 0.5
    a = [r["a_host_mps2"] for r in rows]
    iso = summary.get("iso15622", {})
    return {
        "passed": bool(summary.get("passed")),
        "failed_checks": [c["name"] for c in summary.get("checks", []) if not c["passed"]],
        "collision": bool(summary.get("collision")),
        "min_thw_s": round(thw, 3), "min_ttc_s": round(ttc, 2) if math.isfinite(ttc) else None,
        "decel_2s_max_mps2": iso.get("decel_2s_max_mps2"),
        "jerk_1s_max_mps3": iso.get("jerk_1s_max_mps3"),
        "a_rms_mps2": round(math.sqrt(sum(x * x for x in a) / len(a)), 3),
        "min_speed_kmh": summary.get("min_speed_kmh"),
        "coop_share": round(coop / lcacc, 3) if lcacc else None,
        "v2v_loss_seen": round(max((r["v2v_loss"] for r in rows[40:]), default=0.0), 2),
    }


def table(results: list[dict]) -> str:
    """The Markdown table of docs/v2v.md."""
    head = ("| scenario | condition | checks | min THW (s) | min TTC (s) | ISO decel 2 s "
            "(m/s^2) | ISO jerk 1 s (m/s^3) | RMS a (m/s^2) | min speed (km/h) | coop share |")
    lines = [head, "| " + " | ".join(["---"] * 10) + " |"]
    for r in results:
        checks = "pass" if r["passed"] else "FAIL: " + ", ".join(r["failed_checks"])
        coop = "-" if r["coop_share"] is None else f"{r['coop_share']:.2f}"
        ttc = "-" if r["min_ttc_s"] is None else f"{r['min_ttc_s']:.1f}"
        lines.append(f"| {r['scenario']} | {r['label']} | {checks} | {r['min_thw_s']:.2f} | "
                     f"{ttc} | {r['decel_2s_max_mps2']:.2f} | {r['jerk_1s_max_mps3']:.2f} | "
                     f"{r['a_rms_mps2']:.3f} | {r['min_speed_kmh']:.1f} | {coop} |")
    return "\n".join(lines)


def figures(results: list[dict], out: Path) -> list[Path]:
    """Per scenario: min THW (top) and RMS acceleration (bottom) over V2V loss (left) and
    latency (right); LCACC without V2V and the radar ACC as horizontal lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = (([0, 10, 30, 60], [f"loss{x}" for x in (0, 10, 30, 60)],
                "V2V loss (%), bursts of 4, 100 ms latency"),
               ([0, 100, 200, 300], ["lat0", "loss0", "lat200", "lat300"],
                "V2V latency (ms), no loss"))
    rows = (("min_thw_s", "min THW to Lo (s)"), ("a_rms_mps2", "RMS host accel (m/s^2)"))
    paths = []
    for name in SCENARIOS:
        rs = {r["variant"]: r for r in results if r["scenario"] == name}
        fig, axes = plt.subplots(2, 2, figsize=(10, 5.6), sharex="col")
        for i, (metric, ylabel) in enumerate(rows):
            for j, (xs, keys, xlabel) in enumerate(columns):
                ax = axes[i][j]
                ax.plot(xs, [rs[k][metric] for k in keys], "o-", label="LCACC")
                for key, style in (("nov2v", ":"), ("acc", "--")):
                    ax.axhline(rs[key][metric], color="k", ls=style, lw=1, label=rs[key]["label"])
                ax.set_ylabel(ylabel)
                ax.grid(alpha=0.3)
                if i == 1:
                    ax.set_xlabel(xlabel)
        axes[0][0].set_title(f"{name}: V2V loss")
        axes[0][1].set_title(f"{name}: V2V latency")
        axes[0][1].legend(fontsize=7, loc="best")
        fig.tight_layout()
        path = out / f"v2v-{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/v2v-study"))
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time (default 2)")
    ap.add_argument("--docs", type=Path, help="also update DOCS/v2v.md's table and DOCS/img/")
    ap.add_argument("--reuse", action="store_true",
                    help="keep finished runs in OUT whose scenario file is unchanged")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(name, v) for name in SCENARIOS for v in variants()]
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(lambda j: run_one(j[0], j[1], args.out, args.reuse), jobs))
    (args.out / "study.json").write_text(json.dumps(results, indent=1))
    with (args.out / "study.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[k for k in results[0] if k != "failed_checks"],
                           extrasaction="ignore")
        w.writeheader()
        w.writerows(results)
    paths = figures(results, args.out)
    md = table(results)
    print(md)
    if args.docs is not None:
        doc = args.docs / "v2v.md"
        doc.write_text(replace_between(doc.read_text("utf-8"), BEGIN, END, md), "utf-8")
        for p in paths:
            shutil.copy(p, args.docs / "img" / p.name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
