"""Fuzzy car-following weights: compiled table vs direct skfuzzy, and the rule base's intent."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from lcacc_ecu.core.params import Fuzzy
from lcacc_ecu.core.weights import (
    GAPS,
    PHASES,
    RELS,
    RULES,
    FollowingWeights,
    acc_baseline_weights,
    fuzzy_inputs,
    rule_table_markdown,
)

TABLE_TOL = 0.03  # max |table - skfuzzy| measured 0.022 over 500 random points (41^3 grid)


@pytest.fixture(scope="module")
def fw() -> FollowingWeights:
    return FollowingWeights(Fuzzy())


def test_rule_table_complete_and_documented() -> None:
    assert len(RULES) == len(PHASES) * len(GAPS) * len(RELS)
    md = rule_table_markdown()
    assert md.count("\n") == len(PHASES) * len(GAPS) + 1
    assert "| before | near | MB / MB | B / M | VB / MS |" in md


def test_table_matches_direct_skfuzzy(fw: FollowingWeights) -> None:
    rng = np.random.default_rng(7)
    for _ in range(80):
        x = (rng.uniform(0, 1), rng.uniform(0, 80), rng.uniform(-20, 20))
        table = fw.weights(*x)
        ref = fw.direct(*x)
        assert table == pytest.approx(ref, abs=TABLE_TOL), x


def test_table_exact_on_grid_nodes(fw: FollowingWeights) -> None:
    for i, j, k in [(0, 0, 0), (12, 10, 20), (20, 22, 31), (40, 40, 40), (28, 5, 3)]:
        x = (fw.axes[0][i], fw.axes[1][j], fw.axes[2][k])
        assert fw.weights(*x) == pytest.approx(fw.direct(*x), abs=1e-9)


def test_direct_hand_computed_point(fw: FollowingWeights) -> None:
    # p = 0.1: start 0.8, before 0.2; gap 30: near 0.6, medium 0.4; rel 5: close 0.5, ahead 0.5.
    # lambda_lo activations (min over the three, max per grade):
    #   VB: start rules min(0.8, 0.6, 0.5) = 0.5 (before-near-ahead gives only 0.2)
    #   B 0.2 (before near close), MB 0.2 (before medium ahead), M 0.2 (before medium close)
    # weighted average: (0.5*1 + 0.2*(5 + 4 + 3)/6) / (0.5 + 3*0.2) = 0.9/1.1
    lo, _ = fw.direct(0.1, 30.0, 5.0)
    assert lo == pytest.approx(0.9 / 1.1)


def test_lane_change_start_and_finish(fw: FollowingWeights) -> None:
    for gap in (5.0, 30.0, 60.0, math.inf):
        for rel in (-15.0, 0.0, 15.0):
            lo, ld = fw.weights(0.0, gap, rel)
            assert lo == pytest.approx(1.0) and ld == pytest.approx(0.0)
            lo, ld = fw.weights(1.0, gap, rel)
            assert lo == pytest.approx(0.0) and ld == pytest.approx(1.0)


def test_weights_bounded_and_continuous(fw: FollowingWeights) -> None:
    rng = np.random.default_rng(3)
    for _ in range(300):
        x = np.array([rng.uniform(-0.1, 1.1), rng.uniform(-5, 120), rng.uniform(-40, 40)])
        w = np.array(fw.weights(*x))
        assert np.all((w >= 0.0) & (w <= 1.0))
        # Lipschitz-type continuity: a small step moves the weights a little
        dx = np.array([1e-3, 0.05, 0.05])
        w2 = np.array(fw.weights(*(x + dx)))
        assert np.max(np.abs(w2 - w)) < 0.02


def test_lo_fades_and_ld_rises_along_the_manoeuvre(fw: FollowingWeights) -> None:
    ps = np.linspace(0.0, 1.0, 101)
    lo = np.array([fw.weights(p, 30.0, 0.0)[0] for p in ps])
    ld = np.array([fw.weights(p, 30.0, 0.0)[1] for p in ps])
    assert np.all(np.diff(lo) <= 1e-12)
    assert np.all(np.diff(ld) >= -1e-12)


def test_near_lo_keeps_more_weight_before_the_line(fw: FollowingWeights) -> None:
    near = fw.weights(0.35, 10.0, 0.0)[0]
    far = fw.weights(0.35, 80.0, 0.0)[0]
    assert near > far + 0.2


def test_inputs_clipped_and_nan_conservative(fw: FollowingWeights) -> None:
    assert fw.weights(0.4, 1e6, 1e6) == fw.weights(0.4, 80.0, 20.0)
    assert fw.weights(math.nan, 30.0, 0.0) == fw.weights(0.0, 30.0, 0.0)


def test_fuzzy_inputs_for_absent_vehicles() -> None:
    assert fuzzy_inputs(30.0, 50.0) == (30.0, 20.0)
    assert fuzzy_inputs(None, 50.0) == (math.inf, -math.inf)
    assert fuzzy_inputs(30.0, None) == (30.0, math.inf)


@pytest.mark.parametrize(
    ("progress", "expected"), [(0.0, (1.0, 0.0)), (0.49, (1.0, 0.0)), (0.5, (0.0, 1.0)),
                               (1.0, (0.0, 1.0))]
)
def test_acc_baseline_weights(progress: float, expected: tuple[float, float]) -> None:
    assert acc_baseline_weights(progress) == expected


def test_docs_tables_up_to_date() -> None:
    """docs/algorithm.md's generated tables match params.describe() and the rule base;
    docs/plant-vehicle.md's match PlantVehicleParams."""
    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("gen_param_table",
                                                  root / "tools" / "gen_param_table.py")
    assert spec is not None and spec.loader is not None
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    text = (root / "docs" / "algorithm.md").read_text(encoding="utf-8")
    assert gen.render(text) == text, "stale: run tools/gen_param_table.py --write docs/algorithm.md"
    assert "| `mss.tau_re` |" in text and "| before | near | MB / MB |" in text
    plant = (root / "docs" / "plant-vehicle.md").read_text(encoding="utf-8")
    assert gen.render(plant) == plant, ("stale: run tools/gen_param_table.py --write "
                                        "docs/plant-vehicle.md")
    assert "| `mass_kg` | 1650 | 1600 | chosen |" in plant
