"""Watchdog and engagement: stale peers are held, re-engagement never steps the target."""

import itertools

import numpy as np
import pytest

from telemap import ConfigError
from telemap.core.safety import Engagement, EngagementConfig, PeerWatchdog, Phase
from telemap.robot.min_jerk import min_jerk

MS = 1_000_000


def test_watchdog_goes_stale_after_the_gap_and_fresh_on_a_new_sample() -> None:
    wd = PeerWatchdog(50 * MS)
    assert not wd.fresh(0)
    wd.observe(receive_ns=0)
    assert wd.fresh(50 * MS)
    assert not wd.fresh(51 * MS)
    assert wd.stale_events == 1
    wd.observe(receive_ns=70 * MS)
    assert wd.fresh(70 * MS)
    assert wd.gap_ns(80 * MS) == 10 * MS


def test_an_own_stall_is_not_counted_as_the_peers_silence() -> None:
    wd = PeerWatchdog(50 * MS)
    wd.excuse(500 * MS)  # before the first sample: nothing to excuse
    assert wd.gap_ns(0) is None
    wd.observe(receive_ns=0)
    # This site did not run from 10 ms to 210 ms: its first tick after is at 211 ms.
    wd.excuse(200 * MS)
    assert wd.gap_ns(211 * MS) == 11 * MS
    assert wd.fresh(211 * MS)
    assert not wd.fresh(261 * MS)  # silence after the stall still counts
    wd.observe(receive_ns=262 * MS)  # a new sample: the gap counts from it
    assert wd.gap_ns(263 * MS) == 1 * MS


def test_a_sample_read_only_after_a_stall_does_not_undo_the_excuse() -> None:
    """A sample that arrived just before the process was stopped, read after it resumed."""
    wd = PeerWatchdog(50 * MS)
    wd.observe(receive_ns=0)
    wd.observe(receive_ns=9 * MS)  # in the mailbox when the process is stopped at 10 ms
    wd.excuse(600 * MS)  # resumed at 610 ms: the first tick finds the stall
    wd.observe(receive_ns=9 * MS)  # and only now reads that old sample
    assert wd.gap_ns(611 * MS) == 2 * MS
    assert wd.fresh(611 * MS)


def _pair_step(a: Engagement, b: Engagement, t: float, a_sees_b: bool, b_sees_a: bool) -> None:
    """One tick of two sites exchanging what they report (zero latency)."""
    ra, ca, rb, cb = a.ready, a.coupled, b.ready, b.coupled
    a.update(t, a_sees_b, np.zeros(3), peer_ready=rb, peer_coupled=cb)
    b.update(t, b_sees_a, np.zeros(3), peer_ready=ra, peer_coupled=ca)


def test_two_waiting_sites_both_engage_and_a_hold_is_followed_by_the_other() -> None:
    cfg = EngagementConfig(ramp_s=0.05)
    a, b = Engagement(cfg), Engagement(cfg)
    for k in range(100):  # both start waiting: no deadlock
        _pair_step(a, b, k * 1e-3, True, True)
    assert a.phase is b.phase is Phase.ENGAGED
    # a stops hearing b: a holds (stale); b holds on the next tick (a not ready).
    _pair_step(a, b, 0.1, False, True)
    assert a.phase is Phase.HOLDING
    assert a.hold_reasons["peer_stale"] == 1
    assert b.phase is Phase.ENGAGED
    _pair_step(a, b, 0.101, False, True)
    assert b.phase is Phase.HOLDING
    assert b.hold_reasons == {"peer_stale": 0, "peer_not_ready": 1}
    for k in range(102, 300):  # heard again: both re-engage
        _pair_step(a, b, k * 1e-3, True, True)
    assert a.phase is b.phase is Phase.ENGAGED


def test_a_site_is_not_engaged_while_the_peer_is_not_coupled() -> None:
    a = Engagement(EngagementConfig(ramp_s=0.05))
    for k in range(200):  # the peer reports ready but never engaging
        a.update(k * 1e-3, True, np.zeros(3), peer_ready=True, peer_coupled=False)
    assert a.phase is Phase.ENGAGING
    a.update(0.2, True, np.zeros(3), peer_ready=True, peer_coupled=True)
    assert a.phase is Phase.ENGAGED
    # A peer that never reports ready is never coupled to.
    b = Engagement()
    for k in range(100):
        b.update(k * 1e-3, True, np.zeros(3), peer_ready=False, peer_coupled=False)
    assert b.phase is Phase.WAITING
    assert b.ready


def test_a_far_target_is_approached_at_the_bounded_speed_and_the_force_fades_in() -> None:
    cfg = EngagementConfig(ramp_s=0.5, approach_speed_m_s=0.25)
    eng = Engagement(cfg)
    out = np.zeros(3)
    mapped = np.array([0.4, 0.0, 0.0])  # 0.4 m away: T = 1.875 * 0.4 / 0.25 = 3 s
    targets, scales = [], []
    for k in range(4000):
        eng.update(k * 1e-3, True, np.zeros(3))
        targets.append(eng.target(mapped, out).copy())
        scales.append(eng.force_scale)
    assert eng.ramp_s == pytest.approx(3.0)
    speed = np.linalg.norm(np.diff(np.array(targets), axis=0), axis=1) / 1e-3
    assert speed.max() <= 0.25 + 1e-6
    assert eng.phase is Phase.ENGAGED
    assert all(b >= a for a, b in itertools.pairwise(scales))  # fades in, monotone
    assert scales[1500] < 0.5**2 + 1e-6  # s² at mid-ramp: a quarter of the spring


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
    eng = Engagement(EngagementConfig(ramp_s=0.2, fade_s=0.05, approach_speed_m_s=2.0))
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


def test_a_target_walking_away_during_the_ramp_is_approached_at_the_bounded_speed() -> None:
    """The ramp is re-sized to the distance every tick: ṡ·d stays below the approach speed."""
    cfg = EngagementConfig(ramp_s=0.5, approach_speed_m_s=0.25)
    eng = Engagement(cfg)
    out = np.zeros(3)
    blend_speed = []
    for k in range(6000):
        mapped = np.array([0.1 + 0.1 * k * 1e-3, 0.0, 0.0])  # walks off at 0.1 m/s
        eng.update(k * 1e-3, True, np.zeros(3))
        eng.target(mapped, out)
        blend_speed.append(eng.blend_rate * float(np.linalg.norm(mapped - eng.ramp_from)))
    assert max(blend_speed) <= 0.25 + 1e-3
    assert eng.phase is Phase.ENGAGED


def test_a_site_not_at_rest_neither_engages_nor_reports_ready() -> None:
    eng = Engagement(EngagementConfig(ramp_s=0.05))
    eng.settled = False
    for k in range(50):
        eng.update(k * 1e-3, True, np.zeros(3))
    assert eng.phase is Phase.WAITING
    assert not eng.ready
    eng.settled = True
    eng.update(0.05, True, np.zeros(3))
    assert eng.phase is Phase.ENGAGING
    assert eng.ready


def test_the_orientation_blend_turns_by_the_rotation_vector() -> None:
    import pinocchio as pin

    from telemap.core.safety import rotated, rotvec_between
    from telemap.robot.rotations import matrix_from_quat

    rng = np.random.default_rng(0)
    for _ in range(10):
        q0, q1 = (q / np.linalg.norm(q) for q in rng.normal(size=(2, 4)))
        r = np.array(rotvec_between(tuple(q0), tuple(q1)))
        R0, R1 = matrix_from_quat(q0), matrix_from_quat(q1)
        np.testing.assert_allclose(r, pin.log3(R1 @ R0.T), atol=1e-9)
        full = matrix_from_quat(np.array(rotated(tuple(r), 1.0, tuple(q0))))
        np.testing.assert_allclose(full, R1, atol=1e-9)
        half = matrix_from_quat(np.array(rotated(tuple(r), 0.5, tuple(q0))))
        np.testing.assert_allclose(half, pin.exp3(0.5 * r) @ R0, atol=1e-9)
    # An angle needs its own time: 1 rad at 1 rad/s lasts 1.875 s.
    eng = Engagement(EngagementConfig(ramp_s=0.5, approach_rate_rad_s=1.0))
    eng.update(0.0, True, np.zeros(3))
    eng.target(np.zeros(3), np.zeros(3), angle_rad=1.0)
    assert eng.ramp_s == pytest.approx(1.875)
