"""The interface between a site's control loop and a robot (simulated or real).

Two backends implement it: the MuJoCo simulator (:mod:`telemap.robot.sim`,
:mod:`telemap.robot.world`) and a real Franka through libfranka's Python bindings
(:mod:`telemap.robot.franka`). Every tick the site calls ``read``, computes, ``write``,
``step``; the loop then waits on its tick source (see :attr:`RobotBackend.clock`).

**Which torque terms the law provides** (:attr:`RobotBackend.robot_adds_gravity`):

- the simulator applies exactly what it is given, so the law sends
  τ = Jᵀf + τ_null + g(q) + c(q, q̇) (the model's ``nle``);
- libfranka adds gravity compensation g(q) to every torque command itself (its commanded
  ``tau_J_d`` excludes gravity), so the law sends τ = Jᵀf + τ_null + c(q, q̇) and the
  model it runs on has its gravity off (:func:`telemap.robot.franka_model.without_gravity`).
  Torque saturation and the torque-rate limit then apply to the very torque libfranka
  checks (its own rate limit is 1000 N m/s, telemap's default 1 N m/ms).

**The clock seam** (:attr:`RobotBackend.clock`): None means the backend has no time of its
own and the site paces it on the wall clock at ``--rate`` (the simulator); a
:class:`telemap.rate.TickSource` means the backend paces the loop (a real Franka: its
``wait()`` blocks in libfranka's ``readOnce`` until the robot's next 1 kHz packet).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from telemap.rate import TickSource
from telemap.robot.types import JointState

__all__ = ["RobotBackend"]


@runtime_checkable
class RobotBackend(Protocol):
    """What a site needs from its robot, one call each per control tick.

    Attributes:
        dt_s: Control period [s] (one :meth:`step`).
        clock: The backend's own tick source, or None to be paced on the wall clock.
        robot_adds_gravity: True when the robot adds g(q) to every command itself, so the
            law must leave it out (see the module docstring).
    """

    dt_s: float
    clock: TickSource | None
    robot_adds_gravity: bool

    def read(self) -> JointState:
        """Latest measured joint state (q [rad], q̇ [rad/s], time [s])."""
        ...

    def write(self, tau_nm: NDArray[np.float64]) -> None:
        """Command joint torques [N m] (7,) until the next write (terms: module docstring)."""
        ...

    def step(self) -> None:
        """Advance one control period (simulation); a robot with a clock moves by itself."""
        ...

    def set_gripper(self, closed: bool) -> None:
        """Close (grasp) or open the gripper; returns at once, the fingers move over time."""
        ...

    def close(self) -> None:
        """Release the robot (stop motors, free resources). Safe to call twice."""
        ...
