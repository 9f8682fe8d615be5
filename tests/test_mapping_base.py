"""Input validation shared by the mappings: vectors, point arrays and object sets."""

from __future__ import annotations

import numpy as np
import pytest

from telemap.mapping import Chart, MappingError
from telemap.mapping.base import MIN_SEPARATION_M, object_pair, object_set, points, vec3


def test_vec3_reads_any_sequence_of_three_numbers() -> None:
    assert vec3(np.array([1.0, 2.0, 3.0]), "x") == (1.0, 2.0, 3.0)
    assert vec3([1, 2, 3], "x") == (1.0, 2.0, 3.0)
    assert vec3(np.array([1, 2, 3], dtype=np.float32), "x") == (1.0, 2.0, 3.0)
    for bad, match in (
        ([1.0, 2.0], r"x must have shape \(3,\)"),
        ("abc", "x must"),
        ([1, None, 2], "x must"),
    ):
        with pytest.raises(MappingError, match=match):
            vec3(bad, "x")  # type: ignore[arg-type]
    with pytest.raises(MappingError, match=r"x must be finite, got \[1.0, nan, 2.0\]"):
        vec3([1.0, np.nan, 2.0], "x")


def test_points_checks_shape_and_finiteness() -> None:
    assert points(np.zeros((4, 3)), "P").shape == (4, 3)
    with pytest.raises(MappingError, match=r"P must have shape \(M,3\), got shape \(3,\)"):
        points(np.zeros(3), "P")
    bad = np.zeros((4, 3))
    bad[2, 1] = np.inf
    with pytest.raises(MappingError, match=r"P\[2\] is not finite"):
        points(bad, "P")


@pytest.mark.parametrize("n", [5, 20])  # both the pure Python and the numpy path
def test_duplicates_are_named(n: int) -> None:
    P = np.random.default_rng(0).uniform(-1, 1, (n, 3))
    P[n - 1] = P[1] + MIN_SEPARATION_M / 10
    with pytest.raises(MappingError, match=f"objects 1 and {n - 1} .* local workspace"):
        object_set(P, "local")
    P[n - 1] = P[1] + 10 * MIN_SEPARATION_M
    out = object_set(P, "local")
    assert not out.flags.writeable
    assert out is not P


def test_object_pair_checks_correspondence_and_count() -> None:
    X = np.random.default_rng(1).uniform(-1, 1, (4, 3))
    with pytest.raises(MappingError, match=r"X \(4, 3\) and Y \(3, 3\)"):
        object_pair(X, X[:3], 1)
    with pytest.raises(MappingError, match="at least 5 objects per side, got 4"):
        object_pair(X, X, 5)


def test_chart_is_a_validated_frozen_value() -> None:
    c = Chart(0, 1, 2, 3)
    assert c == Chart(0, 1, 2, 3)
    with pytest.raises(AttributeError):
        c.n1 = 5  # type: ignore[misc]
    with pytest.raises(MappingError):
        Chart(0, 1, 2, True)
