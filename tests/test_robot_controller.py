"""The impedance controller on the simulated arm: convergence, hold, limits, robustness."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from telemap.robot.controller import ImpedanceController
from telemap.robot.errors import RobotError
from telemap.robot.gains import ImpedanceGains, SafetyLimits
from telemap.robot.model import TORQUE_LIMITS_NM, PandaModel
from telemap.robot.sim import SimulatedArm
from telemap.robot.target import CartesianTarget
from telemap.robot.types import ControlMode, Pose

BASE = Pose.from_xyz_yaw([0.2, -0.1, 0.75], 0.4)


def _setup(q0: np.ndarray | None = None, limits: SafetyLimits | None = None):  # type: ignore[no-untyped-def]
    sim = SimulatedArm(BASE, q0=q0)
    ctl = ImpedanceController(PandaModel(BASE), limits=limits)
    return sim, ctl, ctl.observe(sim.read())


def _run(sim, ctl, target, mode, ticks):  # type: ignore[no-untyped-def]
    states = []
    for _ in range(ticks):
        ee = ctl.observe(sim.read())
        sim.write(ctl.compute(target, mode))
        sim.step()
        states.append(ee)
    return states


@pytest.mark.parametrize("offset", [[0.05, 0, 0], [0, 0.05, 0], [0, 0, -0.05], [0.03, -0.03, 0.03]])
def test_reaches_a_5cm_offset_and_the_error_envelope_decreases(offset: list[float]) -> None:
    """Paper gains (k_p=300, k_v=10) are under-damped: the error rings while it decays.

    Property: every local maximum of the error after the first is smaller than the one
    before (the transient decays monotonically), and the error ends below 1 mm.
    """
    sim, ctl, ee0 = _setup()
    target = CartesianTarget(ee0.position_m + offset, rotation=ee0.rotation)
    states = _run(sim, ctl, target, ControlMode.TRACK, 2500)
    err = np.array([np.linalg.norm(target.position_m - s.position_m) for s in states])
    peaks = [err[i] for i in range(1, len(err) - 1) if err[i - 1] <= err[i] > err[i + 1]]
    assert len(peaks) >= 1
    assert all(b < a for a, b in itertools.pairwise(peaks)), peaks
    assert err[-1] < 1e-3
    assert err[-500:].max() < 2e-3
    rot_err = np.abs(states[-1].rotation - ee0.rotation).max()
    assert rot_err < 1e-2


@pytest.mark.parametrize("offset", [[0.05, 0, 0], [0, 0.05, 0], [0, 0, -0.05], [0.03, -0.03, 0.03]])
def test_with_critical_damping_the_error_decreases_monotonically(offset: list[float]) -> None:
    """k_v = 100 N s/m (ζ ≈ 1 for the arm's ~2.5 kg apparent mass): after the first 50 ms
    (torque-rate limited start) the error strictly decreases at every tick."""
    sim = SimulatedArm(BASE)
    ctl = ImpedanceController(PandaModel(BASE), ImpedanceGains(kv=100.0, kvr=4.0, d_null=3.0))
    ee0 = ctl.observe(sim.read())
    target = CartesianTarget(ee0.position_m + np.array(offset), rotation=ee0.rotation)
    states = _run(sim, ctl, target, ControlMode.TRACK, 2000)
    err = np.array([np.linalg.norm(target.position_m - s.position_m) for s in states])
    assert (np.diff(err[50:]) < 0).all()
    assert err[-1] < 5e-4


@pytest.mark.parametrize("q0", [None, np.array([0.5, 0.3, -0.4, -1.8, 0.3, 2.0, 0.0])])
def test_hold_under_gravity_stays_within_1mm(q0: np.ndarray | None) -> None:
    sim, ctl, ee0 = _setup(q0)
    states = _run(sim, ctl, None, ControlMode.HOLD, 2000)
    dev = max(np.linalg.norm(s.position_m - ee0.position_m) for s in states)
    assert dev < 1e-3


def test_hold_captures_the_pose_at_entry() -> None:
    sim, ctl, ee0 = _setup()
    moved = CartesianTarget(ee0.position_m + np.array([0.0, 0.04, 0.0]), rotation=ee0.rotation)
    _run(sim, ctl, moved, ControlMode.TRACK, 300)
    ee_entry = ctl.observe(sim.read())
    states = _run(sim, ctl, moved, ControlMode.HOLD, 1500)
    np.testing.assert_allclose(ctl.hold_position_m, ee_entry.position_m, atol=1e-12)
    # it brakes and settles near the entry pose, not at the (ignored) target
    assert np.linalg.norm(states[-1].position_m - ee_entry.position_m) < 0.02
    assert np.linalg.norm(states[-1].linear_velocity) < 1e-2


def test_limits_are_never_exceeded_for_a_1m_step() -> None:
    limits = SafetyLimits(ee_speed_max_mps=0.5)
    sim, ctl, ee0 = _setup(limits=limits)
    for step in ([1.0, 0.0, 0.0], [0.0, -1.0, -0.5]):
        target = CartesianTarget(ee0.position_m + step, rotation=ee0.rotation)
        ctl.reset_statistics()
        for _ in range(1500):
            ctl.observe(sim.read())
            tau = ctl.compute(target, ControlMode.TRACK)
            assert (np.abs(tau) <= TORQUE_LIMITS_NM).all()
            assert np.linalg.norm(ctl.last_wrench[:3]) <= limits.force_max_n + 1e-9
            assert np.linalg.norm(ctl.last_wrench[3:]) <= limits.moment_max_nm + 1e-9
            sim.write(tau)
            sim.step()
        assert ctl.max_tau_rate_nm_per_s <= 1000.0 * (1 + 1e-9)  # 1 N m/ms
        assert ctl.max_ee_speed_mps <= limits.ee_speed_max_mps
        assert ctl.max_ee_speed_mps > 0.3 * limits.ee_speed_max_mps  # it did move fast


def test_no_nan_at_singular_poses() -> None:
    for q0 in (np.zeros(7), np.array([0.0, 0.0, 0.0, -0.0698, 0.0, 0.0, 0.0])):
        sim, ctl, ee0 = _setup(q0)
        goal = ee0.position_m + np.array([0.2, 0.1, -0.3])
        target = CartesianTarget(goal, rotation=ee0.rotation.T)
        for _ in range(500):
            ctl.observe(sim.read())
            tau = ctl.compute(target, ControlMode.TRACK)
            assert np.isfinite(tau).all()
            sim.write(tau)
            sim.step()


def test_free_mode_floats_and_follows_a_push() -> None:
    sim, ctl, ee0 = _setup()
    states = _run(sim, ctl, None, ControlMode.FREE, 500)
    assert np.linalg.norm(states[-1].position_m - ee0.position_m) < 2e-3  # gravity compensated
    sim.apply_external_wrench(np.array([0.0, 5.0, 0.0, 0.0, 0.0, 0.0]))
    states = _run(sim, ctl, None, ControlMode.FREE, 500)
    assert states[-1].position_m[1] - ee0.position_m[1] > 0.02
    np.testing.assert_array_equal(ctl.last_wrench, 0.0)


def test_target_slew_limit_engages_without_a_jump() -> None:
    limits = SafetyLimits(target_speed_max_mps=0.1)
    sim, ctl, ee0 = _setup(limits=limits)
    target = CartesianTarget(ee0.position_m + np.array([0.3, 0, 0]), rotation=ee0.rotation)
    prev = ee0.position_m
    for _ in range(200):
        ctl.observe(sim.read())
        sim.write(ctl.compute(target, ControlMode.TRACK))
        sim.step()
        assert np.linalg.norm(ctl.last_target_position_m - prev) <= 0.1 * 0.001 + 1e-12
        prev = ctl.last_target_position_m.copy()
    assert np.linalg.norm(prev - ee0.position_m) == pytest.approx(0.02, abs=1e-9)


def test_misuse_is_reported() -> None:
    ctl = ImpedanceController(PandaModel())
    with pytest.raises(RobotError, match="observe"):
        ctl.compute(None, ControlMode.HOLD)
    ctl.observe(SimulatedArm().read())
    with pytest.raises(RobotError, match="TRACK needs"):
        ctl.compute(None, ControlMode.TRACK)
    with pytest.raises(RobotError, match="dt_s"):
        ImpedanceController(PandaModel(), dt_s=0.0)


def test_each_mode_runs_with_its_own_gains_set_once() -> None:
    """BRAKE is TRACK with the BRAKE gains; TRACK keeps its own; no per-tick swap needed."""
    soft, brake = ImpedanceGains(kp=100.0), ImpedanceGains(kv=200.0, d_null=5.0)
    sim, ctl, ee = _setup()
    ctl.set_gains(ControlMode.BRAKE, brake)
    assert ctl.gains_for(ControlMode.BRAKE) is brake
    assert ctl.gains == ctl.gains_for(ControlMode.TRACK) == ctl.gains_for(ControlMode.HOLD)
    _, reference, _ = _setup()
    reference.set_gains(ControlMode.TRACK, brake)
    target = CartesianTarget(ee.position_m + 0.02, rotation=ee.rotation)
    for _ in range(50):
        state = sim.read()
        ctl.observe(state)
        reference.observe(state)
        tau = ctl.compute(target, ControlMode.BRAKE)
        np.testing.assert_array_equal(tau, reference.compute(target, ControlMode.TRACK))
        sim.write(tau)
        sim.step()
    ctl.set_gains(ControlMode.TRACK, soft)
    assert ctl.gains is soft
    assert ctl.gains_for(ControlMode.BRAKE) is brake
    with pytest.raises(RobotError, match="FREE has no gains"):
        ctl.set_gains(ControlMode.FREE, soft)
    with pytest.raises(RobotError, match="BRAKE needs a CartesianTarget"):
        ctl.compute(None, ControlMode.BRAKE)
    with pytest.raises(RobotError, match="must be ImpedanceGains"):
        ctl.set_gains(ControlMode.HOLD, {"kp": 1.0})  # type: ignore[arg-type]


def test_limit_activations_are_counted_per_limit_and_only_when_they_act() -> None:
    box = (np.array([0.0, -0.5, 0.0]), np.array([1.0, 0.5, 2.0]))
    limits = SafetyLimits(ee_speed_max_mps=0.5, workspace_min_m=box[0], workspace_max_m=box[1])
    sim, ctl, ee0 = _setup(limits=limits)
    # at rest on its own pose: no limit acts
    _run(sim, ctl, CartesianTarget(ee0.position_m, rotation=ee0.rotation), ControlMode.TRACK, 300)
    assert sum(ctl.limit_ticks.values()) == 0
    # a 1 m step out of the box: the box clamps, the force bound and the torque rate act,
    # and the arm moves fast enough for the speed limit
    far = CartesianTarget(ee0.position_m + np.array([0.0, 1.0, 0.0]), rotation=ee0.rotation)
    _run(sim, ctl, far, ControlMode.TRACK, 1500)
    counts = ctl.limit_ticks
    assert counts["workspace_box"] == 1500  # the target was outside on every tick
    assert counts["force"] > 0
    assert counts["torque_rate"] > 0
    assert counts["ee_speed"] > 0
    assert counts["target_slew"] == 0  # no slew limiter configured
    ctl.reset_statistics()
    assert sum(ctl.limit_ticks.values()) == 0


def test_the_target_slew_limiter_is_counted() -> None:
    sim, ctl, ee0 = _setup(limits=SafetyLimits(target_speed_max_mps=0.1))
    target = CartesianTarget(ee0.position_m + np.array([0.01, 0, 0]), rotation=ee0.rotation)
    _run(sim, ctl, target, ControlMode.TRACK, 300)
    assert ctl.limit_ticks["target_slew"] == 100  # 1 cm at 0.1 m/s: 100 ticks of slewing
