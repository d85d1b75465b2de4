"""Lane-change progress from camera offset + lane index (shared with the plant)."""

import pytest

from lcacc_ecu.core.lane import complete, crossed, progress

W = 3.5


@pytest.mark.parametrize(
    ("offset", "index", "origin", "direction", "expected"),
    [
        (0.0, 1, 1, 1, 0.0),  # origin centre
        (0.875, 1, 1, 1, 0.25),  # quarter way to the left
        (1.75, 1, 1, 1, 0.5),  # on the line, still origin lane
        (-1.75, 2, 1, 1, 0.5),  # on the line, camera already in the new lane
        (-0.875, 2, 1, 1, 0.75),
        (0.0, 2, 1, 1, 1.0),  # destination centre
        (0.5, 2, 1, 1, 1.0),  # beyond the centre: clipped
        (-0.5, 1, 1, 1, 0.0),  # drifting the wrong way: clipped
        (-0.875, 1, 1, -1, 0.25),  # to the right
        (1.75, 0, 1, -1, 0.5),
        (0.0, 0, 1, -1, 1.0),
    ],
)
def test_progress(offset: float, index: int, origin: int, direction: int, expected: float) -> None:
    assert progress(offset, W, index, origin, direction) == pytest.approx(expected)


def test_progress_continuous_across_the_line() -> None:
    before = progress(1.75 - 1e-9, W, 1, 1, 1)
    after = progress(-1.75 + 1e-9, W, 2, 1, 1)
    assert after - before == pytest.approx(0.0, abs=1e-9)


def test_progress_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="direction"):
        progress(0.0, W, 0, 0, 0)
    with pytest.raises(ValueError, match="width"):
        progress(0.0, 0.0, 0, 0, 1)


def test_crossed() -> None:
    assert not crossed(1, 1, 1)
    assert crossed(2, 1, 1)
    assert not crossed(0, 1, 1)  # moved right during a left change
    assert crossed(0, 1, -1)
    assert not crossed(2, 1, -1)


def test_complete_needs_destination_lane_and_centre() -> None:
    assert complete(0.2, 2, 1, 1, 0.3)
    assert complete(-0.3, 2, 1, 1, 0.3)
    assert not complete(-0.4, 2, 1, 1, 0.3)  # not yet near the centre
    assert not complete(0.0, 1, 1, 1, 0.3)  # still in the origin lane
    assert not complete(0.0, 3, 1, 1, 0.3)  # two lanes over is not the destination
    assert complete(0.1, 0, 1, -1, 0.3)
