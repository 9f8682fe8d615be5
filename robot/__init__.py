"""Simulated (MuJoCo) and modelled (Pinocchio) Franka Panda arms, the impedance controller
of paper eq. 1-2, the scenes of the paper's three scenarios, a virtual operator and a task
monitor. Both sites import this package; frames and units are described in
:mod:`telemap.robot.types` (every Cartesian quantity is in the world frame of its workspace).

Names are loaded lazily (``import robot`` stays cheap; MuJoCo and Pinocchio load on first
use). The public API::

    from telemap.robot import (
        RobotError, SceneError,                               # errors (TelemapError tree)
        Pose, JointState, CartesianState, CartesianTarget, ControlMode,   # values
        PandaModel, KinematicTerms, Q_HOME, TORQUE_LIMITS_NM, EE_FRAME,   # Pinocchio model
        ImpedanceGains, SafetyLimits, LawParameters,          # the law's parameters
        impedance_law, limit_torque,                          # the pure law
        ImpedanceController,                                  # stateful 1 kHz wrapper
        RobotBackend, MujocoBackend, SimulatedArm,            # backends
        SCENARIOS, Scenario, Workspace, SceneObject, TaskSpec, Table, MotionSpec,
        load_scenario,                                        # scenes (TOML)
        SimulatedWorkspace, GRASP_RADIUS_M,                   # a workspace in MuJoCo
        TaskMonitor, TaskStatus,                              # task progress
        VirtualOperator, OperatorAction, HandParameters, Aim, min_jerk,
        display_available, ViewerWindow, run_interactive,     # interactive mode
    )

    scenario = load_scenario("pick-and-place")       # or a path to a .toml
    ws = scenario.remote                              # .object_ids, .positions_m (N,3)
    sim = SimulatedWorkspace(ws, dt_s=0.001, seed=0)  # a RobotBackend
    limits = SafetyLimits(workspace_min_m=ws.workspace_min_m, workspace_max_m=ws.workspace_max_m)
    ctl = ImpedanceController(PandaModel(base=ws.base), ImpedanceGains(), limits, dt_s=0.001)
    ctl.set_gains(ControlMode.HOLD, ImpedanceGains(kv=40.0))  # once: gains per mode
    ee = ctl.observe(sim.read())                      # CartesianState
    tau = ctl.compute(CartesianTarget(x_d, xd_d, R_d, w_d), ControlMode.TRACK)
    # ControlMode.BRAKE: TRACK with the BRAKE gains; HOLD: the pose captured on entry
    sim.write(tau); sim.step()                        # + sim.set_gripper(closed)
    frame = sim.perceive()                            # (ids, (N,3)) at 30 Hz, else None
    monitor = TaskMonitor(scenario, sim); status = monitor.update()
    op = VirtualOperator(scenario, seed=0, aim=Aim.LOCAL_OBJECTS)  # REMOTE_VIEW: direct
    action = op.step(time_s, ee_local)                # OperatorAction(wrench, gripper_closed,
                                                      #   clutch_request, phase, done, ...)
    local_sim.apply_external_wrench(action.wrench)    # the hand pushes the local arm
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from telemap.robot.backend import (
        RobotBackend as RobotBackend,
    )
    from telemap.robot.controller import (
        ImpedanceController as ImpedanceController,
    )
    from telemap.robot.errors import RobotError as RobotError
    from telemap.robot.errors import SceneError as SceneError
    from telemap.robot.gains import ImpedanceGains as ImpedanceGains
    from telemap.robot.gains import LawParameters as LawParameters
    from telemap.robot.gains import SafetyLimits as SafetyLimits
    from telemap.robot.law import impedance_law as impedance_law
    from telemap.robot.law import limit_torque as limit_torque
    from telemap.robot.min_jerk import min_jerk as min_jerk
    from telemap.robot.model import EE_FRAME as EE_FRAME
    from telemap.robot.model import Q_HOME as Q_HOME
    from telemap.robot.model import TORQUE_LIMITS_NM as TORQUE_LIMITS_NM
    from telemap.robot.model import KinematicTerms as KinematicTerms
    from telemap.robot.model import PandaModel as PandaModel
    from telemap.robot.monitor import TaskMonitor as TaskMonitor
    from telemap.robot.monitor import TaskStatus as TaskStatus
    from telemap.robot.operator import Aim as Aim
    from telemap.robot.operator import OperatorAction as OperatorAction
    from telemap.robot.operator import VirtualOperator as VirtualOperator
    from telemap.robot.operator_hand import HandParameters as HandParameters
    from telemap.robot.scenario import MotionSpec as MotionSpec
    from telemap.robot.scenario import Scenario as Scenario
    from telemap.robot.scenario import SceneObject as SceneObject
    from telemap.robot.scenario import Table as Table
    from telemap.robot.scenario import TaskSpec as TaskSpec
    from telemap.robot.scenario import Workspace as Workspace
    from telemap.robot.scene import SCENARIOS as SCENARIOS
    from telemap.robot.scene import load_scenario as load_scenario
    from telemap.robot.sim import MujocoBackend as MujocoBackend
    from telemap.robot.sim import SimulatedArm as SimulatedArm
    from telemap.robot.target import CartesianTarget as CartesianTarget
    from telemap.robot.types import CartesianState as CartesianState
    from telemap.robot.types import ControlMode as ControlMode
    from telemap.robot.types import JointState as JointState
    from telemap.robot.types import Pose as Pose
    from telemap.robot.viewer import ViewerWindow as ViewerWindow
    from telemap.robot.viewer import display_available as display_available
    from telemap.robot.viewer import run_interactive as run_interactive
    from telemap.robot.world import GRASP_RADIUS_M as GRASP_RADIUS_M
    from telemap.robot.world import SimulatedWorkspace as SimulatedWorkspace

_WHERE = {
    "RobotError": "telemap.robot.errors",
    "SceneError": "telemap.robot.errors",
    "Pose": "telemap.robot.types",
    "JointState": "telemap.robot.types",
    "CartesianState": "telemap.robot.types",
    "CartesianTarget": "telemap.robot.target",
    "ControlMode": "telemap.robot.types",
    "PandaModel": "telemap.robot.model",
    "KinematicTerms": "telemap.robot.model",
    "EE_FRAME": "telemap.robot.model",
    "Q_HOME": "telemap.robot.model",
    "TORQUE_LIMITS_NM": "telemap.robot.model",
    "ImpedanceGains": "telemap.robot.gains",
    "SafetyLimits": "telemap.robot.gains",
    "LawParameters": "telemap.robot.gains",
    "impedance_law": "telemap.robot.law",
    "limit_torque": "telemap.robot.law",
    "ImpedanceController": "telemap.robot.controller",
    "RobotBackend": "telemap.robot.backend",
    "MujocoBackend": "telemap.robot.sim",
    "SimulatedArm": "telemap.robot.sim",
    "SCENARIOS": "telemap.robot.scene",
    "Scenario": "telemap.robot.scenario",
    "Workspace": "telemap.robot.scenario",
    "SceneObject": "telemap.robot.scenario",
    "TaskSpec": "telemap.robot.scenario",
    "Table": "telemap.robot.scenario",
    "MotionSpec": "telemap.robot.scenario",
    "load_scenario": "telemap.robot.scene",
    "SimulatedWorkspace": "telemap.robot.world",
    "GRASP_RADIUS_M": "telemap.robot.world",
    "TaskMonitor": "telemap.robot.monitor",
    "TaskStatus": "telemap.robot.monitor",
    "VirtualOperator": "telemap.robot.operator",
    "OperatorAction": "telemap.robot.operator",
    "HandParameters": "telemap.robot.operator_hand",
    "Aim": "telemap.robot.operator",
    "min_jerk": "telemap.robot.min_jerk",
    "display_available": "telemap.robot.viewer",
    "ViewerWindow": "telemap.robot.viewer",
    "run_interactive": "telemap.robot.viewer",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'telemap.robot' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
