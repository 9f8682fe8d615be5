"""The diffeomorphic baseline: learns the paper's training lines, is bijective, its
velocities are Jacobian products, and a failed re-learning keeps the old mapping."""

from __future__ import annotations

import numpy as np
import pytest

from telemap.mapping import DiffeomorphicMapping, Mapping, MappingError
from telemap.mapping.diffeomorphic import training_set
from telemap.mapping.examples import paper_objects


@pytest.fixture(scope="module")
def paper() -> DiffeomorphicMapping:
    X, Y = paper_objects()
    return DiffeomorphicMapping(X, Y)


def test_learns_the_paper_setup_within_the_paper_error(paper: DiffeomorphicMapping) -> None:
    assert isinstance(paper, Mapping)
    # the paper's Table 1 reports a mean error of 2.7 mm with 200 iterations
    assert paper.object_error_m < 2.7e-3
    assert paper.residual_error_m <= 1e-3  # the default tolerance stopped the learning
    assert 1 <= paper.n_kernels <= 200
    assert paper.learning_time_s > 0.0
    X, Y = paper_objects()
    err = np.linalg.norm(paper.forward_batch(X) - Y, axis=1).mean()
    assert err == pytest.approx(paper.object_error_m)
    assert paper.center is None


def test_more_kernels_match_better() -> None:
    X, Y = paper_objects()
    errors = [DiffeomorphicMapping(X, Y, K=k, tolerance_m=0.0).residual_error_m for k in (5, 40)]
    assert errors[1] < errors[0]


def test_training_set_joins_the_centre_to_every_object() -> None:
    X, Y = paper_objects()
    S, T = training_set(X, Y, 2, 200)
    assert S.shape == T.shape == (4 * 200, 3)
    for k, i in enumerate([0, 1, 3, 4]):
        np.testing.assert_allclose(S[200 * k], X[2])
        np.testing.assert_allclose(S[200 * k + 199], X[i])
        np.testing.assert_allclose(T[200 * k + 199], Y[i])
        # evenly spaced on straight lines
        steps = np.diff(S[200 * k : 200 * (k + 1)], axis=0)
        np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-12)


def test_backward_inverts_forward(paper: DiffeomorphicMapping) -> None:
    rng = np.random.default_rng(0)
    P = rng.uniform([0.2, -0.5, -0.1], [0.9, 0.5, 0.6], (300, 3))
    for p in P[:100]:
        y, _ = paper.forward(p)
        x, _ = paper.backward(y)
        np.testing.assert_allclose(x, p, atol=1e-9)
    np.testing.assert_allclose(paper.backward_batch(paper.forward_batch(P)), P, atol=1e-9)
    # and forward inverts backward
    np.testing.assert_allclose(paper.forward_batch(paper.backward_batch(P)), P, atol=1e-9)


def test_batch_equals_single_point_form(paper: DiffeomorphicMapping) -> None:
    P = np.random.default_rng(1).uniform(0.2, 0.8, (100, 3))
    single = np.array([paper.forward(p)[0] for p in P])
    np.testing.assert_allclose(paper.forward_batch(P), single, atol=1e-12)
    back = np.array([paper.backward(q)[0] for q in single])
    np.testing.assert_allclose(paper.backward_batch(single), back, atol=1e-12)


def test_velocities_equal_finite_difference_jacobians(paper: DiffeomorphicMapping) -> None:
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(20):
        x = rng.uniform(0.3, 0.7, 3)
        xd = rng.normal(0.0, 1.0, 3)
        y, yd = paper.forward(x, xd)
        fd = (paper.forward(x + h * xd)[0] - paper.forward(x - h * xd)[0]) / (2 * h)
        np.testing.assert_allclose(yd, fd, atol=1e-6)
        xb, xdb = paper.backward(y, yd)
        np.testing.assert_allclose(xb, x, atol=1e-9)
        np.testing.assert_allclose(xdb, xd, atol=1e-8)
        assert paper.forward(x)[1] is None


def test_jacobians_are_invertible_everywhere(paper: DiffeomorphicMapping) -> None:
    rng = np.random.default_rng(3)
    for x in rng.uniform(0.2, 0.8, (50, 3)):
        J = np.column_stack([paper.forward(x, e)[1] for e in np.eye(3)])
        assert np.linalg.det(J) > 0.0


def test_update_relearns_and_a_failed_update_keeps_the_old_mapping() -> None:
    X, Y = paper_objects()
    m = DiffeomorphicMapping(X, Y, K=40)
    p = np.array([0.5, 0.0, 0.2])
    before = m.forward(p)[0]
    with pytest.raises(MappingError):
        m.update(Y=Y[:3])
    with pytest.raises(MappingError, match="finite"):
        m.update(Y=np.full_like(Y, np.nan))
    np.testing.assert_array_equal(m.forward(p)[0], before)
    np.testing.assert_array_equal(m.Y, Y)
    Y2 = Y + np.array([0.03, 0.0, -0.01])
    m.update(Y=Y2)
    np.testing.assert_array_equal(m.Y, Y2)
    assert not np.allclose(m.forward(p)[0], before)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"K": 0}, "K"),
        ({"beta": 0.0}, "beta"),
        ({"mu": 1.0}, "mu"),
        ({"tolerance_m": -1.0}, "tolerance"),
        ({"samples_per_line": 1}, "samples_per_line"),
        ({"center_index": 5}, "center_index"),
    ],
)
def test_bad_options_are_refused(kwargs: dict[str, float], match: str) -> None:
    X, Y = paper_objects()
    with pytest.raises(MappingError, match=match):
        DiffeomorphicMapping(X, Y, **kwargs)  # type: ignore[arg-type]


def test_bad_points_are_refused(paper: DiffeomorphicMapping) -> None:
    with pytest.raises(MappingError, match="finite"):
        paper.forward([np.nan, 0.0, 0.0])
    with pytest.raises(MappingError, match="shape"):
        paper.backward_batch(np.zeros((3, 2)))
