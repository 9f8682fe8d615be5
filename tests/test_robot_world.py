"""Simulated workspaces: scene contents, weld grasping, perception, scripted motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from telemap.robot.backend import RobotBackend
from telemap.robot.controller import ImpedanceController
from telemap.robot.errors import RobotError
from telemap.robot.model import PandaModel
from telemap.robot.scene import load_scenario
from telemap.robot.target import CartesianTarget
from telemap.robot.types import ControlMode
from telemap.robot.world import SimulatedWorkspace

MODEL = PandaModel()  # base at the origin in every shipped scene


class _Driver:
    """Moves the TCP of a simulated workspace to points with the impedance controller."""

    def __init__(self, sim: SimulatedWorkspace) -> None:
        self.sim = sim
        self.ctl = ImpedanceController(PandaModel(sim.ws.base))
        self.ee = self.ctl.observe(sim.read())
        self.R = self.ee.rotation.copy()

    def go(self, p: np.ndarray, seconds: float, R: np.ndarray | None = None) -> None:
        target = CartesianTarget(p, rotation=self.R if R is None else R)
        for _ in range(int(seconds / self.sim.dt_s)):
            self.ee = self.ctl.observe(self.sim.read())
            self.sim.write(self.ctl.compute(target, ControlMode.TRACK))
            self.sim.step()


def test_workspace_is_a_backend_and_objects_start_where_the_scene_says() -> None:
    s = load_scenario("pick-and-place")
    sim = SimulatedWorkspace(s.remote)
    assert isinstance(sim, RobotBackend)
    for o in s.remote.objects:
        np.testing.assert_allclose(sim.object_position_m(o.id), o.position_m, atol=1e-9)
    for _ in range(300):  # the ball rests on its cup
        sim.write(MODEL.gravity(sim.read().q))
        sim.step()
    np.testing.assert_allclose(
        sim.grasp_point_m("ball"), s.remote.object("ball").position_m, atol=2e-3
    )
    with pytest.raises(RobotError, match="no object"):
        sim.object_position_m("cup_purple")


def test_closed_gripper_at_the_ball_welds_it_and_opening_releases_it() -> None:
    s = load_scenario("pick-and-place")
    sim = SimulatedWorkspace(s.remote)
    d = _Driver(sim)
    ball0 = sim.grasp_point_m("ball")
    d.go(ball0 + np.array([0, 0, 0.1]), 1.2)
    sim.set_gripper(True)  # closed far from the ball: nothing is grasped
    d.go(ball0 + np.array([0, 0, 0.1]), 0.6)
    assert sim.holding is None
    sim.set_gripper(False)
    d.go(ball0, 1.2)
    sim.set_gripper(True)
    d.go(ball0, 0.2)
    assert sim.holding == "ball"
    offset = sim.grasp_point_m("ball") - d.ee.position_m
    d.go(ball0 + np.array([0.0, 0.05, 0.15]), 1.0)
    # the ball rides with the hand at the relative pose of the grasp
    np.testing.assert_allclose(sim.grasp_point_m("ball") - d.ee.position_m, offset, atol=5e-3)
    assert sim.grasp_point_m("ball")[2] > ball0[2] + 0.1
    sim.set_gripper(False)
    d.go(d.ee.position_m, 0.5)
    assert sim.holding is None
    assert sim.grasp_point_m("ball")[2] < ball0[2] + 0.02  # it fell


def test_perception_rate_and_noise_and_frozen_landmarks() -> None:
    s = load_scenario("moving-balls")
    sim = SimulatedWorkspace(s.remote, seed=3, perception_rate_hz=30.0, perception_noise_m=0.002)
    frames = []
    for _ in range(1000):
        f = sim.perceive()
        if f is not None:
            frames.append(f)
        sim.write(MODEL.gravity(sim.read().q))
        sim.step()
    assert 29 <= len(frames) <= 31
    ids, pos = frames[-1]
    assert ids == s.remote.object_ids
    truth = sim.landmark_positions_m()
    err = pos - truth
    assert 0.0 < np.abs(err).max() < 0.012
    with pytest.raises(RobotError, match="perception_rate_hz"):
        SimulatedWorkspace(s.remote, perception_rate_hz=0.0)


def test_remote_balls_move_smoothly_within_the_amplitude_and_local_ones_do_not() -> None:
    s = load_scenario("moving-balls")
    remote = SimulatedWorkspace(s.remote, seed=1)
    local = SimulatedWorkspace(s.local, seed=1)
    amp = s.remote.motion.amplitude_m if s.remote.motion else 0.0
    track = []
    for _ in range(2000):
        for sim in (remote, local):
            sim.write(MODEL.gravity(sim.read().q))
            sim.step()
        track.append(remote.grasp_point_m("ball_red"))
    track_a = np.array(track)
    start = s.remote.object("ball_red").position_m
    assert np.abs(track_a[:, :2] - start[:2]).max() <= amp + 1e-6
    assert np.linalg.norm(track_a[-1] - track_a[0]) > 1e-3  # it moved
    assert np.abs(np.diff(track_a, axis=0)).max() < 1e-3  # smoothly (per 1 ms)
    np.testing.assert_allclose(
        local.grasp_point_m("ball_red"), s.local.object("ball_red").position_m, atol=2e-3
    )
    # a different seed gives a different motion
    other = SimulatedWorkspace(s.remote, seed=2)
    t = 1.7
    assert (
        np.linalg.norm(
            other.scripted_position_m("ball_red", t) - remote.scripted_position_m("ball_red", t)
        )
        > 1e-4
    )


def test_a_welded_valve_turns_with_the_hand() -> None:
    s = load_scenario("valves-c2")
    sim = SimulatedWorkspace(s.remote)
    d = _Driver(sim)
    v = sim.grasp_point_m("valve_1")
    d.go(v + np.array([0, 0, 0.08]), 1.0)
    d.go(v, 1.0)
    sim.set_gripper(True)
    d.go(v, 0.2)
    assert sim.holding == "valve_1"
    for k in range(1, 11):
        a = math.radians(9.0 * k)
        Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        d.go(v, 0.15, R=Rz @ d.R)
    d.go(v, 0.8, R=Rz @ d.R)
    assert math.degrees(sim.valve_angle_rad("valve_1")) == pytest.approx(90.0, abs=6.0)
    assert abs(sim.valve_angle_rad("valve_2")) < 1e-3
    with pytest.raises(RobotError, match="not a valve"):
        sim.valve_angle_rad("nope")
