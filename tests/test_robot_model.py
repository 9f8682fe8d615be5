"""PandaModel: finite-difference Jacobian, base frame, M symmetric positive, IK."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from telemap.robot.errors import RobotError
from telemap.robot.model import Q_HOME, Q_MAX, Q_MIN, PandaModel
from telemap.robot.types import Pose


def test_jacobian_matches_finite_differences() -> None:
    model = PandaModel(Pose.from_xyz_yaw([0.1, 0.2, 0.7], -0.5))
    rng = np.random.default_rng(5)
    h = 1e-6
    for _ in range(10):
        q = rng.uniform(Q_MIN, Q_MAX)
        J = model.jacobian(q)
        p0, R0 = model.forward_kinematics(q)
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            p1, R1 = model.forward_kinematics(q + dq)
            np.testing.assert_allclose((p1 - p0) / h, J[:3, i], atol=1e-5)
            np.testing.assert_allclose(pin.log3(R1 @ R0.T) / h, J[3:, i], atol=1e-5)


def test_compute_fills_consistent_terms() -> None:
    model = PandaModel()
    q, dq = Q_HOME + 0.1, np.linspace(-0.3, 0.3, 7)
    t = model.compute(q, dq, mass_matrix=True)
    np.testing.assert_allclose(t.twist, t.J @ dq)
    np.testing.assert_allclose(t.g, model.gravity(q))
    np.testing.assert_allclose(t.M, t.M.T)
    assert np.linalg.eigvalsh(t.M).min() > 0
    np.testing.assert_allclose(model.compute(q, np.zeros(7)).c, 0.0, atol=1e-12)


def test_base_pose_is_folded_into_the_model() -> None:
    base = Pose.from_xyz_yaw([0.5, -0.2, 0.8], 1.2)
    p_world, R_world = PandaModel(base).forward_kinematics(Q_HOME)
    p_base, R_base = PandaModel().forward_kinematics(Q_HOME)
    np.testing.assert_allclose(p_world, base.transform_point(p_base), atol=1e-12)
    np.testing.assert_allclose(R_world, base.rotation @ R_base, atol=1e-12)
    # gravity does not depend on a yaw of the base
    np.testing.assert_allclose(PandaModel(base).gravity(Q_HOME), PandaModel().gravity(Q_HOME))


def test_inverse_kinematics_reaches_and_refuses() -> None:
    model = PandaModel()
    p, R = model.forward_kinematics(Q_HOME)
    goal = p + np.array([0.1, 0.15, -0.2])
    q = model.inverse_kinematics(goal, R)
    p2, R2 = model.forward_kinematics(q)
    np.testing.assert_allclose(p2, goal, atol=1e-4)
    assert np.abs(R2 - R).max() < 1e-3
    assert ((q >= Q_MIN) & (q <= Q_MAX)).all()
    with pytest.raises(RobotError, match="cannot reach"):
        model.inverse_kinematics(np.array([3.0, 0.0, 0.5]))


def test_bad_finger_value_is_refused() -> None:
    with pytest.raises(RobotError, match="finger_m"):
        PandaModel(finger_m=0.1)
