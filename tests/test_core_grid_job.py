"""LiveGrid: one line per step gives the same image as mapping the whole grid at once."""

from __future__ import annotations

from typing import cast

import numpy as np
import pytest

from telemap.core.grid_job import LiveGrid
from telemap.mapping import LocallyLinearMapping, Mapping, MappingError
from telemap.mapping.grid import map_lines

BOX = (np.array([0.2, -0.3, 0.1]), np.array([0.7, 0.3, 0.5]))


def _mapping() -> LocallyLinearMapping:
    rng = np.random.default_rng(0)
    X = rng.uniform(-0.3, 0.3, (6, 3))
    return LocallyLinearMapping(X, X + rng.normal(0.0, 0.01, X.shape))


def test_the_straight_grid_is_ready_at_once_at_the_height_asked() -> None:
    grid = LiveGrid(BOX)
    lines = grid.begin(_mapping(), 0.25, mapped=False)
    assert lines is not None
    assert not grid.busy
    for line in lines:
        np.testing.assert_allclose(line[:, 2], 0.25, atol=2e-3)


def test_stepwise_image_equals_the_image_of_the_whole_grid() -> None:
    grid, m = LiveGrid(BOX), _mapping()
    straight = grid.begin(m, 0.25, mapped=False)
    assert straight is not None
    assert grid.begin(m, 0.25, mapped=True) is None
    steps, image = 0, None
    while grid.busy:
        image = grid.step()
        steps += 1
    assert steps == len(straight)
    assert image is not None
    np.testing.assert_allclose(np.array(image), map_lines(m, np.array(straight)))
    assert grid.step() is None  # nothing left to do


def test_a_line_that_cannot_be_mapped_drops_the_job() -> None:
    class Refusing:
        def forward_batch(self, points: np.ndarray, center: int | None) -> np.ndarray:
            raise MappingError("refused")

    grid = LiveGrid(BOX)
    grid.begin(cast(Mapping, Refusing()), 0.25, mapped=True)
    with pytest.raises(MappingError, match="refused"):
        grid.step()
    assert not grid.busy
