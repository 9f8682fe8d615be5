"""MuJoCo model of the Panda built from the same URDF as :class:`telemap.robot.model.PandaModel`.

``mujoco.MjSpec`` reads the URDF once the ``package://`` prefixes are replaced by absolute
paths; it drops the ``.dae`` visual meshes (MuJoCo cannot read COLLADA) and keeps the
``.stl`` collision meshes, which are used for display. ``fusestatic`` is turned off so the
``panda_hand_tcp`` body survives and its pose matches Pinocchio's frame exactly.

Added on top of the URDF: torque motors with the Panda's limits (87 N m joints 1-4, 12 N m
joints 5-7), joint damping and armature (:data:`telemap.robot.model.JOINT_DAMPING_NMS`,
:data:`telemap.robot.model.ARMATURE_KGM2`), a position servo per finger, a ``tcp`` site. The arm's
geoms do not collide (the virtual operator and the mapping keep the arm above the table;
grasping uses weld constraints, see :mod:`telemap.robot.sim`).
"""

from __future__ import annotations

import functools

import mujoco

from telemap.robot.assets import panda_package_root, panda_urdf_path
from telemap.robot.model import (
    ARMATURE_KGM2,
    EE_FRAME,
    FINGER_JOINT_NAMES,
    JOINT_DAMPING_NMS,
    PANDA_JOINT_NAMES,
    TORQUE_LIMITS_NM,
)
from telemap.robot.types import Pose

__all__ = ["ARM_ACTUATORS", "FINGER_ACTUATORS", "TCP_SITE", "panda_spec"]

TCP_SITE = "tcp"
ARM_ACTUATORS = tuple(f"motor{i}" for i in range(1, 8))
FINGER_ACTUATORS = ("finger1", "finger2")
#: Finger servo gain [N/m] and force limit [N] (Franka hand: 70 N continuous per pair).
FINGER_KP_NPM = 400.0
FINGER_FORCE_N = 35.0


@functools.cache
def _urdf_text() -> str:
    root = str(panda_package_root()).replace("\\", "/").rstrip("/") + "/"
    return panda_urdf_path().read_text().replace("package://", root)


def panda_spec(base: Pose | None = None, *, timestep_s: float = 0.001) -> mujoco.MjSpec:
    """A fresh ``MjSpec`` of the Panda (arm + hand) with its base at ``base``.

    Args:
        base: Pose of ``panda_link0`` in the world (workspace) frame.
        timestep_s: Simulation step [s].

    Returns:
        The spec; callers may add a table and objects before ``compile()``.
    """
    base = base if base is not None else Pose()
    spec = mujoco.MjSpec.from_string(_urdf_text())
    spec.compiler.fusestatic = False
    spec.option.timestep = float(timestep_s)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    link0 = spec.body("panda_link0")
    link0.pos = base.position_m.tolist()
    link0.quat = base.quat_wxyz.tolist()
    for body in spec.bodies:
        for geom in body.geoms:
            geom.contype = 0
            geom.conaffinity = 0
            geom.rgba = [0.92, 0.92, 0.95, 1.0]
    for name in PANDA_JOINT_NAMES:
        j = spec.joint(name)
        j.damping = [JOINT_DAMPING_NMS, 0.0, 0.0]
        j.armature = ARMATURE_KGM2
    for name in FINGER_JOINT_NAMES:
        spec.joint(name).damping = [2.0, 0.0, 0.0]
    for act_name, joint_name, limit in zip(
        ARM_ACTUATORS, PANDA_JOINT_NAMES, TORQUE_LIMITS_NM, strict=True
    ):
        a = spec.add_actuator(name=act_name, target=joint_name)
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        a.set_to_motor()
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.ctrlrange = [-float(limit), float(limit)]
    for act_name, joint_name in zip(FINGER_ACTUATORS, FINGER_JOINT_NAMES, strict=True):
        a = spec.add_actuator(name=act_name, target=joint_name)
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        a.set_to_position(kp=FINGER_KP_NPM)
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.ctrlrange = [0.0, 0.04]
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-FINGER_FORCE_N, FINGER_FORCE_N]
    spec.body(EE_FRAME).add_site(name=TCP_SITE, size=[0.005, 0.005, 0.005], rgba=[1, 0, 0, 1])
    return spec
