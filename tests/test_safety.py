"""Watchdog and engagement: stale peers are held, re-engagement never steps the target."""

import itertools

import numpy as np
import pytest

from telemap import ConfigError
from telemap.core.safety import Engagement, EngagementConfig, PeerWatchdog, Phase
from telemap.robot.min_jerk import min_jerk

MS = 1_000_000


def test_watchdog_goes_stale_after_the_gap_and_ignores_old_sequence_numbers() -> None:
    wd = PeerWatchdog(50 * MS)
    assert not wd.fresh(0)
    assert wd.observe(seq=1, receive_ns=0)
    assert wd.fresh(50 * MS)
    assert not wd.fresh(51 * MS)
    assert wd.stale_events == 1
    # A duplicate or older sample does not refresh the peer.
    assert not wd.observe(seq=1, receive_ns=60 * MS)
    assert not wd.observe(seq=0, receive_ns=60 * MS)
    assert not wd.fresh(60 * MS)
    assert wd.observe(seq=2, receive_ns=70 * MS)
    assert wd.fresh(70 * MS)
    assert wd.gap_ns(80 * MS) == 10 * MS


def test_min_jerk_is_monotone_from_zero_to_one() -> None:
    s = [min_jerk(t)[0] for t in np.linspace(-0.5, 1.5, 201)]
    assert s[0] == 0.0
    assert s[-1] == 1.0
    assert all(b >= a for a, b in itertools.pairwise(s))


def _run(eng: Engagement, fresh: list[bool], x: np.ndarray, mapped: np.ndarray, dt: float):
    out = np.zeros(3)
    targets, phases = [], []
    for k, f in enumerate(fresh):
        eng.update(k * dt, f, x)
        targets.append(eng.target(mapped, out).copy())
        phases.append(eng.phase)
    return np.array(targets), phases


def test_engaging_ramps_without_a_step_and_holding_keeps_the_pose() -> None:
    eng = Engagement(EngagementConfig(ramp_s=0.2, fade_s=0.05))
    x = np.array([0.4, 0.0, 0.3])
    mapped = np.array([0.5, 0.1, 0.3])
    fresh = [False] * 10 + [True] * 400 + [False] * 100
    targets, phases = _run(eng, fresh, x, mapped, dt=1e-3)
    steps = np.linalg.norm(np.diff(targets, axis=0), axis=1)
    # While engaging, the target moves at most by the ramp's peak speed times dt.
    peak = 1.875 * np.linalg.norm(mapped - x) / 0.2 * 1e-3
    assert steps[:409].max() <= peak + 1e-12
    assert phases[9] is Phase.WAITING
    assert phases[300] is Phase.ENGAGED
    np.testing.assert_allclose(targets[300], mapped)
    assert phases[-1] is Phase.HOLDING
    np.testing.assert_allclose(targets[-1], x)  # holds the pose where it went stale
    assert eng.gain_scale == 0.0  # coupling faded out
    assert eng.holds == 1


def test_reengaging_after_a_hold_starts_from_the_current_pose() -> None:
    eng = Engagement(EngagementConfig(ramp_s=0.1, fade_s=0.05))
    out = np.zeros(3)
    x0 = np.zeros(3)
    for k in range(200):
        eng.update(k * 1e-3, k < 150, x0)
    assert eng.phase is Phase.HOLDING
    x1 = np.array([0.0, 0.2, 0.0])  # moved while holding (e.g. operator)
    eng.update(0.2, True, x1)
    np.testing.assert_allclose(eng.target(np.array([1.0, 1.0, 1.0]), out), x1)
    assert eng.phase is Phase.ENGAGING


def test_disabled_engagement_waits() -> None:
    eng = Engagement()
    eng.enabled = False
    assert eng.update(0.0, True, np.zeros(3)) is Phase.WAITING
    assert eng.gain_scale == 0.0


@pytest.mark.parametrize("kwargs", [{"ramp_s": 0.0}, {"fade_s": -1.0}])
def test_bad_engagement_configs_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        EngagementConfig(**kwargs)


def test_bad_watchdog_timeout_is_refused() -> None:
    with pytest.raises(ConfigError, match="timeout"):
        PeerWatchdog(0)
