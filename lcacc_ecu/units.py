"""Unit conversions, one owner (openpilot's ``CV`` idea): the code keeps SI inside and converts
at its edges - scenario files, CLI options and reports speak km/h.

The functions keep the arithmetic the code always had (``v / 3.6``, ``v * 3.6``): a factor
``1 / 3.6`` would round differently in the last bit and move golden traces for nothing.
"""

from __future__ import annotations

from typing import TypeVar, cast

KMH_PER_MPS = 3.6  # km/h in one m/s

_N = TypeVar("_N")  # a float, or a numpy array of them


def mps(kmh: _N) -> _N:
    """km/h -> m/s."""
    return cast(_N, kmh / KMH_PER_MPS)  # type: ignore[operator]


def kmh(mps: _N) -> _N:
    """m/s -> km/h."""
    return cast(_N, mps * KMH_PER_MPS)  # type: ignore[operator]
