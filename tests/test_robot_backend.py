"""RobotBackend is a structural protocol: anything with its calls is a backend."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from telemap.robot.backend import RobotBackend
from telemap.robot.types import JointState


class _Recorder:
    dt_s = 0.001
    clock = None  # paced on the wall clock, like the simulator
    robot_adds_gravity = False

    def __init__(self) -> None:
        self.tau = np.zeros(7)
        self.t = 0.0

    def read(self) -> JointState:
        return JointState(np.zeros(7), np.zeros(7), self.t)

    def write(self, tau_nm: NDArray[np.float64]) -> None:
        self.tau = np.array(tau_nm)

    def step(self) -> None:
        self.t += self.dt_s

    def set_gripper(self, closed: bool) -> None:
        self.closed = closed

    def close(self) -> None:
        pass


def test_a_plain_class_with_the_calls_is_a_backend() -> None:
    backend: RobotBackend = _Recorder()
    assert isinstance(backend, RobotBackend)
    backend.write(np.ones(7))
    backend.step()
    assert backend.read().time_s == 0.001


def test_an_object_missing_a_call_is_not() -> None:
    class NoStep:
        dt_s = 0.001

        def read(self) -> JointState:
            return JointState(np.zeros(7), np.zeros(7))

    assert not isinstance(NoStep(), RobotBackend)
