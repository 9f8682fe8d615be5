"""The example object sets are valid for every mapping and reproducible."""

from __future__ import annotations

import numpy as np
import pytest

from telemap.mapping import LocallyLinearMapping, MappingError
from telemap.mapping.examples import paper_objects, random_objects


def test_paper_objects_are_five_distinct_valid_pairs() -> None:
    X, Y = paper_objects()
    assert X.shape == Y.shape == (5, 3)
    assert not np.allclose(X, Y)
    LocallyLinearMapping(X, Y)  # every centre has a valid chart


def test_random_objects_are_seeded_and_noise_sized() -> None:
    a = random_objects(30, np.random.default_rng(4), 0.02)
    b = random_objects(30, np.random.default_rng(4), 0.02)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert np.std(a[1] - a[0]) == pytest.approx(0.02, rel=0.25)
    assert np.all(np.abs(a[0] - [0.5, 0.0, 0.2]) <= 0.3)
    with pytest.raises(MappingError, match="noise_m"):
        random_objects(5, np.random.default_rng(0), -1.0)


def test_paper_objects_give_a_mild_locally_linear_mapping() -> None:
    X, Y = paper_objects()
    m = LocallyLinearMapping(X, Y)
    rng = np.random.default_rng(5)
    gains = [
        np.linalg.norm(m.jacobian(x, c), 2)
        for x in rng.uniform(0.0, 1.0, (200, 3))
        for c in range(5)
    ]
    assert max(gains) <= 1.32
