"""The model a real Franka's controller runs on, and the check that it matches the robot.

libfranka adds gravity compensation g(q) to every torque command itself
(:mod:`telemap.robot.backend` lists which terms each backend expects), so the law must
provide τ = Jᵀf + τ_null + c(q, q̇) only. Two models give that:

- :func:`without_gravity` (the default, ``--robot-model pinocchio``): the Pinocchio model of
  the same URDF with its gravity set to zero, so its ``nle`` is c(q, q̇) alone;
- :class:`FrankaModel` (``--robot-model franka``): the robot's own ``Model`` (Coriolis,
  zero Jacobian, pose from the robot state), in the workspace frame.

:func:`check_models` compares the Pinocchio model with the robot's at the current posture
(mass matrix, gravity, Jacobian, TCP pose) and refuses to start beyond
:data:`MODEL_TOLERANCES`: a wrong end-effector frame (Desk's ``F_T_EE``) or an unset load
shows up there, before any torque is sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from telemap.robot.errors import RobotError
from telemap.robot.model import KinematicTerms, PandaModel
from telemap.robot.types import N_JOINTS, Pose

__all__ = [
    "MODEL_TOLERANCES",
    "FrankaModel",
    "ModelCheck",
    "ModelTolerances",
    "check_models",
    "column_major",
    "without_gravity",
]

FloatArray = NDArray[np.float64]


def column_major(values: Any, rows: int, cols: int) -> FloatArray:
    """A libfranka array (flat, column-major, or already ``rows x cols``) as a matrix."""
    a = np.asarray(values, dtype=float)
    if a.shape == (rows, cols):
        return a
    if a.size != rows * cols:
        raise RobotError(f"libfranka gave {a.size} numbers where a {rows}x{cols} matrix belongs")
    return a.reshape(cols, rows).T.copy()


def without_gravity(model: PandaModel) -> PandaModel:
    """``model`` with its gravity switched off: its ``nle`` is then c(q, q̇) only.

    For a robot that adds g(q) itself (libfranka). Mutates and returns ``model``; build a
    separate :class:`PandaModel` for anything that needs the real gravity.
    """
    model.model.gravity = pin.Motion.Zero()
    return model


class FrankaModel:
    """The robot's own ``Model`` behind the interface of :class:`PandaModel`.

    Reads the latest libfranka ``RobotState`` of ``backend`` (the one its ``read()``
    returned this tick): pose ``O_T_EE``, ``zero_jacobian``, ``coriolis`` (``nle`` is c only:
    libfranka adds gravity), the mass matrix on request; everything moved from the robot's
    base frame O into the workspace frame by ``base``.

    Args:
        backend: A :class:`telemap.robot.franka.FrankaBackend` (``last_state``, ``model``).
        base: Pose of the robot base (frame O) in the workspace frame.
    """

    def __init__(self, backend: Any, base: Pose | None = None) -> None:
        self.backend = backend
        self.base = base if base is not None else Pose()
        self._T_base = np.eye(4)
        self._T_base[:3, :3] = self.base.rotation
        self._T_base[:3, 3] = self.base.position_m
        self._R6 = np.zeros((6, 6))
        self._R6[:3, :3] = self._R6[3:, 3:] = self.base.rotation
        self.terms = KinematicTerms(self)

    def gravity(self, q: FloatArray) -> FloatArray:
        """The gravity torque the law must provide [N m] (7,): none, the robot adds g(q)."""
        return np.zeros(N_JOINTS)

    def compute(
        self, q: FloatArray, dq: FloatArray, *, mass_matrix: bool = False
    ) -> KinematicTerms:
        """Terms at the backend's latest robot state (``q``, ``dq`` are that state's)."""
        state, model, t = self.backend.last_state, self.backend.model, self.terms
        t.H = self._T_base @ column_major(state.O_T_EE, 4, 4)
        t.pose = pin.SE3(t.H)
        t.J = self._R6 @ column_major(model.zero_jacobian(state), 6, N_JOINTS)
        t.nle = np.asarray(model.coriolis(state), dtype=float)
        t.twist = t.J @ dq
        t.q, t.dq = q, dq
        if mass_matrix:
            t.M = column_major(model.mass(state), N_JOINTS, N_JOINTS)
        return t


@dataclass(frozen=True)
class ModelTolerances:
    """How far the Pinocchio model may be from the robot's at the start posture.

    Attributes:
        gravity_nm: Largest |g_pin,i − g_robot,i| [N m] (a 0.5 kg load unset at 0.5 m
            reach is about 2.5 N m on the shoulder).
        jacobian: Largest |J_pin − J_robot| entry [m/rad on the linear rows] (a TCP
            offset wrong by 2 cm is about 0.02).
        mass_relative: ‖M_pin − M_robot‖_F / ‖M_robot‖_F (the URDF's inertias are
            nominal, the robot's identified; rotor inertia is in the robot's M).
        position_m: TCP position difference [m].
        rotation_rad: TCP orientation difference (angle of R_pinᵀ R_robot) [rad].
    """

    gravity_nm: float = 1.0
    jacobian: float = 0.01
    mass_relative: float = 0.25
    position_m: float = 0.005
    rotation_rad: float = 0.05

    def __post_init__(self) -> None:
        for name in ("gravity_nm", "jacobian", "mass_relative", "position_m", "rotation_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise RobotError(f"ModelTolerances.{name} must be a positive number, got {v!r}")


MODEL_TOLERANCES = ModelTolerances()
"""The stated tolerances of the start check."""


@dataclass(frozen=True)
class ModelCheck:
    """What :func:`check_models` measured (same names as :class:`ModelTolerances`)."""

    gravity_nm: float
    jacobian: float
    mass_relative: float
    position_m: float
    rotation_rad: float

    def violations(self, tol: ModelTolerances) -> list[str]:
        """``name=value > tolerance`` for every figure beyond its tolerance."""
        out = []
        for name in ("gravity_nm", "jacobian", "mass_relative", "position_m", "rotation_rad"):
            v, lim = getattr(self, name), getattr(tol, name)
            if not v <= lim:  # NaN fails too
                out.append(f"{name}={v:.4g} > {lim:.4g}")
        return out


def check_models(
    reference: PandaModel,
    robot_model: Any,
    state: Any,
    tolerances: ModelTolerances = MODEL_TOLERANCES,
) -> ModelCheck:
    """Compare the Pinocchio ``reference`` (gravity on) with the robot's model at ``state``.

    Args:
        reference: A :class:`PandaModel` of the arm with the workspace's base pose and
            gravity on (not the one :func:`without_gravity` changed).
        robot_model: libfranka's ``Model`` (``mass``, ``gravity``, ``zero_jacobian``).
        state: The robot state (``q``, ``O_T_EE``) to compare at.
        tolerances: The stated limits.

    Raises:
        RobotError: Any figure beyond its tolerance (the message lists them all).
    """
    q = np.asarray(state.q, dtype=float)
    base = reference.base
    R = base.rotation
    R6 = np.zeros((6, 6))
    R6[:3, :3] = R6[3:, 3:] = R
    M_r = column_major(robot_model.mass(state), N_JOINTS, N_JOINTS)
    g_r = np.asarray(robot_model.gravity(state), dtype=float)
    J_r = R6 @ column_major(robot_model.zero_jacobian(state), 6, N_JOINTS)
    T_r = column_major(state.O_T_EE, 4, 4)
    p_r = R @ T_r[:3, 3] + base.position_m
    R_r = R @ T_r[:3, :3]
    p_p, R_p = reference.forward_kinematics(q)
    cos = (np.trace(R_p.T @ R_r) - 1.0) / 2.0
    check = ModelCheck(
        gravity_nm=float(np.max(np.abs(reference.gravity(q) - g_r))),
        jacobian=float(np.max(np.abs(reference.jacobian(q) - J_r))),
        mass_relative=float(
            float(np.linalg.norm(reference.mass_matrix(q) - M_r))
            / max(float(np.linalg.norm(M_r)), 1e-12)
        ),
        position_m=float(np.linalg.norm(p_p - p_r)),
        rotation_rad=float(math.acos(min(1.0, max(-1.0, cos)))),
    )
    bad = check.violations(tolerances)
    if bad:
        raise RobotError(
            "the Pinocchio model and the robot's disagree at the current posture ("
            + ", ".join(bad)
            + "): check the end effector (F_T_EE) and load set in Desk or with set_load"
        )
    return check
