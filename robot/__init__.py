"""Simulated (MuJoCo) and modelled (Pinocchio) Franka Panda arms, the impedance controller
of paper eq. 1-2, the scenes of the paper's three scenarios, a virtual operator and a task
monitor. Both sites import this package; frames and units are described in
:mod:`robot.types` (every Cartesian quantity is in the world frame of its workspace).

Names are loaded lazily (``import robot`` stays cheap; MuJoCo and Pinocchio load on first
use). The public API::

    from robot import (
        RobotError, SceneError,                               # errors (TelemapError tree)
        Pose, JointState, CartesianState, CartesianTarget, ControlMode,   # values
        PandaModel, KinematicTerms, Q_HOME, TORQUE_LIMITS_NM, EE_FRAME,   # Pinocchio model
        ImpedanceGains, SafetyLimits, impedance_law, limit_torque,        # the pure law
        ImpedanceController,                                  # stateful 1 kHz wrapper
        RobotBackend, MujocoBackend, SimulatedArm,            # backends
        SCENARIOS, Scenario, Workspace, SceneObject, TaskSpec, Table, MotionSpec,
        load_scenario,                                        # scenes (TOML)
        SimulatedWorkspace, GRASP_RADIUS_M,                   # a workspace in MuJoCo
        TaskMonitor, TaskStatus,                              # task progress
        VirtualOperator, OperatorAction, HandParameters, MAPPING_KINDS, min_jerk,
        display_available, ViewerWindow, run_interactive,     # interactive mode
    )

    scenario = load_scenario("pick-and-place")       # or a path to a .toml
    ws = scenario.remote                              # .object_ids, .positions_m (N,3)
    sim = SimulatedWorkspace(ws, dt_s=0.001, seed=0)  # a RobotBackend
    limits = SafetyLimits(workspace_min_m=ws.workspace_min_m, workspace_max_m=ws.workspace_max_m)
    ctl = ImpedanceController(PandaModel(base=ws.base), ImpedanceGains(), limits, dt_s=0.001)
    ee = ctl.observe(sim.read())                      # CartesianState
    tau = ctl.compute(CartesianTarget(x_d, xd_d, R_d, w_d), ControlMode.TRACK)
    sim.write(tau); sim.step()                        # + sim.set_gripper(closed)
    frame = sim.perceive()                            # (ids, (N,3)) at 30 Hz, else None
    monitor = TaskMonitor(scenario, sim); status = monitor.update()
    op = VirtualOperator(scenario, seed=0, mapping_kind="locally-linear")
    action = op.step(time_s, ee_local)                # OperatorAction(wrench, gripper_closed,
                                                      #   clutch_request, phase, done, ...)
    local_sim.apply_external_wrench(action.wrench)    # the hand pushes the local arm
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
