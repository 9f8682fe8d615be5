"""Pinocchio model of the Franka Panda arm (7 DoF, fingers locked), in a workspace frame.

Built from the ``example-robot-data`` URDF. The two finger joints are locked at
``finger_m`` in a reduced model, so the arm's dynamics include the hand and fingers as one
rigid body. The base pose is folded into the first joint placement, so every quantity the
model returns is in the workspace frame (see :mod:`telemap.robot.types`). The end-effector frame is
``panda_hand_tcp`` (10.34 cm beyond the hand flange, between the fingertips).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from telemap.robot.assets import panda_urdf_path
from telemap.robot.errors import RobotError
from telemap.robot.types import N_JOINTS, Pose

__all__ = [
    "ARMATURE_KGM2",
    "EE_FRAME",
    "FINGER_JOINT_NAMES",
    "JOINT_DAMPING_NMS",
    "PANDA_JOINT_NAMES",
    "Q_HOME",
    "Q_MAX",
    "Q_MIN",
    "TORQUE_LIMITS_NM",
    "KinematicTerms",
    "PandaModel",
]

FloatArray = NDArray[np.float64]

EE_FRAME = "panda_hand_tcp"
PANDA_JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINT_NAMES = ("panda_finger_joint1", "panda_finger_joint2")
#: Franka Panda joint torque limits τ_max [N m] (joints 1-4: 87, joints 5-7: 12).
TORQUE_LIMITS_NM = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
TORQUE_LIMITS_NM.flags.writeable = False
#: Joint limits [rad] (URDF).
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
Q_MIN.flags.writeable = False
Q_MAX.flags.writeable = False
#: The usual "ready" posture: TCP about 0.31 m in front of the base, 0.49 m up, pointing down.
Q_HOME = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5708, 0.785398])
Q_HOME.flags.writeable = False
#: Rotor inertia added to each joint [kg m²] (same value in MuJoCo and Pinocchio).
ARMATURE_KGM2 = 0.1
#: Viscous joint damping of the simulated arm [N m s/rad] (MuJoCo only: the robot's friction).
JOINT_DAMPING_NMS = 1.0


class _GravityModel(Protocol):
    """What :class:`KinematicTerms` reads from its model: g(q), on first access of ``g``."""

    def gravity(self, q: FloatArray) -> FloatArray: ...


class KinematicTerms:
    """Terms of the last :meth:`PandaModel.compute` (replaced on every call; do not mutate).

    The loop needs only the pose, J and the bias torque g + c (what Pinocchio's
    ``nonLinearEffects`` returns); the other terms are derived on first access, so a 1 kHz
    tick does not pay for them.

    Attributes:
        pose: TCP pose as Pinocchio's ``SE3`` (workspace frame).
        H: The same pose as a homogeneous matrix (4x4).
        J: TCP Jacobian (6x7), rows [linear; angular], world-aligned.
        nle: Bias torque g(q) + c(q, q̇) [N m] (7,).
        twist: J q̇ = [ẋ; ω] [m/s, rad/s] (6,), world-aligned.
        q: Joint positions the terms were computed at [rad] (7,).
        dq: Joint velocities [rad/s] (7,).
        M: Joint-space mass matrix M(q) [kg m²] (7x7), filled only if asked for.
    """

    __slots__ = ("H", "J", "M", "_g", "_model", "dq", "nle", "pose", "q", "twist")

    def __init__(self, model: _GravityModel) -> None:
        self._model = model
        self.pose = pin.SE3.Identity()
        self.H = np.eye(4)
        self.J = np.zeros((6, N_JOINTS))
        self.nle = np.zeros(N_JOINTS)
        self.twist = np.zeros(6)
        self.q = np.zeros(N_JOINTS)
        self.dq = np.zeros(N_JOINTS)
        self.M = np.zeros((N_JOINTS, N_JOINTS))
        self._g: FloatArray | None = None

    @property
    def position_m(self) -> FloatArray:
        """TCP position x [m] (3,) (a view of :attr:`H`)."""
        return self.H[:3, 3]

    @property
    def rotation(self) -> FloatArray:
        """Hand orientation R (3x3) (a view of :attr:`H`)."""
        return self.H[:3, :3]

    @property
    def g(self) -> FloatArray:
        """Gravity torque g(q) [N m] (7,), computed on first access."""
        if self._g is None:
            self._g = self._model.gravity(self.q)
        return self._g

    @property
    def c(self) -> FloatArray:
        """Coriolis/centrifugal torque c(q, q̇) = C(q, q̇) q̇ = nle - g [N m] (7,)."""
        return np.asarray(self.nle - self.g, dtype=np.float64)


class PandaModel:
    """Rigid-body model of the Panda arm for the controller (Pinocchio, reduced 7-DoF).

    Args:
        base: Pose of ``panda_link0`` in the workspace frame (default: at the origin).
        finger_m: Position at which each finger joint is locked [m] (0 to 0.04).
        armature_kgm2: Rotor inertia added to each joint's diagonal of M [kg m²].

    All buffers are allocated here; :meth:`compute` allocates nothing of size.
    """

    def __init__(
        self,
        base: Pose | None = None,
        *,
        finger_m: float = 0.04,
        armature_kgm2: float = ARMATURE_KGM2,
    ) -> None:
        if not 0.0 <= finger_m <= 0.04:
            raise RobotError(f"PandaModel: finger_m must be in [0, 0.04] m, got {finger_m!r}")
        if not armature_kgm2 >= 0.0:
            raise RobotError(f"PandaModel: armature_kgm2 must be >= 0, got {armature_kgm2!r}")
        self.base = base if base is not None else Pose()
        full = pin.buildModelFromUrdf(str(panda_urdf_path()))
        q_ref = pin.neutral(full)
        locked = []
        for name in FINGER_JOINT_NAMES:
            jid = full.getJointId(name)
            q_ref[full.joints[jid].idx_q] = finger_m
            locked.append(jid)
        model = pin.buildReducedModel(full, locked, q_ref)
        if model.nq != N_JOINTS:
            raise RobotError(f"PandaModel: expected 7 arm joints, the URDF gives nq={model.nq}")
        base_se3 = pin.SE3(self.base.rotation, self.base.position_m)
        model.jointPlacements[1] = base_se3 * model.jointPlacements[1]
        model.armature = np.full(N_JOINTS, float(armature_kgm2))
        self.model = model
        self.data = model.createData()
        self.frame_id = model.getFrameId(EE_FRAME)
        self.finger_m = float(finger_m)
        self.terms = KinematicTerms(self)
        self._lwa = pin.LOCAL_WORLD_ALIGNED

    def compute(
        self, q: FloatArray, dq: FloatArray, *, mass_matrix: bool = False
    ) -> KinematicTerms:
        """Compute the TCP pose, J and g + c (and M(q) if asked) into :attr:`terms`.

        Five Pinocchio calls and nothing else: on a slow machine each small numpy operation
        in a 1 kHz loop costs about a microsecond and evicts the caches the next call needs.
        The twist is the frame velocity from the joint velocities ``nonLinearEffects`` has
        just computed (cheaper than J q̇ in numpy).

        Args:
            q: Joint positions [rad] (7,), kept by reference (pass arrays you do not mutate).
            dq: Joint velocities [rad/s] (7,), kept by reference.
            mass_matrix: Also run CRBA for M(q).

        Returns:
            :attr:`terms` (its arrays are replaced, valid until the next call).
        """
        m, d, t, f = self.model, self.data, self.terms, self.frame_id
        pin.computeJointJacobians(m, d, q)
        t.pose = pin.updateFramePlacement(m, d, f)
        t.H = t.pose.homogeneous
        t.J = pin.getFrameJacobian(m, d, f, self._lwa)
        t.nle = pin.nonLinearEffects(m, d, q, dq)
        t.twist = pin.getFrameVelocity(m, d, f, self._lwa).vector
        t.q, t.dq, t._g = q, dq, None
        if mass_matrix:
            M = pin.crba(m, d, q)
            t.M = np.triu(M) + np.triu(M, 1).T
        return t

    def forward_kinematics(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """TCP position [m] and rotation (3x3) at ``q`` (copies)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        oMf = self.data.oMf[self.frame_id]
        return oMf.translation.copy(), oMf.rotation.copy()

    def jacobian(self, q: FloatArray) -> FloatArray:
        """World-aligned TCP Jacobian (6x7), rows [linear; angular] (copy)."""
        t = self.compute(np.asarray(q, dtype=float), np.zeros(N_JOINTS))
        return t.J.copy()

    def gravity(self, q: FloatArray) -> FloatArray:
        """Gravity torque g(q) [N m] (copy)."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)))

    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """Mass matrix M(q) [kg m²] including the armature (symmetric copy)."""
        M = pin.crba(self.model, self.data, np.asarray(q, dtype=float))
        return np.triu(M) + np.triu(M, 1).T

    def inverse_kinematics(
        self,
        position_m: FloatArray,
        rotation: FloatArray | None = None,
        *,
        q0: FloatArray | None = None,
        iterations: int = 200,
        tolerance_m: float = 1e-5,
    ) -> FloatArray:
        """Joint positions that put the TCP at ``position_m`` (and ``rotation``), near ``q0``.

        Damped least squares on the 6-D (or 3-D) pose error with a small pull toward
        ``q0``; joint limits are respected by clipping. Used to set initial postures.

        Raises:
            RobotError: No solution within ``tolerance_m`` (target out of reach).
        """
        q = np.array(Q_HOME if q0 is None else q0, dtype=float)
        target_p = np.asarray(position_m, dtype=float)
        rows = slice(0, 6) if rotation is not None else slice(0, 3)
        err = np.zeros(6)
        for _ in range(iterations):
            p, R = self.forward_kinematics(q)
            err[:3] = target_p - p
            if rotation is not None:
                err[3:] = pin.log3(np.asarray(rotation, dtype=float) @ R.T)
            if np.linalg.norm(err[rows]) < tolerance_m:
                return q
            J = self.jacobian(q)[rows]
            lam = 1e-3
            dq = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(J.shape[0]), err[rows])
            q = np.clip(q + np.clip(dq, -0.2, 0.2), Q_MIN, Q_MAX)
        raise RobotError(
            f"inverse kinematics: TCP cannot reach {target_p.tolist()} m "
            f"(remaining error {np.linalg.norm(err[rows]):.4f})"
        )
