"""Chart construction: the validity rules of single charts, neighbourhoods, cache reuse."""

from __future__ import annotations

import numpy as np

from telemap.mapping._charts import ChartSet, _neighbourhoods
from telemap.mapping._checks import evaluate
from telemap.mapping._projection import Side
from telemap.mapping.base import object_set


def _ring(angles_deg: list[float], height: float = 0.3) -> list[tuple[float, float, float]]:
    """Centre at the origin, axis object on z, the others on a ring around the axis."""
    ring = [(np.cos(np.radians(a)), np.sin(np.radians(a)), height) for a in angles_deg]
    return [(0.0, 0.0, 0.0), (0.0, 0.0, 1.0), *ring]


def test_a_folding_sector_is_refused() -> None:
    # objects 2 and 3 split the plane 200°/160° locally but 160°/200° remotely
    reason = evaluate(Side(_ring([0, 200])), Side(_ring([0, 160])), 0, 1, [2, 3])
    assert isinstance(reason, str)
    assert "fold" in reason
    assert "objects 2 and 3" in reason or "objects 3 and 2" in reason


def test_same_cyclic_order_is_accepted_whatever_the_starting_object() -> None:
    local = Side(_ring([10, 100, 200, 300]))
    # the same cyclic order, rotated by 170°: the sorted orders start at different objects
    remote = Side(_ring([180, 270, 10, 110]))
    res = evaluate(local, remote, 0, 1, [2, 3, 4, 5])
    assert not isinstance(res, str)
    rho = res[0]
    assert rho >= 4.0  # each of the 4 sectors contributes exp(|ln r|) >= 1


def test_a_different_order_and_an_object_on_the_axis_are_named() -> None:
    local = Side(_ring([10, 100, 200, 300]))
    swapped = Side(_ring([10, 200, 100, 300]))
    reason = evaluate(local, swapped, 0, 1, [2, 3, 4, 5])
    assert isinstance(reason, str)
    assert "different angular order around axis 0→1 in the remote workspace" in reason
    on_axis = _ring([10, 100, 200])
    on_axis[3] = (0.0, 0.0, 0.5)
    reason = evaluate(Side(on_axis), local, 0, 1, [2, 3, 4])
    assert reason == "object 3 lies on the axis 0→1 in the local workspace"


def test_undistorted_charts_have_the_smallest_distortion() -> None:
    ring = Side(_ring([10, 100, 200, 300]))
    res = evaluate(ring, ring, 0, 1, [2, 3, 4, 5])
    assert not isinstance(res, str)
    assert res[0] == 4.0


def test_neighbourhoods_shrink_from_k_to_three_nearest() -> None:
    objects = [(float(i) ** 1.5, 0.1 * i, 0.0) for i in range(8)]
    hoods = _neighbourhoods(objects, 5)
    assert [len(h) for h in hoods[0]] == [5, 4, 3]
    assert hoods[0][0] == [1, 2, 3, 4, 5]  # object 0's nearest are 1..5
    assert hoods[0][-1] == [1, 2, 3]
    assert _neighbourhoods(objects, None)[2] == [[0, 1, 3, 4, 5, 6, 7]]
    assert [len(h) for h in _neighbourhoods(objects[:5], 8)[0]] == [4, 3]


def test_a_snapshot_reuses_the_unchanged_side() -> None:
    rng = np.random.default_rng(3)
    X = object_set(rng.uniform(-0.3, 0.3, (5, 3)), "local")
    Y = object_set(X + rng.normal(0.0, 0.01, X.shape), "remote")
    first = ChartSet(X, Y, None, 0)
    moved = np.array(Y)
    moved[4] += 0.002
    second = ChartSet(X, object_set(moved, "remote"), None, 0, first)
    assert second.side_x is first.side_x  # local projections are shared
    assert second.side_y is not first.side_y
    assert second.side_y.changed == {4}
    same = ChartSet(X, Y, None, 0, first)
    assert same.side_y is first.side_y
