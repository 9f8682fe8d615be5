"""The MuJoCo backend implements RobotBackend and behaves like a torque-driven arm."""

from __future__ import annotations

import numpy as np
import pytest

from telemap.robot.backend import RobotBackend
from telemap.robot.errors import RobotError
from telemap.robot.model import Q_HOME, PandaModel
from telemap.robot.sim import SimulatedArm


def test_simulated_arm_is_a_robot_backend() -> None:
    sim = SimulatedArm()
    assert isinstance(sim, RobotBackend)
    s = sim.read()
    np.testing.assert_allclose(s.q, Q_HOME)
    sim.step()
    assert sim.read().time_s == pytest.approx(0.001)
    sim.close()
    sim.close()


def test_gravity_torque_from_pinocchio_holds_the_arm_still() -> None:
    sim = SimulatedArm()
    model = PandaModel()
    for _ in range(300):
        s = sim.read()
        sim.write(model.gravity(s.q))
        sim.step()
    assert np.abs(sim.read().q - Q_HOME).max() < 1e-4


def test_zero_torque_lets_the_arm_fall() -> None:
    sim = SimulatedArm()
    for _ in range(300):
        sim.write(np.zeros(7))
        sim.step()
    assert np.abs(sim.read().q - Q_HOME).max() > 0.05


def test_gripper_closes_and_opens() -> None:
    sim = SimulatedArm()
    model = PandaModel()
    assert sim.read().gripper_width_m == pytest.approx(0.08, abs=1e-6)
    sim.set_gripper(closed=True)
    for _ in range(400):
        sim.write(model.gravity(sim.read().q))
        sim.step()
    assert sim.read().gripper_width_m < 0.005
    assert sim.gripper_closed


def test_bad_input_is_refused() -> None:
    sim = SimulatedArm()
    with pytest.raises(RobotError, match="finite"):
        sim.write(np.full(7, np.nan))
    with pytest.raises(RobotError, match="6 finite"):
        sim.apply_external_wrench(np.ones(3))
    with pytest.raises(RobotError, match="multiple"):
        SimulatedArm(dt_s=0.0015)


def test_control_period_of_several_physics_steps() -> None:
    sim = SimulatedArm(dt_s=0.002, timestep_s=0.001)
    assert sim.substeps == 2
    sim.step()
    assert sim.time_s == pytest.approx(0.002)
