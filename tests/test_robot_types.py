"""Value types validate themselves and are immutable."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from telemap.robot.errors import RobotError
from telemap.robot.target import CartesianTarget
from telemap.robot.types import CartesianState, JointState, Pose


def rotation_about_z(angle_rad: float) -> np.ndarray:
    """R_z(angle) (Pinocchio's exponential map)."""
    return pin.exp3(np.array([0.0, 0.0, angle_rad]))


def test_joint_state_copies_and_freezes() -> None:
    q = np.zeros(7)
    s = JointState(q, np.zeros(7), 1.0)
    q[0] = 5.0
    assert s.q[0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        s.q[0] = 1.0


@pytest.mark.parametrize(
    ("q", "match"),
    [(np.zeros(6), "shape"), (np.full(7, np.nan), "finite"), ("abc", "cannot read")],
)
def test_joint_state_rejects_bad_input(q: object, match: str) -> None:
    with pytest.raises(RobotError, match=match):
        JointState(q, np.zeros(7))  # type: ignore[arg-type]


def test_target_derives_quaternion_and_rotation() -> None:
    R = rotation_about_z(0.4)
    t = CartesianTarget([0.1, 0.2, 0.3], rotation=R)
    assert t.quat_wxyz is not None
    np.testing.assert_allclose(t.quat_wxyz, [math.cos(0.2), 0, 0, math.sin(0.2)], atol=1e-12)
    t2 = CartesianTarget([0.1, 0.2, 0.3], quat_wxyz=t.quat_wxyz)
    assert t2.rotation is not None
    np.testing.assert_allclose(t2.rotation, R, atol=1e-12)
    np.testing.assert_array_equal(t2.linear_velocity, np.zeros(3))


def test_target_rejects_non_rotation_and_both_orientations() -> None:
    with pytest.raises(RobotError, match="not a rotation"):
        CartesianTarget(np.zeros(3), rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(RobotError, match="not both"):
        CartesianTarget(np.zeros(3), rotation=np.eye(3), quat_wxyz=[1, 0, 0, 0])
    with pytest.raises(RobotError, match="norm"):
        CartesianTarget(np.zeros(3), quat_wxyz=[0, 0, 0, 0.1])


def test_cartesian_state_from_model_matches_validated_constructor() -> None:
    R = rotation_about_z(-1.0)
    twist = np.arange(6.0)
    a = CartesianState.from_model(np.ones(3), R, twist, 2.0)
    b = CartesianState(np.ones(3), R, a.quat_wxyz, twist[:3], twist[3:], 2.0)
    for name in ("position_m", "rotation", "quat_wxyz", "linear_velocity", "angular_velocity"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert not getattr(a, name).flags.writeable


def test_pose_transform() -> None:
    p = Pose.from_xyz_yaw([1.0, 0.0, 0.0], math.pi / 2)
    np.testing.assert_allclose(p.transform_point([1.0, 0.0, 0.0]), [1.0, 1.0, 0.0], atol=1e-12)


def test_target_fast_path_equals_validated_path_and_rejects_nan() -> None:
    arrays = CartesianTarget(np.array([0.1, 0.2, 0.3]), np.array([1.0, 0, 0]), None, np.zeros(3))
    lists = CartesianTarget([0.1, 0.2, 0.3], [1.0, 0, 0], None, [0, 0, 0])
    for name in ("position_m", "linear_velocity", "angular_velocity"):
        np.testing.assert_array_equal(getattr(arrays, name), getattr(lists, name))
        assert not getattr(arrays, name).flags.writeable
    with pytest.raises(RobotError, match="finite"):
        CartesianTarget(np.array([0.1, np.nan, 0.3]))
    with pytest.raises(RobotError, match="finite"):
        CartesianTarget(np.zeros(3), np.array([np.inf, 0.0, 0.0]))


def test_build_is_the_constructor_with_a_quaternion() -> None:
    rng = np.random.default_rng(11)
    for _ in range(200):
        p, v, w = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        q = rng.normal(size=4)
        q *= rng.uniform(0.6, 1.4) / np.linalg.norm(q)  # not unit: both normalise
        a = CartesianTarget(position_m=p, linear_velocity=v, quat_wxyz=q, angular_velocity=w)
        b = CartesianTarget.build(p, tuple(v), q.tolist(), w)  # tuples and lists accepted
        for name in ("position_m", "linear_velocity", "angular_velocity", "quat_wxyz"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-15)
            assert not getattr(b, name).flags.writeable
        np.testing.assert_allclose(b.rotation, a.rotation, rtol=0, atol=1e-14)
    free = CartesianTarget.build(np.ones(3))
    assert free.rotation is None
    assert free.quat_wxyz is None
    np.testing.assert_array_equal(free.linear_velocity, 0.0)
    np.testing.assert_array_equal(free.angular_velocity, 0.0)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.array([np.nan, 0, 0]),), "finite"),
        ((np.zeros(3), np.array([0, np.inf, 0])), "finite"),
        ((np.zeros(3), None, np.array([0.0, 0.0, 0.0, 0.1])), "norm 0.100"),
        ((np.zeros(3), None, (1.0, 0.0, 0.0, np.nan)), "finite"),
        ((np.zeros(2),), "position_m"),
        ((np.zeros(3), None, (1.0, 0.0, 0.0)), "quat_wxyz"),
    ],
)
def test_build_refuses_bad_targets_with_the_reason(args: tuple[object, ...], match: str) -> None:
    with pytest.raises(RobotError, match=match):
        CartesianTarget.build(*args)


def test_model_outputs_are_checked_to_be_finite() -> None:
    with pytest.raises(RobotError, match=r"CartesianState: expected.*finite"):
        CartesianState.from_model(np.array([0.0, np.nan, 0.0]), np.eye(3), np.zeros(6))
    with pytest.raises(RobotError, match="CartesianState: expected"):
        CartesianState.from_model(np.zeros(3), np.eye(3), np.zeros(5))
    with pytest.raises(RobotError, match="from_backend"):
        JointState.from_backend(np.full(7, np.inf), np.zeros(7), 0.0)
    given = CartesianState.from_model(np.zeros(3), np.eye(3), np.zeros(6), quat_wxyz=(1, 0, 0, 0))
    np.testing.assert_array_equal(given.quat_wxyz, [1.0, 0.0, 0.0, 0.0])
