"""TaskMonitor: progress, completion and the visit order, driven by scripted motions."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from telemap.robot.controller import ImpedanceController
from telemap.robot.model import PandaModel
from telemap.robot.monitor import TaskMonitor
from telemap.robot.scene import load_scenario
from telemap.robot.target import CartesianTarget
from telemap.robot.types import ControlMode
from telemap.robot.world import SimulatedWorkspace


def rotation_about_z(angle_rad: float) -> np.ndarray:
    """R_z(angle) (Pinocchio's exponential map)."""
    return pin.exp3(np.array([0.0, 0.0, angle_rad]))


class _Driver:
    def __init__(self, sim: SimulatedWorkspace, monitor: TaskMonitor) -> None:
        self.sim, self.monitor = sim, monitor
        self.ctl = ImpedanceController(PandaModel(sim.ws.base))
        self.ee = self.ctl.observe(sim.read())
        self.R = self.ee.rotation.copy()
        self.progress: list[float] = []

    def go(self, p: np.ndarray, seconds: float, R: np.ndarray | None = None) -> None:
        target = CartesianTarget(p, rotation=self.R if R is None else R)
        for k in range(int(seconds / self.sim.dt_s)):
            self.ee = self.ctl.observe(self.sim.read())
            self.sim.write(self.ctl.compute(target, ControlMode.TRACK))
            self.sim.step()
            if k % 10 == 0:
                self.progress.append(self.monitor.update().progress)


def test_pick_and_place_completes_and_records_the_cup_order() -> None:
    s = load_scenario("pick-and-place")
    sim = SimulatedWorkspace(s.remote)
    mon = TaskMonitor(s, sim)
    d = _Driver(sim, mon)
    up = np.array([0.0, 0.0, 0.08])
    ball = sim.grasp_point_m("ball")
    d.go(ball + up, 1.0)
    d.go(ball, 0.8)
    sim.set_gripper(True)
    d.go(ball, 0.2)
    assert 0.0 < mon.update().progress < 1.0
    assert not mon.status.completed
    gray = s.remote.object("cup_gray").position_m
    pink = s.remote.object("cup_pink").position_m
    d.go(ball + up, 0.5)
    d.go(gray + up, 1.0)
    d.go(pink + up, 1.2)
    d.go(pink + np.array([0, 0, 0.035]), 0.6)
    sim.set_gripper(False)
    d.go(pink + up, 0.6)
    st = mon.update()
    assert st.completed
    assert st.progress == 1.0
    assert st.visited == ("cup_yellow", "cup_gray", "cup_pink")
    assert st.completed_at_s is not None
    assert st.completed_at_s <= st.time_s
    assert all(b >= a for a, b in zip(d.progress, d.progress[1:], strict=False))


def test_placing_on_the_wrong_cup_is_not_completion() -> None:
    s = load_scenario("pick-and-place")
    sim = SimulatedWorkspace(s.remote)
    mon = TaskMonitor(s, sim)
    d = _Driver(sim, mon)
    ball = sim.grasp_point_m("ball")
    d.go(ball + np.array([0, 0, 0.08]), 1.0)
    d.go(ball, 0.8)
    sim.set_gripper(True)
    d.go(ball, 0.2)
    green = s.remote.object("cup_green").position_m
    d.go(green + np.array([0, 0, 0.08]), 1.5)
    d.go(green + np.array([0, 0, 0.035]), 0.6)
    sim.set_gripper(False)
    d.go(green + np.array([0, 0, 0.08]), 0.4)
    st = mon.update()
    assert not st.completed
    assert st.visited[-1] == "cup_green"
    assert st.progress < 1.0


def test_valve_progress_counts_turned_valves() -> None:
    s = load_scenario("valves-c1")
    sim = SimulatedWorkspace(s.remote)
    mon = TaskMonitor(s, sim)
    d = _Driver(sim, mon)
    v = sim.grasp_point_m("valve_2")
    d.go(v + np.array([0, 0, 0.08]), 1.0)
    d.go(v, 0.8)
    sim.set_gripper(True)
    d.go(v, 0.2)
    for k in range(1, 13):
        d.go(v, 0.12, R=rotation_about_z(math.radians(8.0 * k)) @ d.R)
    d.go(v, 0.6, R=rotation_about_z(math.radians(96.0)) @ d.R)
    st = mon.update()
    assert st.visited == ("valve_2",)
    assert st.progress >= 0.25 * 0.95
    assert st.progress <= 0.25 + 1e-9
    assert not st.completed


def test_balls_in_the_container_count() -> None:
    s = load_scenario("moving-balls")
    sim = SimulatedWorkspace(s.local)
    mon = TaskMonitor(s, sim)
    assert mon.update().progress == 0.0
    c = s.local.object("container").position_m
    qa = sim._free_qadr["ball_green"]  # put the ball into the container by hand
    sim.data.qpos[qa : qa + 3] = c - np.array([0, 0, 0.03])
    g = PandaModel().gravity(sim.read().q)
    for _ in range(300):
        sim.write(g)
        sim.step()
    st = mon.update()
    assert st.progress == 0.25
    assert st.visited == ("ball_green",)
