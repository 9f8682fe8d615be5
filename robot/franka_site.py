"""What a site needs around a real Franka: the backend, the checked model, the objects.

:func:`open_franka` is the one call of the site runner (``telemap local|remote --robot
franka --robot-host HOST``): connect (:func:`telemap.robot.franka_connect.connect`), compare the
Pinocchio model with the robot's at the current posture
(:func:`telemap.robot.franka_model.check_models`, refused beyond the stated tolerances),
and return the backend with the model the controller runs on (gravity left to libfranka).
"""

from __future__ import annotations

import signal
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telemap.robot.errors import RobotError
from telemap.robot.franka import FrankaBackend
from telemap.robot.franka_connect import FrankaConfig, connect
from telemap.robot.franka_model import FrankaModel, check_models, without_gravity
from telemap.robot.model import PandaModel
from telemap.robot.types import Pose

__all__ = ["SceneObjects", "install_recovery_signal", "open_franka", "require_upright"]

FloatArray = NDArray[np.float64]


def require_upright(base: Pose) -> None:
    """Refuse a base that is not upright: libfranka's gravity assumes an upright robot."""
    z = base.rotation[:, 2]
    if z[2] < 1.0 - 1e-6:
        raise RobotError(f"--robot franka: the scene's robot base must be upright (z {z.tolist()})")


def open_franka(
    base: Pose, host: str, robot_model: str, config: FrankaConfig | None = None
) -> tuple[FrankaBackend, Any]:
    """Connect to the Franka at ``host``; check the models; the backend and the law's model.

    Args:
        base: The robot base in the workspace frame (the scene file's ``base``).
        host: The robot's address.
        robot_model: ``pinocchio`` (the URDF, gravity off) or ``franka`` (the robot's own).
        config: Everything else (collision thresholds, load, gripper); default for ``host``.

    Raises:
        RobotError: Unreachable, refused, or the models disagree (the backend is closed).
    """
    require_upright(base)
    backend = connect(config or FrankaConfig(host=host))
    try:
        # armature 0: the simulator's rotor inertia is not the robot's (its M has its own)
        reference = PandaModel(base=base, armature_kgm2=0.0)
        check_models(reference, backend.model, backend.last_state)
        if robot_model == "franka":
            return backend, FrankaModel(backend, base)
        return backend, without_gravity(PandaModel(base=base, armature_kgm2=0.0))
    except BaseException:
        backend.close()
        raise


def install_recovery_signal(backend: FrankaBackend) -> Any:
    """SIGUSR1 becomes the operator's recovery command; returns the previous handler."""
    return signal.signal(signal.SIGUSR1, lambda _sig, _frame: backend.request_recovery())


class SceneObjects:
    """A perception source for a site without cameras: the scene file's object positions.

    ``perceive()`` gives them once (the first frame), then None: measure the objects'
    positions in the workspace frame and write them into the scene file.
    """

    def __init__(self, ids: tuple[str, ...], positions_m: FloatArray) -> None:
        self._frame: tuple[tuple[str, ...], FloatArray] | None = (
            tuple(ids),
            np.array(positions_m, dtype=float),
        )

    def perceive(self) -> tuple[tuple[str, ...], FloatArray] | None:
        """The scene's positions on the first call, None afterwards."""
        frame, self._frame = self._frame, None
        return frame
