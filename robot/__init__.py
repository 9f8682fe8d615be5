"""Simulated (MuJoCo) and modelled (Pinocchio) Franka Panda arms, the impedance controller
of paper eq. 1-2, the three scenarios' scenes, a virtual operator and a task monitor.

Both sites import this package. Frames and units are described in :mod:`robot.types`.
Public API (names are loaded lazily, so ``import robot`` stays cheap)::

    from robot import (RobotError, SceneError, Pose, JointState, CartesianState,
                       CartesianTarget, ControlMode, PandaModel, ImpedanceGains,
                       SafetyLimits, impedance_law, limit_torque, ImpedanceController,
                       RobotBackend, MujocoBackend, SimulatedArm)

    model = PandaModel(base=Pose.from_xyz_yaw([0, 0, 0.75], 0.0))
    ctl = ImpedanceController(model, ImpedanceGains(), SafetyLimits(), dt_s=0.001)
    sim = SimulatedArm(model.base)               # a RobotBackend
    ee = ctl.observe(sim.read())                 # CartesianState (workspace frame)
    tau = ctl.compute(CartesianTarget(ee.position_m, rotation=ee.rotation), ControlMode.TRACK)
    sim.write(tau); sim.step()
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from robot.backend import (
        RobotBackend as RobotBackend,
    )
    from robot.controller import (
        ImpedanceController as ImpedanceController,
    )
    from robot.errors import RobotError as RobotError
    from robot.errors import SceneError as SceneError
    from robot.law import ImpedanceGains as ImpedanceGains
    from robot.law import SafetyLimits as SafetyLimits
    from robot.law import impedance_law as impedance_law
    from robot.law import limit_torque as limit_torque
    from robot.model import EE_FRAME as EE_FRAME
    from robot.model import Q_HOME as Q_HOME
    from robot.model import TORQUE_LIMITS_NM as TORQUE_LIMITS_NM
    from robot.model import KinematicTerms as KinematicTerms
    from robot.model import PandaModel as PandaModel
    from robot.monitor import TaskMonitor as TaskMonitor
    from robot.monitor import TaskStatus as TaskStatus
    from robot.operator import MAPPING_KINDS as MAPPING_KINDS
    from robot.operator import HandParameters as HandParameters
    from robot.operator import OperatorAction as OperatorAction
    from robot.operator import VirtualOperator as VirtualOperator
    from robot.operator import min_jerk as min_jerk
    from robot.scene import SCENARIOS as SCENARIOS
    from robot.scene import MotionSpec as MotionSpec
    from robot.scene import Scenario as Scenario
    from robot.scene import SceneObject as SceneObject
    from robot.scene import Table as Table
    from robot.scene import TaskSpec as TaskSpec
    from robot.scene import Workspace as Workspace
    from robot.scene import load_scenario as load_scenario
    from robot.sim import MujocoBackend as MujocoBackend
    from robot.sim import SimulatedArm as SimulatedArm
    from robot.types import CartesianState as CartesianState
    from robot.types import CartesianTarget as CartesianTarget
    from robot.types import ControlMode as ControlMode
    from robot.types import JointState as JointState
    from robot.types import Pose as Pose
    from robot.viewer import ViewerWindow as ViewerWindow
    from robot.viewer import display_available as display_available
    from robot.viewer import run_interactive as run_interactive
    from robot.world import GRASP_RADIUS_M as GRASP_RADIUS_M
    from robot.world import SimulatedWorkspace as SimulatedWorkspace

_WHERE = {
    "RobotError": "robot.errors",
    "SceneError": "robot.errors",
    "Pose": "robot.types",
    "JointState": "robot.types",
    "CartesianState": "robot.types",
    "CartesianTarget": "robot.types",
    "ControlMode": "robot.types",
    "PandaModel": "robot.model",
    "KinematicTerms": "robot.model",
    "EE_FRAME": "robot.model",
    "Q_HOME": "robot.model",
    "TORQUE_LIMITS_NM": "robot.model",
    "ImpedanceGains": "robot.law",
    "SafetyLimits": "robot.law",
    "impedance_law": "robot.law",
    "limit_torque": "robot.law",
    "ImpedanceController": "robot.controller",
    "RobotBackend": "robot.backend",
    "MujocoBackend": "robot.sim",
    "SimulatedArm": "robot.sim",
    "SCENARIOS": "robot.scene",
    "Scenario": "robot.scene",
    "Workspace": "robot.scene",
    "SceneObject": "robot.scene",
    "TaskSpec": "robot.scene",
    "Table": "robot.scene",
    "MotionSpec": "robot.scene",
    "load_scenario": "robot.scene",
    "SimulatedWorkspace": "robot.world",
    "GRASP_RADIUS_M": "robot.world",
    "TaskMonitor": "robot.monitor",
    "TaskStatus": "robot.monitor",
    "VirtualOperator": "robot.operator",
    "OperatorAction": "robot.operator",
    "HandParameters": "robot.operator",
    "MAPPING_KINDS": "robot.operator",
    "min_jerk": "robot.operator",
    "display_available": "robot.viewer",
    "ViewerWindow": "robot.viewer",
    "run_interactive": "robot.viewer",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'robot' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
