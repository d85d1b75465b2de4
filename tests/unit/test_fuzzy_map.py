"""The shipped fuzzy calibration map: what scikit-fuzzy compiles, taken only when it fits."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lcacc_ecu.core.params import Fuzzy
from lcacc_ecu.core.weights import FollowingWeights, install_table, table_key
from lcacc_ecu.fuzzy_map import MAP_FILE, load_map


def _shipped() -> tuple[str, np.ndarray, np.ndarray]:
    with np.load(MAP_FILE, allow_pickle=False) as data:
        return str(data["key"]), data["lambda_lo"], data["lambda_ld"]


def test_the_shipped_map_is_what_scikit_fuzzy_compiles() -> None:
    """Equal to the last bit: the compile is element-wise IEEE arithmetic (interpolation,
    min, max, a fixed-order sum and a division, no BLAS), the same on every CPU. A change of
    the sets, rules or compile makes this fail: `python -m lcacc_ecu.fuzzy_map` rewrites it."""
    key, lo, ld = _shipped()
    p = Fuzzy()
    compiled = FollowingWeights(p).compile_table()
    assert key == table_key(p)
    assert np.array_equal(lo, compiled[0]) and np.array_equal(ld, compiled[1])


def _bad_maps() -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    key, lo, ld = _shipped()
    nan, above = lo.copy(), ld.copy()
    nan[3, 4, 5] = np.nan
    above[0, 0, 0] = 1.5
    other = table_key(dataclasses.replace(Fuzzy(), rel_close_m=12.0))
    return [("other sets", other, lo, ld), ("shape", key, lo[:-1], ld[:-1]),
            ("NaN", key, nan, ld), ("above 1", key, lo, above),
            ("float32", key, lo.astype(np.float32), ld)]


@pytest.mark.parametrize(("what", "key", "lo", "ld"), _bad_maps(),
                         ids=[b[0] for b in _bad_maps()])
def test_a_map_that_does_not_fit_is_refused(what: str, key: str, lo: np.ndarray,
                                             ld: np.ndarray) -> None:
    assert not install_table(Fuzzy(), key, lo, ld), what


def test_another_calibration_has_another_key() -> None:
    base = table_key(Fuzzy())
    for change in ({"gap_far_m": 90.0}, {"grid_rel": 31},
                   {"phase_points": (0.05, 0.2, 0.35, 0.65, 0.8, 0.95)}):
        assert table_key(dataclasses.replace(Fuzzy(), **change)) != base, change


def test_an_unreadable_map_is_not_used(tmp_path: Path) -> None:
    broken = tmp_path / "fuzzy-map.npz"
    broken.write_bytes(b"not a zip file")
    assert load_map(broken) is False
    assert load_map(tmp_path / "missing.npz") is False


def test_the_ecu_starts_without_scikit_fuzzy() -> None:
    """The node's imports and both profiles' controllers, in a fresh interpreter: the map is
    taken and neither scikit-fuzzy nor the scipy.spatial it pulls in is imported; a calibration
    of its own still compiles with scikit-fuzzy."""
    code = (
        "import dataclasses, sys\n"
        "from lcacc_ecu.can.lean_import import skip_mf4_support\n"
        "skip_mf4_support([])\n"
        "import lcacc_ecu.node\n"
        "from lcacc_ecu.fuzzy_map import load_map\n"
        "from lcacc_ecu.config import load_profile\n"
        "from lcacc_ecu.core.controller import Controller\n"
        "assert load_map()\n"
        "for name in ('product', 'paper'):\n"
        "    Controller(load_profile(name))\n"
        "print('skfuzzy' in sys.modules, 'scipy.spatial' in sys.modules)\n"
        "p = load_profile('product')\n"
        "Controller(p.replace(fuzzy=dataclasses.replace(p.fuzzy, rel_close_m=12.0)))\n"
        "print('skfuzzy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    assert out == ["False", "False", "True"]
