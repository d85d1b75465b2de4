"""The one summary of a sample series used in every statistics file: median, p99 and max."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def percentiles(samples: Iterable[float], ndigits: int | None = None) -> dict[str, float | None]:
    """{"median", "p99", "max"} of ``samples`` (numpy's linear interpolation; all None when
    empty), each rounded to ``ndigits`` if given."""
    arr = np.asarray(list(samples), dtype=float)
    if not arr.size:
        return {"median": None, "p99": None, "max": None}
    out = {"median": float(np.median(arr)), "p99": float(np.percentile(arr, 99)),
           "max": float(arr.max())}
    return out if ndigits is None else {k: round(v, ndigits) for k, v in out.items()}
