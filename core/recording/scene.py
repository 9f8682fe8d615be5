"""What the recording draws of a workspace besides the samples: the robot and the objects.

:class:`SceneSpec` is the picklable description the writer process needs: the Panda's URDF
(the one :mod:`telemap.robot.model` builds its model from, found by
:func:`telemap.robot.assets.panda_urdf_path`), the robot base pose, the table and the
scene's objects (kind, landmark, radius, colour), and the names of the simulator bodies
that move (balls and their boards, valve handles). :class:`BodyProbe` is the loop's side:
it copies those bodies' poses out of the simulator into the recorder's preallocated
columns (two ``np.take`` into given rows, no allocation). A backend without a simulator
model (a real robot) has no probe; its objects are drawn where the scene file puts them.

Joint angles are not computed here: the loop records the measured q and the gripper
opening, and the writer turns them into one transform per joint (``rerun.urdf``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from telemap.errors import ConfigError
from telemap.robot.assets import panda_package_root, panda_urdf_path
from telemap.robot.scenario import SceneObject, Table, Workspace

__all__ = ["BodyProbe", "SceneSpec", "moving_bodies"]

#: Joints of the Panda driven by the recorded q, in order (the URDF's names).
ARM_JOINTS = tuple(f"panda_joint{k}" for k in range(1, 8))
#: The two finger joints; each moves by half the recorded gripper opening.
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")


def moving_bodies(objects: tuple[SceneObject, ...]) -> tuple[str, ...]:
    """Simulator bodies whose pose changes (names of :mod:`telemap.robot.workspace_mjcf`).

    A ball and the board (stand) it rests on move (the board follows the scripted motion,
    the ball rolls, is carried, falls); a valve's handle turns on its hinge. Cups, the
    container and the valves' stands never move.
    """
    names: list[str] = []
    for o in objects:
        if o.kind == "ball":
            names += (f"obj_{o.id}", f"stand_{o.id}")
        elif o.kind == "valve":
            names.append(f"obj_{o.id}")
    return tuple(names)


@dataclass(frozen=True)
class SceneSpec:
    """A workspace as the recording draws it (sent once to the writer process).

    Attributes:
        urdf_path: The robot's URDF (meshes referenced by ``package://`` URIs).
        package_root: Directory ``package://`` URIs are relative to (``ROS_PACKAGE_PATH``).
        base_position_m: Robot base position in the workspace frame [m].
        base_quat_wxyz: Robot base orientation (w, x, y, z).
        table: The table.
        objects: The scene's objects (kind, landmark position, radius, colour).
        bodies: Names of the simulator bodies sampled with every row (see
            :func:`moving_bodies`); empty when nothing is sampled.
    """

    urdf_path: Path
    package_root: Path
    base_position_m: tuple[float, float, float]
    base_quat_wxyz: tuple[float, float, float, float]
    table: Table
    objects: tuple[SceneObject, ...]
    bodies: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not Path(self.urdf_path).is_file():
            raise ConfigError(
                f"recording: no robot URDF at {self.urdf_path} (the robot would be missing "
                "from the recording); install example-robot-data or pass an existing file"
            )

    @classmethod
    def of(
        cls, ws: Workspace, *, sampled: bool = True, urdf_path: str | Path | None = None
    ) -> SceneSpec:
        """The spec of a workspace, with the Panda of ``example-robot-data`` by default.

        Args:
            ws: The workspace (its base pose, table and objects).
            sampled: Whether the moving bodies' poses will be sampled (a simulator runs).
            urdf_path: Another URDF than the Panda's (tests), or None.

        Raises:
            ConfigError: ``urdf_path`` does not exist.
            RobotError: The ``example-robot-data`` wheel is missing.
        """
        if urdf_path is None:
            urdf, root = panda_urdf_path(), panda_package_root()
        else:
            urdf = Path(urdf_path)
            root = urdf.parent
        x, y, z = (float(v) for v in ws.base.position_m)
        w, qx, qy, qz = (float(v) for v in ws.base.quat_wxyz)
        return cls(
            urdf_path=urdf,
            package_root=root,
            base_position_m=(x, y, z),
            base_quat_wxyz=(w, qx, qy, qz),
            table=ws.table,
            objects=ws.objects,
            bodies=moving_bodies(ws.objects) if sampled else (),
        )


class BodyProbe:
    """Copies the poses of named simulator bodies into given rows (the loop's side).

    Args:
        backend: A MuJoCo backend (``model`` and ``data`` attributes).
        names: Body names, e.g. :attr:`SceneSpec.bodies`.

    Raises:
        ConfigError: A body does not exist in the backend's model.
    """

    def __init__(self, backend: Any, names: tuple[str, ...]) -> None:
        model, data = backend.model, backend.data
        ids: list[int] = []
        for name in names:
            try:
                ids.append(int(model.body(name).id))
            except KeyError:
                raise ConfigError(f"recording: the simulator has no body {name!r}") from None
        self._ids = np.array(ids, dtype=np.intp)
        self._xpos = data.xpos  # views into MjData: stable for the backend's lifetime
        self._xquat = data.xquat
        self.n = len(ids)

    @staticmethod
    def of(backend: Any, spec: SceneSpec) -> BodyProbe | None:
        """A probe of ``spec.bodies`` if the backend is a simulator, else None."""
        if not spec.bodies or not (hasattr(backend, "model") and hasattr(backend, "data")):
            return None
        return BodyProbe(backend, spec.bodies)

    def fill(
        self, pos_out: npt.NDArray[np.float64], quat_wxyz_out: npt.NDArray[np.float64]
    ) -> None:
        """Write the bodies' positions (n, 3) [m] and orientations (n, 4) (w, x, y, z)."""
        np.take(self._xpos, self._ids, axis=0, out=pos_out)
        np.take(self._xquat, self._ids, axis=0, out=quat_wxyz_out)
