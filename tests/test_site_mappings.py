"""MappingHolder: builds when both sets are known, refuses invalid sets and keeps the old map."""

import time

import numpy as np
import pytest

from telemap import ConfigError
from telemap.core.mappings import MappingHolder

X = np.array(
    [[0.40, 0.00, 0.00], [0.50, 0.20, 0.00], [0.60, -0.10, 0.05], [0.45, -0.20, 0.10],
     [0.55, 0.05, 0.20]]
)  # fmt: skip
Y = X + np.array([0.05, -0.03, 0.0])


def test_builds_once_both_sets_are_known_and_follows_moving_objects() -> None:
    events: list[str] = []
    h = MappingHolder("locally-linear", on_event=events.append)
    assert not h.set_objects(local=X)
    assert not h.ready
    assert h.set_objects(remote=Y)
    assert h.ready
    assert h.mapping is not None
    y, _ = h.mapping.forward(X[2], center=2)
    np.testing.assert_allclose(y, Y[2], atol=1e-12)
    moved = Y.copy()
    moved[3] += [0.0, 0.01, 0.0]
    assert h.set_objects(remote=moved)
    y, _ = h.mapping.forward(X[3], center=3)
    np.testing.assert_allclose(y, moved[3], atol=1e-12)
    assert any("built" in e for e in events)


def test_an_invalid_set_is_refused_with_its_reason_and_the_old_mapping_kept() -> None:
    events: list[str] = []
    h = MappingHolder("locally-linear", on_event=events.append)
    h.set_objects(local=X, remote=Y)
    before = h.mapping
    bad = Y.copy()
    bad[1] = bad[0]  # two objects at one place
    assert not h.set_objects(remote=bad)
    assert h.refused == 1
    assert h.mapping is before
    np.testing.assert_array_equal(h.remote_objects, Y)
    assert "refused" in events[-1]
    nan = Y.copy()
    nan[0, 0] = np.nan
    assert not h.set_objects(remote=nan)
    assert h.refused == 2
    y, _ = h.mapping.forward(X[0], center=0)
    np.testing.assert_allclose(y, Y[0], atol=1e-12)


def test_unknown_mapping_kind_is_refused() -> None:
    with pytest.raises(ConfigError, match="unknown mapping"):
        MappingHolder("teleportation")


def test_the_diffeomorphic_mapping_is_learnt_off_the_loop_and_swapped_in() -> None:
    events: list[str] = []
    h = MappingHolder("diffeomorphic", on_event=events.append)
    assert not h.set_objects(local=X, remote=Y)  # learning started, not finished
    deadline = time.monotonic() + 30
    while not h.ready and time.monotonic() < deadline:
        time.sleep(0.01)
    assert h.ready
    assert h.mapping is not None
    y, _ = h.mapping.forward(X[2])
    assert np.linalg.norm(y - Y[2]) < 0.01  # learnt to within its matching error
    assert any("learnt" in e for e in events)
    moved = Y.copy()
    moved[0] += [0.0, 0.02, 0.0]
    first = h.mapping
    assert not h.set_objects(remote=moved)  # relearning in the background; old one kept
    assert h.mapping is first
    while h.mapping is first and time.monotonic() < deadline:
        time.sleep(0.01)
        h.ready  # noqa: B018 - reading ready swaps a finished mapping in
    assert h.mapping is not first
    np.testing.assert_array_equal(h.remote_objects, moved)


def test_direct_mapping_needs_no_objects() -> None:
    h = MappingHolder("direct")
    assert h.ready


@pytest.mark.parametrize("learning_s", [0.0, 0.3])
def test_on_the_lockstep_clock_a_learning_swaps_in_at_its_tick_however_long_it_takes(
    learning_s: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A lockstep trial with the diffeomorphic mapping gave different rows in two runs:
    the learnt mapping came in at whichever tick the worker thread finished."""
    from telemap.core import mappings

    build = mappings.build_mapping

    def slow_build(*args: object, **kwargs: object) -> object:
        time.sleep(learning_s)
        return build(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(mappings, "build_mapping", slow_build)
    now = [10]
    events: list[str] = []
    h = MappingHolder("diffeomorphic", on_event=events.append, tick=lambda: now[0], learn_ticks=5)
    assert not h.set_objects(local=X, remote=Y)  # learning due at tick 15
    seen = []
    for k in range(10, 20):
        now[0] = k
        time.sleep(0.02 if learning_s == 0 else 0.0)  # the fast worker is done long before
        moved = Y + np.array([0.0, 0.001 * k, 0.0])
        h.set_objects(remote=moved)  # offered every tick: ignored while a learning runs
        seen.append(h.ready)
    assert seen == [False] * 5 + [True] * 5  # ready from tick 15 exactly
    assert events == ["mapping diffeomorphic learnt (in the background, due at this tick)"]
    # the newer set offered at tick 15 (after the swap) started the next learning:
    np.testing.assert_array_equal(h.remote_objects, Y)
    assert h.rebuilds == 1
    now[0] = 20
    assert h.ready
    assert h.rebuilds == 2
    np.testing.assert_allclose(h.remote_objects, Y + np.array([0.0, 0.015, 0.0]))


def test_on_the_lockstep_clock_a_refused_learning_is_told_at_its_tick() -> None:
    now = [0]
    events: list[str] = []
    h = MappingHolder("diffeomorphic", on_event=events.append, tick=lambda: now[0], learn_ticks=3)
    bad = Y.copy()
    bad[1] = bad[0]
    h.set_objects(local=X, remote=bad)
    time.sleep(0.2)  # the worker has refused it by now
    now[0] = 2
    assert not h.ready
    assert h.refused == 0  # not before its tick
    now[0] = 3
    assert not h.ready
    assert h.refused == 1
    assert "refused" in events[-1]
