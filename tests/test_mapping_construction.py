"""The fast chart construction equals a straightforward one, on many random configurations.

The rebuild (``telemap.mapping._charts`` and the modules it builds on) checks charts with
memoized local sectors, one pass over the remote angles, incremental reprojection and
safe-radius certificates. Here it is compared with an independent, plain numpy
implementation of conventions 2 and 4 (written from the issue's wording, not from the
modules), with their own reference path ``telemap.mapping._checks.evaluate`` (which also
words the errors), and, for updates, with mappings built afresh.
Sets are drawn valid and invalid alike: small and large remote noise, swapped objects,
objects put on an axis, coplanar sets.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from telemap.mapping import LocallyLinearMapping, MappingError
from telemap.mapping._certificates import certificate, safe_radius2
from telemap.mapping._charts import ChartSet
from telemap.mapping._checks import distortion, evaluate
from telemap.mapping._projection import Side
from telemap.mapping.base import object_set

TOL = 1e-3  # AXIS_TOL and ANGLE_TOL_RAD of the module, as the conventions use them
NEAR = 1e-9  # quantities this close to a threshold are not compared (rounding may differ)


def _reference(
    X: np.ndarray, Y: np.ndarray, n1: int, n2: int, rest: list[int]
) -> tuple[float | None, float]:
    """(ρ or None if the chart is invalid, distance of the decision to a threshold)."""
    near = math.inf

    def project(P: np.ndarray) -> tuple[np.ndarray, bool]:
        nonlocal near
        z = P[n2] - P[n1]
        z = z / np.linalg.norm(z)
        e = np.eye(3)[int(np.argmin(np.abs(z)))]
        u = e - (e @ z) * z
        u /= np.linalg.norm(u)
        v = np.cross(z, u)
        Q = P[rest] - P[n1]
        perp = np.hypot(Q @ u, Q @ v) / np.linalg.norm(Q, axis=1)  # sine to the axis
        near = min(near, float(np.min(np.abs(perp - TOL))))
        return np.arctan2(Q @ v, Q @ u), bool(np.any(perp < TOL))

    thL, on_axis_l = project(X)
    thR, on_axis_r = project(Y)
    if on_axis_l or on_axis_r:
        return None, near
    order = np.argsort(thL, kind="stable")
    order_r = np.argsort(thR, kind="stable")
    s = list(order_r).index(order[0])
    same_cyclic_order = list(np.roll(order_r, -s)) == list(order)
    wl = np.diff(np.r_[thL[order[-1]] - 2 * np.pi, thL[order]])
    wr = np.diff(np.r_[thR[order[-1]], thR[order]]) % (2 * np.pi)
    forbidden = np.array([0.0, np.pi, 2 * np.pi])
    gap_l = np.min(np.abs(wl[:, None] - forbidden), axis=1)
    gap_r = np.min(np.abs(wr[:, None] - forbidden), axis=1)
    near = min(near, float(np.min(np.abs(gap_l - TOL))), float(np.min(np.abs(gap_r - TOL))))
    if not same_cyclic_order or np.any(gap_l <= TOL) or np.any(gap_r <= TOL):
        return None, near
    if np.any((wl > np.pi) != (wr > np.pi)):  # this sector's map would fold space
        return None, near
    return float(np.sum(np.exp(np.abs(np.log(wl / wr))))), near


def _configuration(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A random pair of object sets, often invalid: noise, swaps, an object on an axis."""
    X = rng.uniform(-0.3, 0.3, (n, 3))
    Y = X + rng.normal(0.0, rng.choice([0.005, 0.03, 0.1, 0.3]), X.shape) + 0.2
    kind = rng.integers(6)
    if kind == 0:  # two remote objects swapped: a different order around most axes
        i, j = rng.choice(n, 2, replace=False)
        Y[[i, j]] = Y[[j, i]]
    elif kind == 1:  # a local object on the axis of two others
        i, j, k = rng.choice(n, 3, replace=False)
        X[k] = X[i] + rng.uniform(0.3, 1.7) * (X[j] - X[i])
    elif kind == 2:  # a remote object near an axis (within or beyond the tolerance)
        i, j, k = rng.choice(n, 3, replace=False)
        Y[k] = Y[i] + 0.5 * (Y[j] - Y[i]) + rng.normal(0.0, 2e-4, 3)
    return X, Y


def _sides(X: np.ndarray, Y: np.ndarray) -> tuple[Side, Side]:
    return Side(X.tolist()), Side(Y.tolist())


def test_fast_check_equals_the_reference_path_and_an_independent_one() -> None:
    rng = np.random.default_rng(100)
    counts = {"valid": 0, "invalid": 0, "near": 0}
    for _ in range(300):
        n = int(rng.integers(4, 9))
        X, Y = _configuration(rng, n)
        sx, sy = _sides(X, Y)
        for n1 in range(n):
            for n2 in range(n):
                if n2 == n1:
                    continue
                rest = [k for k in range(n) if k not in (n1, n2)]
                fast = distortion(sx, sy, n1, n2, rest, (n1, n2, len(rest)))
                slow = evaluate(sx, sy, n1, n2, rest)
                # the module's two paths agree exactly: validity and ρ bit for bit
                if isinstance(slow, str):
                    assert fast == math.inf, slow
                else:
                    assert fast == slow[0]
                rho, near = _reference(X, Y, n1, n2, rest)
                if near < NEAR:
                    counts["near"] += 1
                    continue
                if rho is None:
                    assert fast == math.inf
                    counts["invalid"] += 1
                else:
                    assert fast == pytest.approx(rho, rel=1e-9)
                    counts["valid"] += 1
    assert counts["valid"] > 1000
    assert counts["invalid"] > 1000
    assert counts["near"] < 10


def _reference_mapping(
    X: np.ndarray, Y: np.ndarray, neighbors: int | None
) -> list[tuple[list[int], int, float, bool]] | None:
    """Per centre (objects used, best axis, its ρ, whether the best is a near tie), or
    None when some centre has no valid chart."""
    n = len(X)
    out = []
    for n1 in range(n):
        near_first = np.argsort(np.linalg.norm(X - X[n1], axis=1), kind="stable")[1:]
        sizes = [n - 1] if neighbors is None else range(min(neighbors, n - 1), 2, -1)
        for size in sizes:
            members = sorted(near_first[:size].tolist())
            rhos = {}
            for n2 in members:
                rho, _ = _reference(X, Y, n1, n2, [k for k in members if k != n2])
                if rho is not None:
                    rhos[n2] = rho
            if rhos:
                ranked = sorted(rhos.values())
                best = min(rhos, key=rhos.__getitem__)  # the first on ties, as members
                tie = len(ranked) > 1 and ranked[1] - ranked[0] < 1e-9 * ranked[0]
                out.append((members, best, rhos[best], tie))
                break
        else:
            return None
    return out


def _sector_map_reference(
    X: np.ndarray, Y: np.ndarray, n1: int, n2: int, objects: list[int], p: np.ndarray
) -> np.ndarray:
    """β α⁻¹ (p − x_n1) + y_n1 for the sector of p, found among the sorted local angles."""
    z = X[n2] - X[n1]
    z /= np.linalg.norm(z)
    e = np.eye(3)[int(np.argmin(np.abs(z)))]
    u = e - (e @ z) * z
    u /= np.linalg.norm(u)
    v = np.cross(z, u)
    rest = [k for k in objects if k != n2]
    th = np.arctan2((X[rest] - X[n1]) @ v, (X[rest] - X[n1]) @ u)
    order = np.argsort(th)
    phi = np.arctan2((p - X[n1]) @ v, (p - X[n1]) @ u)
    k = int(np.searchsorted(th[order], phi, side="right")) - 1  # -1: the wrap-around sector
    c, d = rest[order[k]], rest[order[(k + 1) % len(rest)]]
    alpha = np.column_stack([X[n2] - X[n1], X[c] - X[n1], X[d] - X[n1]])
    beta = np.column_stack([Y[n2] - Y[n1], Y[c] - Y[n1], Y[d] - Y[n1]])
    return beta @ np.linalg.solve(alpha, p - X[n1]) + Y[n1]


@pytest.mark.parametrize("neighbors", [None, 4])
def test_mappings_equal_the_independent_construction(neighbors: int | None) -> None:
    rng = np.random.default_rng(101 if neighbors is None else 102)
    built = refused = 0
    for _ in range(150):
        n = int(rng.integers(4, 8)) if neighbors is None else int(rng.integers(6, 11))
        X, Y = _configuration(rng, n)
        ref = _reference_mapping(X, Y, neighbors)
        if ref is None:
            with pytest.raises(MappingError, match="no valid chart around object"):
                LocallyLinearMapping(X, Y, neighbors=neighbors)
            refused += 1
            continue
        m = LocallyLinearMapping(X, Y, neighbors=neighbors)
        built += 1
        for c, (members, axis, rho, tie) in enumerate(ref):
            assert m.chart_objects(c) == members
            if not tie:
                assert m.axis_of(c) == axis
                assert m.distortion(c) == pytest.approx(rho, rel=1e-9)
                for p in rng.uniform(-0.5, 0.5, (5, 3)):
                    expected = _sector_map_reference(X, Y, c, axis, members, p)
                    np.testing.assert_allclose(m.forward(p, center=c)[0], expected, atol=1e-9)
    assert built > 20
    assert refused > 20


@pytest.mark.parametrize("neighbors", [None, 4])
def test_updates_equal_fresh_constructions_for_small_and_large_moves(
    neighbors: int | None,
) -> None:
    """Covers the incremental paths of a rebuild: reprojection of moved objects, the
    previous axis first, certificates (small moves) and their fallbacks (large moves)."""
    rng = np.random.default_rng(103 if neighbors is None else 104)
    n = 6 if neighbors is None else 9
    for trial in range(6):
        while True:
            X = rng.uniform(-0.3, 0.3, (n, 3))
            Y = X + rng.normal(0.0, 0.01, X.shape)
            try:
                m = LocallyLinearMapping(X, Y, neighbors=neighbors)
                break
            except MappingError:
                continue
        P = rng.uniform(-0.4, 0.4, (50, 3))
        failures = 0
        for step in range(60):
            X2, Y2 = X.copy(), Y.copy()
            k = int(rng.integers(n))
            size = [1e-4, 1e-3, 1e-2, 0.1][step % 4]
            if step % 7 == 6:
                X2[k] += rng.normal(0.0, size, 3)
            else:
                Y2[k] += rng.normal(0.0, size, 3)
            if step % 3 == 0:
                m.forward(P[step % 50], center=int(rng.integers(n)))  # a centre in use
            try:
                fresh = LocallyLinearMapping(X2, Y2, neighbors=neighbors)
            except MappingError as exc:
                with pytest.raises(MappingError) as info:
                    m.update(X2, Y2)
                # the same centre and reasons (an update lists the previous axis first)
                got, want = (
                    [part.split(" (with its ")[0] for part in str(e).split(": ", 1)]
                    for e in (info.value, exc)
                )
                assert got[0] == want[0]
                if "more axes" not in want[1]:
                    assert sorted(got[1].split("; ")) == sorted(want[1].split("; "))
                failures += 1
                continue
            m.update(X2, Y2)
            X, Y = X2, Y2
            for c in range(n):
                assert m.axis_of(c) == fresh.axis_of(c)
                assert m.chart_objects(c) == fresh.chart_objects(c)
                assert m.distortion(c) == fresh.distortion(c)
                np.testing.assert_array_equal(m.forward_batch(P, c), fresh.forward_batch(P, c))
                np.testing.assert_array_equal(m.backward_batch(P, c), fresh.backward_batch(P, c))
        assert failures < 40, trial


def test_objects_within_their_safe_radius_keep_a_chart_valid() -> None:
    """The certificates are sound: every object moved (all at once, each in a random
    direction) by just under its safe radius leaves the chart valid for the exact check."""
    rng = np.random.default_rng(105)
    checked = 0
    for _ in range(200):
        n = int(rng.integers(4, 9))
        X = rng.uniform(-0.3, 0.3, (n, 3))
        Y = X + rng.normal(0.0, 0.05, X.shape)
        try:
            cs = ChartSet(object_set(X, "local"), object_set(Y, "remote"), None, None)
        except MappingError:
            continue
        for n1 in range(n):
            n2, rest, key = cs.valid[n1]
            assert distortion(cs.side_x, cs.side_y, n1, n2, rest, key) < math.inf
            cert = certificate(cs.side_x, cs.side_y, rest, key)
            radii = [math.sqrt(safe_radius2(cert, n1, k)) for k in rest]
            for _ in range(3):
                moved = Y.copy()
                for k, r in zip(rest, radii, strict=True):
                    step = rng.normal(0.0, 1.0, 3)
                    moved[k] += 0.999 * r * step / np.linalg.norm(step)
                res = evaluate(Side(X.tolist()), Side(moved.tolist()), n1, n2, rest)
                assert not isinstance(res, str), res
                checked += 1
    assert checked > 1000
