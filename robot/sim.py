"""MuJoCo backends: a bare arm (:class:`SimulatedArm`) and a full workspace scene.

Both implement :class:`telemap.robot.backend.RobotBackend`. The control period ``dt_s`` is split
into ``substeps`` MuJoCo steps (``dt_s`` must be a multiple of the physics step, 1 ms by
default). Simulation-only extras: :meth:`MujocoBackend.apply_external_wrench` (a hand
pushing the TCP), :meth:`MujocoBackend.set_state`.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from telemap.rate import TickSource
from telemap.robot.errors import RobotError
from telemap.robot.mjcf import ARM_ACTUATORS, FINGER_ACTUATORS, TCP_SITE, panda_spec
from telemap.robot.model import FINGER_JOINT_NAMES, PANDA_JOINT_NAMES, Q_HOME
from telemap.robot.types import N_JOINTS, JointState, Pose

__all__ = ["MujocoBackend", "SimulatedArm"]

FloatArray = NDArray[np.float64]
FINGER_OPEN_M = 0.04
FINGER_CLOSED_M = 0.0


def _as_slice(idx: NDArray[np.int_]) -> slice | NDArray[np.int_]:
    """A slice when the indices are contiguous (faster to read and write), else the array."""
    if len(idx) and (np.diff(idx) == 1).all():
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


class MujocoBackend:
    """A Panda inside a compiled MuJoCo model, driven by joint torques.

    Args:
        model: Compiled model containing the Panda of :func:`telemap.robot.mjcf.panda_spec`.
        dt_s: Control period [s], a multiple of ``model.opt.timestep``.
        q0: Initial arm posture [rad] (default :data:`telemap.robot.model.Q_HOME`).
        gripper_closed: Initial gripper state.
    """

    #: No time of its own: the site paces the simulator on the wall clock at ``--rate``.
    clock: TickSource | None = None
    #: MuJoCo applies exactly the torque written: the law includes g(q) + c(q, q̇).
    robot_adds_gravity = False

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        dt_s: float = 0.001,
        q0: FloatArray | None = None,
        gripper_closed: bool = False,
    ) -> None:
        h = float(model.opt.timestep)
        n = round(dt_s / h) if math.isfinite(dt_s) else 0
        if n < 1 or abs(n * h - dt_s) > 1e-9:
            raise RobotError(
                f"dt_s={dt_s!r} s must be a positive multiple of the physics step {h} s"
            )
        self.model = model
        self.data = mujoco.MjData(model)
        self.dt_s = float(dt_s)
        self.substeps = n
        self._qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in PANDA_JOINT_NAMES])
        self._dadr = np.array([model.jnt_dofadr[model.joint(j).id] for j in PANDA_JOINT_NAMES])
        self._fadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in FINGER_JOINT_NAMES])
        self._act = np.array([model.actuator(a).id for a in ARM_ACTUATORS])
        self._fact = np.array([model.actuator(a).id for a in FINGER_ACTUATORS])
        self._site = model.site(TCP_SITE).id
        self._qsl = _as_slice(self._qadr)
        self._dsl = _as_slice(self._dadr)
        self._asl = _as_slice(self._act)
        self._jac = np.zeros((6, model.nv))
        # The per-tick calls keep views of MjData's arrays (fixed buffers for the model's
        # life) and of the Jacobian's halves: each MjData attribute access builds a new view.
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl
        self._qfrc = self.data.qfrc_applied
        self._jacp, self._jacr, self._jac_t = self._jac[:3], self._jac[3:], self._jac.T
        self._f0, self._f1 = (int(i) for i in self._fadr)
        self._wrench = np.zeros(6)
        self._wrench_on = False
        self._closed = False
        self._closed_flag = False
        self.set_state(Q_HOME if q0 is None else q0)
        self.set_gripper(gripper_closed)
        self.data.qpos[self._fadr] = FINGER_CLOSED_M if gripper_closed else FINGER_OPEN_M
        mujoco.mj_forward(self.model, self.data)

    # -- RobotBackend --------------------------------------------------------------------
    def read(self) -> JointState:
        """Joint state now (simulated time in ``time_s``)."""
        qpos = self._qpos
        return JointState.from_backend(
            qpos[self._qsl],
            self._qvel[self._dsl],
            float(self.data.time),
            float(qpos[self._f0] + qpos[self._f1]),
        )

    def write(self, tau_nm: FloatArray) -> None:
        """Set motor torques [N m] (7,); non-finite values are refused.

        MuJoCo clamps them to the motors' ``ctrlrange`` (the Panda's torque limits).
        """
        tau = np.asarray(tau_nm, dtype=float)
        if tau.shape != (N_JOINTS,) or not math.isfinite(tau.dot(tau)):
            raise RobotError(f"write: torques must be 7 finite numbers, got {tau!r}")
        self._ctrl[self._asl] = tau

    def step(self) -> None:
        """Advance one control period (``substeps`` physics steps)."""
        model, data, before = self.model, self.data, self._before_physics_step
        for _ in range(self.substeps):
            before()
            mujoco.mj_step(model, data)
        self._after_control_step()

    def set_gripper(self, closed: bool) -> None:
        """Command the finger servos to closed (0 m) or open (0.04 m each)."""
        self._closed = bool(closed)
        width = FINGER_CLOSED_M if closed else FINGER_OPEN_M
        self.data.ctrl[self._fact] = width

    def close(self) -> None:
        """Zero the torques (nothing else to release in simulation)."""
        self.data.ctrl[self._act] = 0.0
        self._closed_flag = True

    # -- simulation extras ---------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time [s]."""
        return float(self.data.time)

    @property
    def gripper_closed(self) -> bool:
        """Last gripper command."""
        return self._closed

    def set_state(self, q: FloatArray, dq: FloatArray | None = None) -> None:
        """Teleport the arm to ``q`` [rad] with velocity ``dq`` [rad/s] (default zero)."""
        qa = np.asarray(q, dtype=float)
        if qa.shape != (N_JOINTS,) or not np.isfinite(qa).all():
            raise RobotError(f"set_state: q must be 7 finite numbers, got {qa!r}")
        self.data.qpos[self._qadr] = qa
        self.data.qvel[self._dadr] = 0.0 if dq is None else np.asarray(dq, dtype=float)
        mujoco.mj_forward(self.model, self.data)

    def apply_external_wrench(self, wrench: FloatArray | None) -> None:
        """Push the TCP with ``wrench`` = [force (N); torque (N m)] in the world frame.

        Stays applied until changed; None or zeros removes it. Applied as Jᵀ w at the TCP
        point on every physics step (simulation only: a hand on the end effector).
        """
        if wrench is None:
            self._wrench[:] = 0.0
            self._wrench_on = False
            self.data.qfrc_applied[:] = 0.0
            return
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not math.isfinite(w.dot(w)):  # NaN, inf (or |w| > 1e150)
            raise RobotError(f"apply_external_wrench: need 6 finite numbers, got {w!r}")
        self._wrench[:] = w
        self._wrench_on = any(w.tolist())  # (w.any() costs a few times more, every tick)
        if not self._wrench_on:
            self.data.qfrc_applied[:] = 0.0

    def tcp_pose(self) -> tuple[FloatArray, FloatArray]:
        """Ground-truth TCP position [m] and rotation (3x3) from the simulator (copies)."""
        d = self.data
        return d.site_xpos[self._site].copy(), d.site_xmat[self._site].reshape(3, 3).copy()

    # -- hooks ---------------------------------------------------------------------------
    def _before_physics_step(self) -> None:
        if self._wrench_on:
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self._site)
            np.dot(self._jac_t, self._wrench, out=self._qfrc)

    def _after_control_step(self) -> None:
        """Called after each control period (scene logic in subclasses)."""


class SimulatedArm(MujocoBackend):
    """A Panda alone (no table, no objects) with its base at ``base``.

    Args:
        base: Pose of ``panda_link0`` in the world frame.
        dt_s: Control period [s].
        q0: Initial posture [rad].
        timestep_s: Physics step [s].
    """

    def __init__(
        self,
        base: Pose | None = None,
        *,
        dt_s: float = 0.001,
        q0: FloatArray | None = None,
        timestep_s: float = 0.001,
    ) -> None:
        self.base = base if base is not None else Pose()
        super().__init__(panda_spec(self.base, timestep_s=timestep_s).compile(), dt_s=dt_s, q0=q0)
