"""Grid lines fill their box along the three axes; mapped lines are the batch images."""

from __future__ import annotations

import numpy as np
import pytest

from telemap.mapping import LocallyLinearMapping, MappingError
from telemap.mapping.examples import paper_objects
from telemap.mapping.grid import grid_lines, map_lines


def test_grid_lines_are_axis_parallel_and_span_the_box() -> None:
    lines = grid_lines([0, 0, 0], [0.2, 0.1, 0.1], 0.1, 5)
    # x-lines: 2 y-ticks × 2 z-ticks; y-lines: 2 × 3; z-lines: 3 × 2
    assert lines.shape == (4 + 6 + 6, 5, 3)
    for line in lines:
        varying = np.flatnonzero(np.ptp(line, axis=0) > 0)
        assert len(varying) == 1
    assert lines.min() == pytest.approx(0.0)
    np.testing.assert_allclose(lines.reshape(-1, 3).max(0), [0.2, 0.1, 0.1])


def test_mapped_lines_are_the_batch_images() -> None:
    X, Y = paper_objects()
    m = LocallyLinearMapping(X, Y)
    lines = grid_lines(X.min(0), X.max(0), 0.1, 7)
    images = map_lines(m, lines)
    np.testing.assert_allclose(images.reshape(-1, 3), m.forward_batch(lines.reshape(-1, 3)))
    fixed = map_lines(m, lines, center=2)
    np.testing.assert_allclose(map_lines(m, fixed, backward=True, center=2), lines, atol=1e-9)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (([0, 0, 0], [1, 1, 0], 0.1), "hi > lo"),
        (([0, 0, 0], [1, 1, 1], 0.0), "spacing"),
        (([0, 0, 0], [10, 10, 10], 0.01), "lines"),
    ],
)
def test_bad_grids_are_refused(args: tuple, match: str) -> None:
    with pytest.raises(MappingError, match=match):
        grid_lines(*args)
