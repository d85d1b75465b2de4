"""The fuzzy weights' table of the shipped calibration, as a calibration map file.

A production ECU carries its calibration maps, not the tool that made them. The table
:class:`~lcacc_ecu.core.weights.FollowingWeights` compiles with scikit-fuzzy for the default
fuzzy sets (41 x 41 x 41 points per weight) ships as ``lcacc_ecu/profiles/fuzzy-map.npz``, so
an ECU with that calibration starts without importing scikit-fuzzy (and the scipy.spatial it
pulls in) and without compiling: ~0.1 s of every ECU start-up. The map carries the key of what
it was compiled from (:func:`~lcacc_ecu.core.weights.table_key`); a map whose key, shape or
values do not fit is not used, and the table is compiled as before. Any other calibration
(``--params`` with a ``[fuzzy]`` section) is compiled with scikit-fuzzy at start-up as always.

``tests/unit/test_fuzzy_map.py`` keeps the file equal to a fresh compile;
``python -m lcacc_ecu.fuzzy_map`` rewrites it after a change of the sets or the rules.
"""

from __future__ import annotations

import functools
import sys
import zipfile
from pathlib import Path

import numpy as np

from lcacc_ecu.core.params import Fuzzy
from lcacc_ecu.core.weights import FollowingWeights, install_table, table_key

MAP_FILE = Path(__file__).parent / "profiles" / "fuzzy-map.npz"


@functools.cache
def load_map(path: Path = MAP_FILE) -> bool:
    """Install the map at ``path`` for the default fuzzy sets, once per process; True if it
    was taken (False: missing, unreadable or made for other sets: the table is compiled when
    needed)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            key, lo, ld = str(data["key"]), data["lambda_lo"], data["lambda_ld"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return False
    return install_table(Fuzzy(), key, lo, ld)


def write_map(path: Path = MAP_FILE) -> Path:
    """Compile the default sets' table with scikit-fuzzy and store it at ``path``."""
    p = Fuzzy()
    lo, ld = FollowingWeights(p).compile_table()
    np.savez_compressed(path, key=np.array(table_key(p)), lambda_lo=lo, lambda_ld=ld)
    return path


if __name__ == "__main__":
    print(write_map(Path(sys.argv[1]) if len(sys.argv) > 1 else MAP_FILE))
