"""The MuJoCo Panda (robot.mjcf) agrees with the Pinocchio model (robot.model)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from telemap.robot.mjcf import ARM_ACTUATORS, TCP_SITE, panda_spec
from telemap.robot.model import Q_HOME, Q_MAX, Q_MIN, TORQUE_LIMITS_NM, PandaModel
from telemap.robot.types import Pose

BASES = [Pose(), Pose.from_xyz_yaw([0.4, -0.3, 0.75], 0.9)]


@pytest.mark.parametrize("base", BASES)
def test_mujoco_and_pinocchio_agree_at_random_configurations(base: Pose) -> None:
    """EE pose to 1e-9 m, Jacobian to 1e-9, gravity to 1e-8 N m, M to 1e-9 kg m²."""
    m = panda_spec(base).compile()
    d = mujoco.MjData(m)
    pm = PandaModel(base, finger_m=0.04)
    site = m.site(TCP_SITE).id
    rng = np.random.default_rng(0)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    M = np.zeros((m.nv, m.nv))
    for _ in range(20):
        q = rng.uniform(Q_MIN, Q_MAX)
        d.qpos[:7] = q
        d.qpos[7:9] = 0.04
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        p, R = pm.forward_kinematics(q)
        np.testing.assert_allclose(d.site_xpos[site], p, atol=1e-9)
        np.testing.assert_allclose(d.site_xmat[site].reshape(3, 3), R, atol=1e-9)
        mujoco.mj_jacSite(m, d, jp, jr, site)
        np.testing.assert_allclose(np.vstack([jp, jr])[:, :7], pm.jacobian(q), atol=1e-9)
        np.testing.assert_allclose(d.qfrc_bias[:7], pm.gravity(q), atol=1e-8)
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(M[:7, :7], pm.mass_matrix(q), atol=1e-9)


def test_actuators_carry_the_panda_torque_limits() -> None:
    m = panda_spec().compile()
    for name, limit in zip(ARM_ACTUATORS, TORQUE_LIMITS_NM, strict=True):
        lo, hi = m.actuator(name).ctrlrange
        assert (lo, hi) == (-limit, limit)
    assert m.body("panda_hand_tcp").id > 0
    assert m.nu == 9  # 7 motors + 2 finger servos


def test_base_pose_moves_the_whole_arm() -> None:
    base = Pose.from_xyz_yaw([1.0, 2.0, 0.5], np.pi / 2)
    m = panda_spec(base).compile()
    d = mujoco.MjData(m)
    d.qpos[:7] = Q_HOME
    mujoco.mj_forward(m, d)
    p0, _ = PandaModel().forward_kinematics(Q_HOME)
    expected = base.transform_point(p0)
    np.testing.assert_allclose(d.site_xpos[m.site(TCP_SITE).id], expected, atol=1e-9)
