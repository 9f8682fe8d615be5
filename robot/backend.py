"""The interface between a site's control loop and a robot (simulated or real).

A real Franka backend (libfranka / franky) implements the same four calls: ``read`` the
joint state, ``write`` torques, ``step`` (the simulator advances one period; a real robot
blocks until its next control tick), and ``set_gripper``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from telemap.robot.types import JointState

__all__ = ["RobotBackend"]


@runtime_checkable
class RobotBackend(Protocol):
    """What a site needs from its robot, one call each per control tick.

    Attributes:
        dt_s: Control period [s] (one :meth:`step`).
    """

    dt_s: float

    def read(self) -> JointState:
        """Latest measured joint state (q [rad], q̇ [rad/s], time [s])."""
        ...

    def write(self, tau_nm: NDArray[np.float64]) -> None:
        """Command joint torques [N m] (7,) until the next write; gravity is *not* added."""
        ...

    def step(self) -> None:
        """Advance one control period (simulation) or wait for the next tick (real robot)."""
        ...

    def set_gripper(self, closed: bool) -> None:
        """Close (grasp) or open the gripper; returns at once, the fingers move over time."""
        ...

    def close(self) -> None:
        """Release the robot (stop motors, free resources). Safe to call twice."""
        ...
