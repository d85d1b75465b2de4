"""Fuzzy car-following weights lambda_lo, lambda_ld (paper section 4, our rule base).

The paper's Table I and Fig. 2 are missing, so the membership functions and rules here are our
design with the paper's intent: at the start of a lane change H follows Lo only; while crossing
it follows both (Ld, while avoiding Lo); after crossing it neglects Lo and follows Ld.

Inputs: lane-change progress p in [0, 1] (``lcacc_ecu.core.lane``), the Lo gap and
s_ld - s_lo. Outputs: seven grades VS..VB with peaks 0, 1/6, ..., 1. Inference is min (AND),
accumulation max, defuzzification the weighted average of the grade peaks (the paper's choice;
skfuzzy's own defuzzifiers are area based, so the weighted average is taken over the term
activations skfuzzy computes).

skfuzzy (``skfuzzy.control``) is the reference (:meth:`FollowingWeights.direct`, milliseconds
per call). For the 20 Hz loop the same rule base is compiled once into a table over a regular
grid and interpolated trilinearly in plain Python (:meth:`FollowingWeights.weights`,
microseconds per call). The table of the shipped calibration is also a calibration map file
(:mod:`lcacc_ecu.fuzzy_map`, installed with :func:`install_table`): an ECU with that
calibration never imports skfuzzy, which is imported only to compile another one.

Absent vehicles: an absent (or not followed) Lo counts as infinitely far ahead, i.e. gap "far"
and Ld "behind" it; an absent Ld counts as infinitely far ahead of Lo ("ahead"). See
:func:`fuzzy_inputs`.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from typing import Any

import numpy as np

from lcacc_ecu.core.params import Fuzzy

GRADES = ("VS", "S", "MS", "M", "MB", "B", "VB")
PHASES = ("start", "before", "after", "finish")
GAPS = ("near", "medium", "far")
RELS = ("behind", "close", "ahead")

# Rule base: (phase, gap Lo-H, Ld relative to Lo) -> (lambda_lo, lambda_ld). '*' = any.
# Before the line: weight Lo by its nearness; an Ld ahead of Lo would pull H towards Lo, so Lo
# gets more weight and Ld less; an Ld behind Lo is the nearer target and safe to follow.
# After the line: Lo fades out (a little weight only while it is near), Ld dominates.
_RULE_TEXT = """
start   *      *       VB  VS
before  near   behind  MB  MB
before  near   close   B   M
before  near   ahead   VB  MS
before  medium behind  MS  B
before  medium close   M   MB
before  medium ahead   MB  M
before  far    behind  S   VB
before  far    close   MS  B
before  far    ahead   M   MB
after   near   behind  S   B
after   near   close   S   B
after   near   ahead   MS  MB
after   medium behind  VS  VB
after   medium close   S   B
after   medium ahead   S   B
after   far    *       VS  VB
finish  *      *       VS  VB
"""


def _expand_rules() -> dict[tuple[str, str, str], tuple[str, str]]:
    rules: dict[tuple[str, str, str], tuple[str, str]] = {}
    for line in _RULE_TEXT.strip().splitlines():
        phase, gap, rel, lo, ld = line.split()
        for g in GAPS if gap == "*" else (gap,):
            for r in RELS if rel == "*" else (rel,):
                rules[(phase, g, r)] = (lo, ld)
    missing = [(a, b, c) for a in PHASES for b in GAPS for c in RELS if (a, b, c) not in rules]
    if missing:
        raise ValueError(f"rule table incomplete: {missing}")
    return rules


RULES: dict[tuple[str, str, str], tuple[str, str]] = _expand_rules()


def rule_table_markdown() -> str:
    """The rule base as a Markdown grid (for docs/algorithm.md): cells are lambda_lo / lambda_ld."""
    lines = [
        "| phase | Lo gap | Ld behind Lo | Ld close to Lo | Ld ahead of Lo |",
        "| --- | --- | --- | --- | --- |",
    ]
    for phase in PHASES:
        for gap in GAPS:
            cells = " | ".join(" / ".join(RULES[(phase, gap, rel)]) for rel in RELS)
            lines.append(f"| {phase} | {gap} | {cells} |")
    return "\n".join(lines)


def fuzzy_inputs(lo_gap_m: float | None, ld_gap_m: float | None) -> tuple[float, float]:
    """(gap Lo-H, s_ld - s_lo) from the leader gaps; None = absent or not followed.

    Both gaps are measured from H's front bumper to the leader's rear bumper, so
    s_ld - s_lo = gap_ld - gap_lo. Absent Lo -> (inf, -inf); absent Ld -> (gap_lo, +inf).
    """
    if lo_gap_m is None:
        return math.inf, -math.inf
    if ld_gap_m is None:
        return lo_gap_m, math.inf
    return lo_gap_m, ld_gap_m - lo_gap_m


def neglect_lo(lam: tuple[float, float]) -> tuple[float, float]:
    """The weights once H's centre is across the lane line: "After successfully crossing the
    lane mark, H will neglect Lo and just follow Ld instead" (paper section III-B). Lo's
    weight goes to Ld (capped at 1), so the tracking weight stays with the leaders instead of
    falling to the set-speed term, as it does when the manoeuvre ends in ACC on the new Lo."""
    return 0.0, min(1.0, lam[0] + lam[1])


def acc_baseline_weights(progress: float) -> tuple[float, float]:
    """Section 8 baseline: follow Lo (1, 0) before the lane line (p < 0.5), then Ld (0, 1)."""
    return (0.0, 1.0) if progress >= 0.5 else (1.0, 0.0)


def _clamp(v: float, lo: float, hi: float) -> float:
    if v != v:  # NaN: the conservative end (start / near / behind)
        return lo
    return lo if v < lo else hi if v > hi else v


def _universe(lo: float, hi: float, points: tuple[float, ...]) -> np.ndarray:
    """Fine universe holding every breakpoint, so the sampled MFs are exactly piecewise linear."""
    return np.union1d(np.linspace(lo, hi, 401), np.asarray(points, dtype=float))


Trapezoid = tuple[float, float, float, float]


def membership_sets(p: Fuzzy) -> dict[str, tuple[tuple[str, Trapezoid], ...]]:
    """Input membership functions as trapezoids (a, b, c, d); b == c is a triangle.

    The single source of the sets: the skfuzzy antecedents and the docs table use it.
    """
    q, c = p.phase_points, p.rel_close_m
    near, med, far = p.gap_near_m, p.gap_medium_m, p.gap_far_m
    r = 2.0 * c
    return {
        "phase": (
            ("start", (0.0, 0.0, q[0], q[1])),
            ("before", (q[0], q[1], q[1], q[3])),
            ("after", (q[2], q[4], q[4], q[5])),
            ("finish", (q[4], q[5], 1.0, 1.0)),
        ),
        "gap": (
            ("near", (0.0, 0.0, near, med)),
            ("medium", (near, med, med, far)),
            ("far", (med, far, far, far)),
        ),
        "rel": (
            ("behind", (-r, -r, -c, 0.0)),
            ("close", (-c, 0.0, 0.0, c)),
            ("ahead", (0.0, c, r, r)),
        ),
    }


OUTPUT_POINTS = 61  # the output universe [0, 1] of the seven grades' triangles
_TABLES: dict[str, tuple[Any, ...]] = {}  # compiled (or installed) tables by table_key


def input_ranges(p: Fuzzy) -> tuple[tuple[float, float], ...]:
    """The universes of the three inputs: lane-change progress, Lo gap, s_ld - s_lo."""
    return (0.0, 1.0), (0.0, p.gap_far_m), (-2.0 * p.rel_close_m, 2.0 * p.rel_close_m)


def table_key(p: Fuzzy) -> str:
    """What a compiled table depends on besides the code that compiles it: the membership
    sets, the input universes and the grid, the rules and the grades (a sha256, hex)."""
    spec = {"sets": membership_sets(p), "ranges": input_ranges(p),
            "grid": [p.grid_phase, p.grid_gap, p.grid_rel], "rules": sorted(RULES.items()),
            "grades": GRADES, "output_points": OUTPUT_POINTS}
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()


def install_table(p: Fuzzy, key: str, table_lo: np.ndarray, table_ld: np.ndarray) -> bool:
    """Use ``table_lo``/``table_ld`` (a calibration map, :mod:`lcacc_ecu.fuzzy_map`) as the
    compiled table of ``p``; True if taken. Refused, and compiled as before when needed, if
    ``key`` is not :func:`table_key` of ``p`` (made for other sets or rules) or the arrays are
    not the grid's shape of weights in [0, 1]."""
    shape = (p.grid_phase, p.grid_gap, p.grid_rel)
    tables = [np.asarray(t) for t in (table_lo, table_ld)]
    if key != table_key(p) or any(
            t.shape != shape or t.dtype != np.float64 or not np.isfinite(t).all()
            or t.min() < 0.0 or t.max() > 1.0 for t in tables):
        return False
    _TABLES[key] = _finish_table(p, [t.copy() for t in tables])
    return True


def _grid_axes(p: Fuzzy) -> tuple[np.ndarray, ...]:
    """The table's grid points along each input."""
    return tuple(np.linspace(lo, hi, n) for (lo, hi), n in
                 zip(input_ranges(p), (p.grid_phase, p.grid_gap, p.grid_rel), strict=True))


def _finish_table(p: Fuzzy, tables: list[np.ndarray]) -> tuple[Any, ...]:
    """(axes, table_lo, table_ld, flat lists, axis scales): what the interpolation reads."""
    axes = _grid_axes(p)
    for arr in (*axes, *tables):
        arr.setflags(write=False)  # shared by every instance with these parameters
    # Flat Python lists: scalar indexing of lists is several times faster than of ndarrays.
    flat = (tables[0].ravel().tolist(), tables[1].ravel().tolist())
    ax_scale = tuple(
        (float(ax[0]), (len(ax) - 1) / float(ax[-1] - ax[0]), len(ax) - 1) for ax in axes
    )
    return axes, tables[0], tables[1], flat, ax_scale


class FollowingWeights:
    """The fuzzy weight system, built once from :class:`Fuzzy` parameters."""

    def __init__(self, p: Fuzzy) -> None:
        self.p = p
        _, self.gap_range, self.rel_range = input_ranges(p)
        self._inputs: tuple[Any, ...] = ()  # the skfuzzy sets: built by _variables()
        self._build_table()

    # --- the skfuzzy system -------------------------------------------------------------
    def _variables(self) -> tuple[Any, ...]:
        """The input sets as skfuzzy arrays, built on first use."""
        if not self._inputs:
            self._build_variables()
        return self._inputs

    def _build_variables(self) -> None:
        """Membership functions as skfuzzy arrays (skfuzzy.membership only: importing
        skfuzzy.control pulls in matplotlib, ~1.2 s of ECU start-up the table does not need).
        Only compiling a table or :meth:`direct` needs them (and skfuzzy)."""
        import skfuzzy as fuzz

        sets = membership_sets(self.p)
        inputs = []
        for (name, terms), rng in zip(sets.items(), input_ranges(self.p), strict=True):
            points = tuple(x for _, pts in terms for x in pts)
            universe = _universe(*rng, points)
            mfs = {label: fuzz.trapmf(universe, list(pts)) for label, pts in terms}
            inputs.append((name, universe, mfs))
        step = 1.0 / (len(GRADES) - 1)
        out_universe = np.linspace(0.0, 1.0, OUTPUT_POINTS)
        out_mfs = {
            g: fuzz.trimf(out_universe, [max(k * step - step, 0.0), k * step,
                                         min(k * step + step, 1.0)])
            for k, g in enumerate(GRADES)
        }
        self._inputs = tuple(inputs)
        self._output = (out_universe, out_mfs)
        self._sim: Any = None  # skfuzzy ControlSystemSimulation, built on first direct()
        self._sim_vars: tuple[Any, ...] = ()
        # Weighted-average defuzzification uses each grade's peak (mean of maximum).
        self._peaks = np.array([fuzz.defuzz(out_universe, out_mfs[g], "mom") for g in GRADES])

    def _simulation(self) -> Any:
        """The skfuzzy control system, built lazily: it costs ~0.3 s (plus the import of
        skfuzzy.control) and only direct() needs it."""
        inputs = self._variables()
        if self._sim is None:
            from skfuzzy import control as ctrl

            variables = []
            for name, universe, mfs in inputs:
                var = ctrl.Antecedent(universe, name)
                for label, mf in mfs.items():
                    var[label] = mf
                variables.append(var)
            phase, gap, rel = variables
            outs = []
            for label in ("lambda_lo", "lambda_ld"):
                out = ctrl.Consequent(self._output[0], label)
                for g, mf in self._output[1].items():
                    out[g] = mf
                outs.append(out)
            lo_out, ld_out = outs
            rules = [
                ctrl.Rule(phase[a] & gap[b] & rel[r], (lo_out[lo], ld_out[ld]))
                for (a, b, r), (lo, ld) in RULES.items()
            ]  # '&' is np.fmin: min inference
            self._sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))
            self._sim_vars = (tuple(variables), tuple(outs))
        return self._sim

    def _clip_inputs(self, progress: float, gap: float, rel: float) -> tuple[float, float, float]:
        return (
            _clamp(float(progress), 0.0, 1.0),
            _clamp(float(gap), *self.gap_range),
            _clamp(float(rel), *self.rel_range),
        )

    def direct(self, progress: float, gap_lo_m: float, rel_ld_lo_m: float) -> tuple[float, float]:
        """Evaluate the skfuzzy control system itself (reference; milliseconds per call)."""
        x = self._clip_inputs(progress, gap_lo_m, rel_ld_lo_m)
        sim = self._simulation()
        sim.reset()  # fresh state: no cache hit, no flush between compute and read-out
        inputs, outputs = self._sim_vars
        for var, value in zip(inputs, x, strict=True):
            sim.input[var.label] = value
        with warnings.catch_warnings():
            # skfuzzy 0.5 calls np.maximum(a, b, out) positionally; numpy 2.4 deprecates it
            warnings.simplefilter("ignore", DeprecationWarning)
            sim.compute()
        result = []
        for out in outputs:
            act = np.array([out[g].membership_value[sim] or 0.0 for g in GRADES])
            result.append(float(act @ self._peaks / act.sum()))
        return result[0], result[1]

    # --- the compiled table -------------------------------------------------------------
    def _build_table(self) -> None:
        """The table for these parameters, compiled once per process (~35 ms; a sweep worker
        builds a controller per variant, nearly always with the same fuzzy parameters), or
        the installed calibration map's."""
        key = table_key(self.p)
        cached = _TABLES.get(key)
        if cached is None:
            cached = _TABLES[key] = _finish_table(self.p, self.compile_table())
        self.axes, self.table_lo, self.table_ld, self._flat, self._ax = cached

    def compile_table(self) -> list[np.ndarray]:
        """[table_lo, table_ld] of these parameters, compiled with skfuzzy's membership
        functions: min inference and max accumulation over the grid, the grades' weighted
        average (what :func:`install_table` may take from a calibration map instead)."""
        inputs = self._variables()
        import skfuzzy as fuzz

        axes = _grid_axes(self.p)
        mu = [
            {t: fuzz.interp_membership(universe, mf, ax) for t, mf in mfs.items()}
            for (_, universe, mfs), ax in zip(inputs, axes, strict=True)
        ]
        shape = tuple(len(a) for a in axes)
        acc = [{g: np.zeros(shape) for g in GRADES} for _ in range(2)]
        for (a, b, r), grades in RULES.items():
            fire = np.minimum(
                np.minimum(mu[0][a][:, None, None], mu[1][b][None, :, None]),
                mu[2][r][None, None, :],
            )
            for k in range(2):
                np.maximum(acc[k][grades[k]], fire, out=acc[k][grades[k]])
        tables = []
        for k in range(2):
            num = sum(acc[k][g] * self._peaks[i] for i, g in enumerate(GRADES))
            den = sum(acc[k][g] for g in GRADES)
            tables.append(num / den)
        return tables

    def weights(self, progress: float, gap_lo_m: float, rel_ld_lo_m: float) -> tuple[float, float]:
        """(lambda_lo, lambda_ld) by trilinear interpolation of the compiled table.

        Inputs outside the table are clipped to it (the membership functions are flat there);
        +-inf are accepted (absent vehicles, see :func:`fuzzy_inputs`).
        """
        idx = []
        frac = []
        for v, (x0, inv, n) in zip(
            self._clip_inputs(progress, gap_lo_m, rel_ld_lo_m), self._ax, strict=True
        ):
            f = (v - x0) * inv
            i = int(f)
            if i >= n:
                i = n - 1
            idx.append(i)
            frac.append(f - i)
        ny, nz = self.p.grid_gap, self.p.grid_rel
        base = (idx[0] * ny + idx[1]) * nz + idx[2]
        tx, ty, tz = frac
        dy, dx = nz, ny * nz
        out = []
        for t in self._flat:
            c00 = t[base] + (t[base + 1] - t[base]) * tz
            c01 = t[base + dy] + (t[base + dy + 1] - t[base + dy]) * tz
            c10 = t[base + dx] + (t[base + dx + 1] - t[base + dx]) * tz
            c11 = t[base + dx + dy] + (t[base + dx + dy + 1] - t[base + dx + dy]) * tz
            c0 = c00 + (c01 - c00) * ty
            c1 = c10 + (c11 - c10) * ty
            w = c0 + (c1 - c0) * tx
            out.append(0.0 if w < 0.0 else 1.0 if w > 1.0 else w)
        return out[0], out[1]
