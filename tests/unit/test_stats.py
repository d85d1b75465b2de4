"""The one median/p99/max summary of the statistics files (ECU stats, plant, bench)."""

from __future__ import annotations

from collections import deque

import pytest

from lcacc_ecu.stats import percentiles


def test_empty_series_is_all_none():
    assert percentiles([]) == {"median": None, "p99": None, "max": None}
    assert percentiles(deque(), 1) == {"median": None, "p99": None, "max": None}


def test_median_p99_max_interpolated_and_rounded_on_request():
    p = percentiles([3.0, 1.0, 2.0])
    assert (p["median"], p["max"]) == (2.0, 3.0)
    assert p["p99"] == pytest.approx(2.98)
    assert percentiles([1.0, 1.26], 1) == {"median": 1.1, "p99": 1.3, "max": 1.3}
