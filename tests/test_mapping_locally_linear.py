"""The locally linear mapping: exact at the objects, exact inverse per chart, orientation
preserving, continuous, stateful centre with hysteresis, validated objects and updates."""

from __future__ import annotations

import numpy as np
import pytest

from telemap.mapping import Chart, LocallyLinearMapping, MappingError


def random_pair(seed: int, n: int = 5, noise_m: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """A valid (X, Y) pair: local objects in a 0.6 m box, remote = local + noise."""
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        X = rng.uniform(-0.3, 0.3, (n, 3))
        Y = X + rng.normal(0.0, noise_m, (n, 3)) + np.array([0.1, -0.2, 0.05])
        try:
            LocallyLinearMapping(X, Y)
        except MappingError:
            continue
        return X, Y
    raise RuntimeError("no valid configuration found")


SEEDS = [0, 1, 2, 3]


@pytest.fixture(params=SEEDS)
def pair(request: pytest.FixtureRequest) -> tuple[np.ndarray, np.ndarray]:
    return random_pair(request.param, n=5 + request.param)


def test_objects_map_exactly_for_every_centre(pair: tuple[np.ndarray, np.ndarray]) -> None:
    X, Y = pair
    m = LocallyLinearMapping(X, Y)
    for c in range(len(X)):
        for i in range(len(X)):
            y, _ = m.forward(X[i], center=c)
            np.testing.assert_allclose(y, Y[i], atol=1e-9)
            x, _ = m.backward(Y[i], center=c)
            np.testing.assert_allclose(x, X[i], atol=1e-9)


def test_backward_inverts_forward_with_the_same_centre(pair: tuple[np.ndarray, np.ndarray]) -> None:
    X, Y = pair
    m = LocallyLinearMapping(X, Y)
    rng = np.random.default_rng(10)
    for _ in range(300):
        x = rng.uniform(-0.6, 0.6, 3)
        xd = rng.normal(0.0, 1.0, 3)
        c = int(rng.integers(len(X)))
        y, yd = m.forward(x, xd, center=c)
        assert yd is not None
        x2, xd2 = m.backward(y, yd, center=c)
        np.testing.assert_allclose(x2, x, atol=1e-9)
        np.testing.assert_allclose(xd2, xd, atol=1e-9)
        # and the other way round
        y2, _ = m.forward(*m.backward(x, None, center=c)[:1], center=c)
        np.testing.assert_allclose(y2, x, atol=1e-9)


def test_every_sector_map_preserves_orientation(pair: tuple[np.ndarray, np.ndarray]) -> None:
    X, Y = pair
    m = LocallyLinearMapping(X, Y)
    rng = np.random.default_rng(11)
    for _ in range(300):
        x = rng.uniform(-0.8, 0.8, 3)
        c = int(rng.integers(len(X)))
        J = m.jacobian(x, c)
        assert np.linalg.det(J) > 0.0
        # the velocity map is that same matrix
        _, yd = m.forward(x, np.eye(3)[0], center=c)
        np.testing.assert_allclose(yd, J[:, 0], atol=1e-12)


def test_velocity_equals_the_finite_difference_jacobian(
    pair: tuple[np.ndarray, np.ndarray],
) -> None:
    X, Y = pair
    m = LocallyLinearMapping(X, Y)
    rng = np.random.default_rng(12)
    h = 1e-6
    checked = 0
    for _ in range(200):
        x = rng.uniform(-0.5, 0.5, 3)
        xd = rng.normal(0.0, 1.0, 3)
        c = int(rng.integers(len(X)))
        _, yd = m.forward(x, xd, center=c)
        chart = m.chart
        yp, _ = m.forward(x + h * xd, center=c)
        same_p = m.chart == chart
        ym, _ = m.forward(x - h * xd, center=c)
        if not (same_p and m.chart == chart):
            continue  # a sector boundary lies within h: the map is not differentiable there
        np.testing.assert_allclose((yp - ym) / (2 * h), yd, atol=1e-6)
        checked += 1
    assert checked > 150


def test_small_steps_never_jump_across_sector_boundaries(
    pair: tuple[np.ndarray, np.ndarray],
) -> None:
    X, Y = pair
    m = LocallyLinearMapping(X, Y)
    rng = np.random.default_rng(13)
    crossings = 0
    norms: dict[Chart | None, float] = {}
    for c in range(len(X)):
        a, b = rng.uniform(-0.6, 0.6, (2, 3))
        line = a + np.linspace(0.0, 1.0, 2001)[:, None] * (b - a)
        step = np.linalg.norm(b - a) / 2000
        prev_y, prev_chart = None, None
        for p in line:
            y, _ = m.forward(p, center=c)
            chart = m.chart
            if chart not in norms:
                norms[chart] = float(np.linalg.norm(m.jacobian(p, c), 2))
            if prev_y is not None:
                bound = (norms[chart] + norms[prev_chart]) * step * (1 + 1e-9)
                assert np.linalg.norm(y - prev_y) <= bound
                crossings += chart != prev_chart
            prev_y, prev_chart = y, chart
    assert crossings > 0  # the lines did cross sector boundaries


def test_batch_equals_single_point_form(pair: tuple[np.ndarray, np.ndarray]) -> None:
    X, Y = pair
    m = LocallyLinearMapping(X, Y)
    rng = np.random.default_rng(14)
    P = rng.uniform(-0.6, 0.6, (400, 3))
    centres = rng.integers(0, len(X), 400)
    single = np.array([m.forward(p, center=int(c))[0] for p, c in zip(P, centres, strict=True)])
    np.testing.assert_allclose(m.forward_batch(P, centres), single, atol=1e-12)
    np.testing.assert_allclose(m.backward_batch(single, centres), P, atol=1e-9)
    one = np.array([m.forward(p, center=2)[0] for p in P])
    np.testing.assert_allclose(m.forward_batch(P, 2), one, atol=1e-12)
    nearest = np.argmin(np.linalg.norm(P[:, None] - X[None], axis=2), axis=1)
    np.testing.assert_allclose(m.forward_batch(P), m.forward_batch(P, nearest), atol=0)
    assert m.forward_batch(np.empty((0, 3))).shape == (0, 3)


def test_identical_workspaces_give_the_identity() -> None:
    X, _ = random_pair(5)
    m = LocallyLinearMapping(X, X)
    P = np.random.default_rng(15).uniform(-1, 1, (200, 3))
    np.testing.assert_allclose(m.forward_batch(P), P, atol=1e-12)
    assert m.distortion(0) == pytest.approx(len(X) - 2)


def test_result_does_not_depend_on_the_local_frame() -> None:
    """A rigid motion of the local workspace (which changes every chart's reference axis,
    i.e. the choice of n3) composes with the mapping: Φ'(R x + t) = Φ(x)."""
    X, Y = random_pair(6)
    theta = 0.7
    R = np.array(
        [[np.cos(theta), -np.sin(theta), 0.0], [np.sin(theta), np.cos(theta), 0.0], [0, 0, 1]]
    ) @ np.array([[1, 0, 0], [0, np.cos(1.1), -np.sin(1.1)], [0, np.sin(1.1), np.cos(1.1)]])
    t = np.array([0.3, -1.0, 0.2])
    m = LocallyLinearMapping(X, Y)
    m2 = LocallyLinearMapping(X @ R.T + t, Y)
    P = np.random.default_rng(16).uniform(-0.6, 0.6, (300, 3))
    for c in range(len(X)):
        assert m.axis_of(c) == m2.axis_of(c)
        np.testing.assert_allclose(
            m2.forward_batch(P @ R.T + t, c), m.forward_batch(P, c), atol=1e-9
        )


def test_centre_starts_nearest_and_switches_only_within_threshold() -> None:
    X, Y = random_pair(7)
    m = LocallyLinearMapping(X, Y, threshold=0.02)
    assert m.center is None
    assert m.chart is None
    start = X[0] + 0.001
    m.forward(start)
    assert m.center == 0
    # walk straight to object 1: the centre stays 0 until within 2 cm of object 1
    for s in np.linspace(0.0, 1.0, 501):
        p = start + s * (X[1] - start)
        m.forward(p)
        expected = 1 if np.linalg.norm(p - X[1]) < 0.02 else 0
        if m.center != 0:
            assert expected == 1
        if expected == 1:
            assert m.center == 1
    # walking back halfway keeps centre 1 (hysteresis), though object 0 may be nearer
    m.forward(X[1] + 0.7 * (X[0] - X[1]))
    assert m.center == 1


def test_explicit_centre_is_stateless_and_reported() -> None:
    X, Y = random_pair(8)
    m = LocallyLinearMapping(X, Y, threshold=0.01)
    m.forward(X[0])
    assert m.center == 0
    m.forward(X[3], center=2)
    assert m.center == 2
    chart = m.chart
    assert isinstance(chart, Chart)
    assert chart.n1 == 2
    assert chart.n2 == m.axis_of(2)
    # the hysteresis state was untouched: a point between objects keeps centre 0
    m.forward(0.5 * (X[0] + X[4]))
    assert m.center == 0
    # backward selects among the remote objects
    m.backward(Y[3])
    assert m.center == 3


def test_select_center_reports_without_mapping() -> None:
    X, Y = random_pair(9)
    m = LocallyLinearMapping(X, Y, threshold=0.01)
    assert m.select_center(X[2] + 0.001) == 2
    mid = 0.5 * (X[2] + X[1])
    assert m.select_center(X[1], commit=False) == 1
    assert m.select_center(mid) == 2  # the uncommitted query did not move the centre
    assert m.select_center(X[1]) == 1
    assert m.select_center(Y[4], side="remote") == 4
    with pytest.raises(MappingError, match="side"):
        m.select_center(X[0], side="elsewhere")


def test_chart_report_names_the_sector_of_the_point() -> None:
    X, Y = random_pair(10)
    m = LocallyLinearMapping(X, Y)
    rng = np.random.default_rng(17)
    for _ in range(100):
        c = int(rng.integers(len(X)))
        y, _ = m.forward(rng.uniform(-0.5, 0.5, 3), center=c)
        ch = m.chart
        assert ch is not None
        assert ch.n1 == c
        m.backward(y, center=c)
        assert m.chart == ch  # backward finds the same sector on the remote side
    with pytest.raises(MappingError, match="distinct"):
        Chart(0, 0, 1, 2)
    with pytest.raises(MappingError, match="non-negative"):
        Chart(0, 1, -2, 3)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda X, Y: (X[:3], Y[:3]), "at least 4 objects"),
        (lambda X, Y: (X, Y[:4]), "same shape"),
        (lambda X, Y: (X[:, :2], Y[:, :2]), "shape"),
        (
            lambda X, Y: (np.where(np.arange(15).reshape(5, 3) == 7, np.nan, X), Y),
            r"X.*\[2\].*finite",
        ),
        (lambda X, Y: (X, np.vstack([Y[:4], Y[1:2]])), "objects 1 and 4 .* remote workspace"),
        (lambda X, Y: (np.c_[X[:, :2], np.zeros(5)], Y), "local objects are coplanar"),
        (lambda X, Y: (X, np.c_[Y[:, :2], np.ones(5)]), "remote objects are coplanar"),
        (lambda X, Y: (np.outer(np.arange(5.0), [0.1, 0.2, 0.3]), Y), "collinear.*on the axis"),
        (lambda X, Y: (X, "not numbers"), "array of numbers"),
    ],
)
def test_invalid_objects_are_refused_with_a_reason(mutate, match: str) -> None:  # type: ignore[no-untyped-def]
    X, Y = random_pair(11)
    Xb, Yb = mutate(X.copy(), Y.copy())
    with pytest.raises(MappingError, match=match):
        LocallyLinearMapping(Xb, Yb)


def test_a_different_angular_order_is_named() -> None:
    # object 4 sits on the other side of the others in the remote workspace
    X = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0.5], [0, 1, 0.3], [-1, -0.2, 0.6]], float)
    Y = X.copy()
    Y[[2, 3]] = Y[[3, 2]]  # swapping two objects reverses their order around every axis
    with pytest.raises(MappingError, match="different angular order"):
        LocallyLinearMapping(X, Y)


def test_failed_update_keeps_the_previous_mapping() -> None:
    X, Y = random_pair(12)
    m = LocallyLinearMapping(X, Y)
    p = np.array([0.05, -0.1, 0.02])
    before, _ = m.forward(p, center=1)
    for bad in (Y[:3], np.full_like(Y, np.nan), np.vstack([Y[:4], Y[:1]])):
        with pytest.raises(MappingError):
            m.update(Y=bad)
        after, _ = m.forward(p, center=1)
        np.testing.assert_array_equal(after, before)
        np.testing.assert_array_equal(m.Y, Y)


def test_update_rebuilds_the_charts_for_moved_objects() -> None:
    X, Y = random_pair(13)
    m = LocallyLinearMapping(X, Y)
    m.forward(X[2])
    Y2 = Y.copy()
    Y2[2] += [0.02, -0.01, 0.015]
    m.update(Y=Y2)
    for c in range(len(X)):
        np.testing.assert_allclose(m.forward(X[2], center=c)[0], Y2[2], atol=1e-9)
    np.testing.assert_array_equal(m.Y, Y2)
    X3, Y3 = random_pair(14, n=7)
    m.update(X3, Y3)  # a different number of objects resets the centre
    assert m.n_objects == 7
    assert m.center is None
    np.testing.assert_allclose(m.forward(X3[6])[0], Y3[6], atol=1e-9)


def test_object_sets_are_read_only_copies() -> None:
    X, Y = random_pair(15)
    m = LocallyLinearMapping(X, Y)
    X[0] += 1.0  # the caller's array is not shared
    assert not np.allclose(m.X[0], X[0])
    with pytest.raises(ValueError, match="read-only"):
        m.X[0, 0] = 5.0


def test_bad_points_centres_and_options_are_refused() -> None:
    X, Y = random_pair(16)
    m = LocallyLinearMapping(X, Y)
    with pytest.raises(MappingError, match=r"shape \(3,\)"):
        m.forward([1.0, 2.0])
    with pytest.raises(MappingError, match="finite"):
        m.backward([1.0, np.inf, 0.0])
    with pytest.raises(MappingError, match="xdot"):
        m.forward([0.0, 0.0, 0.0], [np.nan, 0, 0])
    for bad in (5, -1, 1.5, True, "0"):
        with pytest.raises(MappingError, match="center"):
            m.forward(X[0], center=bad)  # type: ignore[arg-type]
    assert m.forward(X[1], center=np.int64(1))[0] == pytest.approx(Y[1])
    with pytest.raises(MappingError, match="center"):
        m.forward_batch(X, np.array([0, 1]))
    with pytest.raises(MappingError, match="threshold"):
        LocallyLinearMapping(X, Y, threshold=-1.0)
    with pytest.raises(MappingError, match="neighbors"):
        LocallyLinearMapping(X, Y, neighbors=2)


def test_neighbors_maps_configurations_refused_globally() -> None:
    """Beyond the paper: a far object out of order breaks every global chart but not the
    charts built from each centre's nearest objects."""
    rng = np.random.default_rng(18)
    found = 0
    fallbacks = 0
    for _ in range(200):
        X = rng.uniform(-0.4, 0.4, (14, 3))
        Y = X + rng.normal(0.0, 0.04, X.shape)
        try:
            LocallyLinearMapping(X, Y)
            continue
        except MappingError:
            pass
        try:
            m = LocallyLinearMapping(X, Y, neighbors=5)
        except MappingError:
            continue
        found += 1
        d = np.linalg.norm(X[:, None] - X[None], axis=2)
        for c in range(len(X)):
            used = m.chart_objects(c)
            assert 3 <= len(used) <= 5
            # a neighbourhood of the k nearest objects, k as large as gives a valid chart
            assert set(used) == set(np.argsort(d[c])[1 : len(used) + 1].tolist())
            fallbacks += len(used) < 5
            for j in [c, *used]:
                np.testing.assert_allclose(m.forward(X[j], center=c)[0], Y[j], atol=1e-9)
        P = rng.uniform(-0.5, 0.5, (100, 3))
        for c in range(len(X)):
            np.testing.assert_allclose(m.backward_batch(m.forward_batch(P, c), c), P, atol=1e-9)
        if found >= 3 and fallbacks:
            break
    assert found >= 3
    assert fallbacks > 0  # some centre fell back to a smaller neighbourhood


@pytest.mark.parametrize("neighbors", [None, 4])
def test_updated_mapping_equals_a_freshly_built_one(neighbors: int | None) -> None:
    """The caches reused across updates never change the result."""
    X, Y = random_pair(19, n=8, noise_m=0.01)
    m = LocallyLinearMapping(X, Y, neighbors=neighbors)
    rng = np.random.default_rng(20)
    P = rng.uniform(-0.4, 0.4, (200, 3))
    checked = 0
    for step in range(40):
        X2, Y2 = X.copy(), Y.copy()
        k = int(rng.integers(len(X)))
        if step % 5 == 4:
            X2[k] += rng.normal(0.0, 0.005, 3)  # now and then a local object moves
        else:
            Y2[k] += rng.normal(0.0, 0.005, 3)
        try:
            fresh = LocallyLinearMapping(X2, Y2, neighbors=neighbors)
        except MappingError:
            with pytest.raises(MappingError):
                m.update(X2, Y2)
            continue
        m.forward(P[step], center=step % len(X))  # use some centre before updating
        m.update(X2, Y2)
        X, Y = X2, Y2
        for c in range(len(X)):
            assert m.axis_of(c) == fresh.axis_of(c)
            assert m.chart_objects(c) == fresh.chart_objects(c)
            np.testing.assert_array_equal(m.forward_batch(P, c), fresh.forward_batch(P, c))
        checked += 1
    assert checked > 30
