"""The scenarios of the paper's experiments as values: two workspaces and a task.

A scenario (:class:`Scenario`) has two workspaces (local, remote), each with its own frame
(z up, origin on the table top under the robot base by convention), a robot base pose, an
initial posture, a table, a box the targets are clamped into and the objects. Object
``position_m`` is the object's *landmark*: the point the mapping uses and the gripper goes
to (top centre of a cup where a ball rests, ball centre, rim centre of a container, handle
centre of a valve). Objects are placed differently in the two workspaces; the landmarks
must be in the same cyclic angular order on both sides for the locally linear mapping.

Kinds of task (:data:`KINDS`):

- ``pick-and-place``: ``task.ball`` lies on cup ``task.start``; carry it over the cups
  ``task.via`` in order and place it on cup ``task.goal``. Landmarks: the cups.
- ``moving-balls``: put every ball of ``task.balls`` into ``task.container``. The remote
  balls move (``remote.motion``: seeded smooth random motion). Landmarks: balls + container.
- ``valves``: turn every valve of ``task.valves`` in order by ``task.angle_deg``.
  Landmarks: the valves.
- ``free-space``: move the hand over cup ``task.goal`` and let go of the handle there (the
  delay-stability case of issue 13: the arms are left to the coupling alone). Landmarks:
  the cups.

They are read from TOML by :func:`telemap.robot.scene.load_scenario`, which validates them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from telemap.robot.errors import SceneError
from telemap.robot.types import Pose

__all__ = [
    "KINDS",
    "OBJECT_KINDS",
    "MotionSpec",
    "Scenario",
    "SceneObject",
    "Table",
    "TaskSpec",
    "Workspace",
]

FloatArray = NDArray[np.float64]

#: Kinds of task.
KINDS = ("pick-and-place", "moving-balls", "valves", "free-space")
#: Kinds of object.
OBJECT_KINDS = ("cup", "ball", "container", "valve")


def _ro(a: FloatArray) -> FloatArray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class SceneObject:
    """One object of a workspace.

    Attributes:
        id: Name, unique in the scenario; the same id names the corresponding object on
            the other side.
        kind: ``cup``, ``ball``, ``container`` or ``valve``.
        position_m: Landmark position [m] (workspace frame), see the module docstring.
        radius_m: Cup/container/ball radius, valve handle half-length [m].
        rgba: Colour (r, g, b, a) in [0, 1].
        landmark: Whether the mapping uses this object.
    """

    id: str
    kind: str
    position_m: FloatArray
    radius_m: float
    rgba: tuple[float, float, float, float]
    landmark: bool


@dataclass(frozen=True)
class Table:
    """A box table: ``center_m`` and full ``size_m`` [m]; its top is the scene's z = top_m."""

    center_m: FloatArray
    size_m: FloatArray

    @property
    def top_m(self) -> float:
        """Height of the table top [m]."""
        return float(self.center_m[2] + 0.5 * self.size_m[2])


@dataclass(frozen=True)
class MotionSpec:
    """Scripted random motion of objects (a person moving them), seeded by the simulation.

    Each moving object follows x(t) = x0 + Σ_k a_k sin(2π f_k t + φ_k) in the horizontal
    plane, with random directions, frequencies in [1/period_max, 1/period_min] and phases.

    Attributes:
        objects: Ids of the moving objects.
        amplitude_m: Largest excursion per axis from the initial position [m].
        period_min_s: Fastest period [s].
        period_max_s: Slowest period [s].
    """

    objects: tuple[str, ...]
    amplitude_m: float
    period_min_s: float
    period_max_s: float


@dataclass(frozen=True)
class Workspace:
    """One side (``local`` or ``remote``) of a scenario.

    Attributes:
        side: ``local`` or ``remote``.
        base: Robot base pose in the workspace frame.
        q0: Initial joint posture [rad] (7,).
        table: The table.
        objects: All objects.
        workspace_min_m: Lower corner of the target box [m].
        workspace_max_m: Upper corner of the target box [m].
        motion: Scripted motion of objects, or None (static).
    """

    side: str
    base: Pose
    q0: FloatArray
    table: Table
    objects: tuple[SceneObject, ...]
    workspace_min_m: FloatArray
    workspace_max_m: FloatArray
    motion: MotionSpec | None = None
    _index: dict[str, int] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._index.update({o.id: i for i, o in enumerate(self.objects)})

    @property
    def object_ids(self) -> tuple[str, ...]:
        """Ids of the landmark objects, in the scenario's order (the mapping's order)."""
        return tuple(o.id for o in self.objects if o.landmark)

    @property
    def positions_m(self) -> FloatArray:
        """Landmark positions (N,3) [m], rows in the order of :attr:`object_ids`."""
        return _ro(np.array([o.position_m for o in self.objects if o.landmark]))

    def object(self, object_id: str) -> SceneObject:
        """The object called ``object_id`` (SceneError listing the ids if unknown)."""
        i = self._index.get(object_id)
        if i is None:
            ids = ", ".join(o.id for o in self.objects)
            raise SceneError(f"{self.side} workspace has no object {object_id!r} (ids: {ids})")
        return self.objects[i]


@dataclass(frozen=True)
class TaskSpec:
    """What the operator must do (see the module docstring for each kind).

    Attributes:
        kind: ``pick-and-place``, ``moving-balls``, ``valves`` or ``free-space``.
        ball: pick-and-place: the ball's id.
        start: pick-and-place: the cup the ball lies on.
        via: pick-and-place: cups to pass over, in order.
        goal: pick-and-place: the cup to place the ball on; free-space: the cup the hand
            lets go over.
        balls: moving-balls: balls to collect, in order.
        container: moving-balls: the container's id.
        valves: valves: valves to turn, in order.
        angle_deg: valves: how far to turn each valve [deg].
    """

    kind: str
    ball: str = ""
    start: str = ""
    via: tuple[str, ...] = ()
    goal: str = ""
    balls: tuple[str, ...] = ()
    container: str = ""
    valves: tuple[str, ...] = ()
    angle_deg: float = 90.0

    @property
    def cups_in_order(self) -> tuple[str, ...]:
        """pick-and-place: the cups the gripper should visit: start, via..., goal."""
        return (self.start, *self.via, self.goal)


@dataclass(frozen=True)
class Scenario:
    """A scenario: both workspaces and the task.

    Attributes:
        name: Scenario name (file stem).
        kind: Task kind.
        description: One paragraph for humans.
        task: The task.
        local: The operator's workspace.
        remote: The remote robot's workspace.
        source: The file it was read from.
    """

    name: str
    kind: str
    description: str
    task: TaskSpec
    local: Workspace
    remote: Workspace
    source: Path

    def workspace(self, side: str) -> Workspace:
        """``local`` or ``remote``."""
        if side == "local":
            return self.local
        if side == "remote":
            return self.remote
        raise SceneError(f"side must be 'local' or 'remote', got {side!r}")
