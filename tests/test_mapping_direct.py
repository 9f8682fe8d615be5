"""The direct baseline: a translation, with a clutch that never makes the remote jump."""

from __future__ import annotations

import numpy as np
import pytest

from telemap.mapping import DirectMapping, Mapping, MappingError
from telemap.mapping.examples import paper_objects


def test_translation_and_its_inverse() -> None:
    m = DirectMapping(offset=[0.1, -0.2, 0.3])
    assert isinstance(m, Mapping)
    y, yd = m.forward([0.5, 0.0, 0.2], [1.0, 2.0, 3.0], center=3)
    np.testing.assert_allclose(y, [0.6, -0.2, 0.5])
    np.testing.assert_allclose(yd, [1.0, 2.0, 3.0])
    x, xd = m.backward(y, yd)
    np.testing.assert_allclose(x, [0.5, 0.0, 0.2])
    np.testing.assert_allclose(xd, [1.0, 2.0, 3.0])
    P = np.random.default_rng(0).uniform(-1, 1, (50, 3))
    np.testing.assert_allclose(m.backward_batch(m.forward_batch(P)), P, atol=1e-15)
    np.testing.assert_allclose(m.forward_batch(P)[7], m.forward(P[7])[0])
    assert m.center is None
    assert m.X.shape == (0, 3)


def test_offset_from_objects_is_the_centroid_difference() -> None:
    X, Y = paper_objects()
    m = DirectMapping(X, Y)
    np.testing.assert_allclose(m.offset, Y.mean(0) - X.mean(0))
    np.testing.assert_allclose(m.forward(X.mean(0))[0], Y.mean(0))
    assert DirectMapping().offset.tolist() == [0.0, 0.0, 0.0]


def test_clutch_holds_the_remote_and_engage_does_not_jump() -> None:
    m = DirectMapping(offset=[0.1, 0.0, 0.0])
    y_before, _ = m.forward([0.4, 0.1, 0.2])
    m.clutch()
    assert m.clutched
    # the operator repositions the local arm: the remote holds still with zero velocity
    y, yd = m.forward([0.1, -0.3, 0.5], [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(y, y_before)
    np.testing.assert_array_equal(yd, np.zeros(3))
    # re-engage at the new local position: the remote continues from where it was
    x_new = np.array([0.1, -0.3, 0.5])
    m.engage(x_new)
    assert not m.clutched
    np.testing.assert_allclose(m.forward(x_new)[0], y_before)
    np.testing.assert_allclose(m.offset, y_before - x_new)
    # and moves by the operator's relative motion afterwards
    step = np.array([0.01, 0.0, 0.0])
    np.testing.assert_allclose(m.forward(x_new + step)[0], y_before + step)


def test_engage_with_an_explicit_pair_or_offset() -> None:
    m = DirectMapping()
    m.clutch(y_remote=[1.0, 1.0, 1.0])
    np.testing.assert_array_equal(m.held, [1.0, 1.0, 1.0])
    m.engage([0.0, 0.5, 0.0], [0.2, 0.2, 0.2])
    np.testing.assert_allclose(m.offset, [0.2, -0.3, 0.2])
    m.engage(offset=[0.0, 0.0, 1.0])
    np.testing.assert_allclose(m.forward([0.0, 0.0, 0.0])[0], [0.0, 0.0, 1.0])
    assert m.held is None


def test_clutch_and_engage_misuse_is_refused() -> None:
    m = DirectMapping()
    with pytest.raises(MappingError, match="no remote position"):
        m.clutch()
    with pytest.raises(MappingError, match="x_local"):
        m.engage()
    with pytest.raises(MappingError, match="not both"):
        m.engage([0, 0, 0], offset=[0, 0, 0])
    with pytest.raises(MappingError, match="not clutched"):
        m.engage([0.0, 0.0, 0.0])
    with pytest.raises(MappingError, match="both X and Y"):
        DirectMapping(X=np.zeros((2, 3)))
    with pytest.raises(MappingError, match="offset"):
        DirectMapping(offset=[0.0, np.nan, 0.0])


def test_update_validates_and_keeps_the_offset() -> None:
    X, Y = paper_objects()
    m = DirectMapping(X, Y)
    offset = m.offset
    m.update(Y=Y + 0.1)
    np.testing.assert_allclose(m.Y, Y + 0.1)
    np.testing.assert_array_equal(m.offset, offset)  # the direct mapping does not adapt
    with pytest.raises(MappingError):
        m.update(Y=Y[:2])
    np.testing.assert_allclose(m.Y, Y + 0.1)
