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
    out: dict[str, float | None] = {"median": float(np.median(arr)),
                                    "p99": float(np.percentile(arr, 99)),
           "max": float(arr.max())}
    return out if ndigits is None else {k: round(v, ndigits) for k, v in out.items()
                                        if v is not None}


SAMPLES_KEPT = 72_000  # timing samples kept per series (both nodes): one hour at 20 Hz

#: Upper bounds (ms) of the lateness histogram's buckets; a last bucket holds the rest.
LATENESS_BUCKETS_MS = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)


def histogram_ms(samples_us: Iterable[float],
                 bounds_ms: tuple[float, ...] = LATENESS_BUCKETS_MS) -> dict[str, int]:
    """Counts of ``samples_us`` (microseconds) per bucket: ``"<=0.1"`` holds samples up to
    0.1 ms, ``"<=0.2"`` those above 0.1 up to 0.2 ms, ..., ``">50"`` the rest (bounds in ms)."""
    arr = np.asarray(list(samples_us), dtype=float) / 1e3
    index = np.searchsorted(np.asarray(bounds_ms), arr, side="left")
    counts = np.bincount(index, minlength=len(bounds_ms) + 1)
    labels = [f"<={b:g}" for b in bounds_ms] + [f">{bounds_ms[-1]:g}"]
    return {label: int(n) for label, n in zip(labels, counts, strict=True)}
