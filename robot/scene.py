"""Scene files: the TOML loader of the scenarios (:mod:`telemap.robot.scenario`).

A scene file has a header (``name``, ``kind``, ``description``), a ``[task]`` table and two
workspace tables ``[local]`` and ``[remote]`` (see ``robot/scenes/*.toml``); each workspace
table has the base pose, an optional initial posture ``q0``, the table, the target box and
the objects (what the values mean: :mod:`telemap.robot.scenario`). The shipped landmarks
are in the same cyclic angular order on both sides (the tests check every shipped scene
with ``mapping``).

Every error is a :class:`telemap.robot.errors.SceneError` naming the file, the key and the value.
"""

from __future__ import annotations

import math
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telemap.robot.errors import SceneError
from telemap.robot.model import Q_HOME, Q_MAX, Q_MIN
from telemap.robot.scenario import (
    KINDS,
    OBJECT_KINDS,
    MotionSpec,
    Scenario,
    SceneObject,
    Table,
    TaskSpec,
    Workspace,
    _ro,
)
from telemap.robot.types import Pose

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["SCENARIOS", "load_scenario"]

FloatArray = NDArray[np.float64]

#: Scenario names shipped in ``robot/scenes`` (``load_scenario(name)``).
SCENARIOS = (
    "pick-and-place", "moving-balls", "valves-c1", "valves-c2", "valves-c3", "free-space",
)  # fmt: skip
_ALIASES = {"valves": "valves-c1"}
_COLORS = {
    "red": (0.85, 0.1, 0.1, 1.0),
    "pink": (1.0, 0.45, 0.7, 1.0),
    "gray": (0.55, 0.55, 0.55, 1.0),
    "blue": (0.15, 0.35, 0.9, 1.0),
    "green": (0.1, 0.7, 0.25, 1.0),
    "yellow": (0.95, 0.85, 0.1, 1.0),
    "orange": (1.0, 0.55, 0.1, 1.0),
    "purple": (0.55, 0.2, 0.75, 1.0),
    "white": (0.95, 0.95, 0.95, 1.0),
    "brown": (0.55, 0.35, 0.2, 1.0),
}
_DEFAULT_RADIUS = {"cup": 0.035, "ball": 0.025, "container": 0.075, "valve": 0.05}


# -- loading -----------------------------------------------------------------------------
class _Reader:
    """Typed access to a parsed TOML document with errors naming file and key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, message: str) -> SceneError:
        return SceneError(f"{self.source}: {key}: {message}")

    def table(self, doc: dict[str, Any], key: str, path: str) -> dict[str, Any]:
        value = doc.get(key)
        if not isinstance(value, dict):
            raise self.fail(_join(path, key), f"expected a table, got {value!r}")
        return value

    def string(self, doc: dict[str, Any], key: str, path: str, default: str | None = None) -> str:
        value = doc.get(key, default)
        if not isinstance(value, str) or not value:
            raise self.fail(_join(path, key), f"expected a non-empty string, got {value!r}")
        return value

    def number(
        self,
        doc: dict[str, Any],
        key: str,
        path: str,
        default: float | None = None,
        lo: float = -math.inf,
        hi: float = math.inf,
    ) -> float:
        value = doc.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(_join(path, key), f"expected a number, got {value!r}")
        v = float(value)
        if not (math.isfinite(v) and lo <= v <= hi):
            raise self.fail(_join(path, key), f"{value!r} is outside [{lo}, {hi}]")
        return v

    def vector(
        self, doc: dict[str, Any], key: str, path: str, n: int, default: Any = None
    ) -> FloatArray:
        value = doc.get(key, default)
        ok = isinstance(value, list) and len(value) == n
        ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok or not all(math.isfinite(float(v)) for v in value):
            raise self.fail(_join(path, key), f"expected {n} finite numbers, got {value!r}")
        return _ro(np.array(value, dtype=float))

    def strings(self, doc: dict[str, Any], key: str, path: str) -> tuple[str, ...]:
        value = doc.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            raise self.fail(_join(path, key), f"expected a list of strings, got {value!r}")
        return tuple(value)

    def known_keys(self, doc: dict[str, Any], path: str, allowed: set[str]) -> None:
        extra = sorted(set(doc) - allowed)
        if extra:
            raise self.fail(
                _join(path, extra[0]), f"unknown key (allowed: {', '.join(sorted(allowed))})"
            )


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _scene_path(name_or_path: str | Path) -> Path:
    text = str(name_or_path)
    if text.endswith(".toml") or "/" in text or "\\" in text:
        path = Path(text)
        if not path.is_file():
            raise SceneError(f"scene file {text!r} does not exist")
        return path
    name = _ALIASES.get(text, text)
    if name not in SCENARIOS:
        raise SceneError(
            f"unknown scenario {text!r}: use one of {', '.join(SCENARIOS)} or a path to a .toml"
        )
    return Path(str(resources.files("telemap.robot") / "scenes" / f"{name}.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read and validate a scenario by name (see :data:`SCENARIOS`) or from a ``.toml`` path.

    Raises:
        SceneError: Unknown name, unreadable file, or an invalid key (the message names the
            file, the key and the value).
    """
    path = _scene_path(name_or_path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SceneError(f"{path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: not valid TOML: {exc}") from None
    r = _Reader(str(path))
    r.known_keys(doc, "", {"name", "kind", "description", "task", "local", "remote"})
    name = r.string(doc, "name", "", default=path.stem)
    kind = r.string(doc, "kind", "")
    if kind not in KINDS:
        raise r.fail("kind", f"{kind!r} is not one of {', '.join(KINDS)}")
    description = str(doc.get("description", ""))
    local = _workspace(r, r.table(doc, "local", ""), "local")
    remote = _workspace(r, r.table(doc, "remote", ""), "remote")
    lid = [o.id for o in local.objects]
    rid = [o.id for o in remote.objects]
    if sorted(lid) != sorted(rid):
        raise r.fail(
            "remote.objects",
            f"the two workspaces must hold the same object ids; local {lid}, remote {rid}",
        )
    if local.object_ids != remote.object_ids:
        raise r.fail(
            "remote.objects",
            f"landmarks must be listed in the same order on both sides: local "
            f"{list(local.object_ids)}, remote {list(remote.object_ids)}",
        )
    if len(local.object_ids) < 4:
        raise r.fail(
            "local.objects",
            f"the mapping needs at least 4 landmark objects, got {list(local.object_ids)}",
        )
    task = _task(r, r.table(doc, "task", ""), kind, local, remote)
    return Scenario(name, kind, description, task, local, remote, path)


def _workspace(r: _Reader, doc: dict[str, Any], side: str) -> Workspace:
    r.known_keys(doc, side, {"base", "q0", "table", "workspace", "objects", "motion"})
    base_doc = r.table(doc, "base", side)
    r.known_keys(base_doc, f"{side}.base", {"position_m", "yaw_deg"})
    base = Pose.from_xyz_yaw(
        r.vector(base_doc, "position_m", f"{side}.base", 3, default=[0.0, 0.0, 0.0]),
        math.radians(r.number(base_doc, "yaw_deg", f"{side}.base", default=0.0)),
    )
    q0 = r.vector(doc, "q0", side, 7, default=Q_HOME.tolist())
    bad = np.flatnonzero((q0 < Q_MIN) | (q0 > Q_MAX))
    if bad.size:
        j = int(bad[0])
        raise r.fail(
            f"{side}.q0", f"joint {j + 1} = {q0[j]} rad is outside [{Q_MIN[j]}, {Q_MAX[j]}]"
        )
    tdoc = r.table(doc, "table", side)
    r.known_keys(tdoc, f"{side}.table", {"center_m", "size_m"})
    size = r.vector(tdoc, "size_m", f"{side}.table", 3)
    if (size <= 0).any():
        raise r.fail(f"{side}.table.size_m", f"sizes must be > 0, got {size.tolist()}")
    table = Table(r.vector(tdoc, "center_m", f"{side}.table", 3), size)
    wdoc = r.table(doc, "workspace", side)
    r.known_keys(wdoc, f"{side}.workspace", {"min_m", "max_m"})
    lo = r.vector(wdoc, "min_m", f"{side}.workspace", 3)
    hi = r.vector(wdoc, "max_m", f"{side}.workspace", 3)
    if (lo >= hi).any():
        raise r.fail(f"{side}.workspace", f"min_m {lo.tolist()} must be below max_m {hi.tolist()}")
    objects_doc = doc.get("objects")
    if not isinstance(objects_doc, list) or not objects_doc:
        raise r.fail(
            f"{side}.objects", f"expected a non-empty array of tables, got {objects_doc!r}"
        )
    objects: list[SceneObject] = []
    for i, odoc in enumerate(objects_doc):
        path = f"{side}.objects[{i}]"
        if not isinstance(odoc, dict):
            raise r.fail(path, f"expected a table, got {odoc!r}")
        objects.append(_object(r, odoc, path, objects, table))
    ids = [o.id for o in objects]
    dup = sorted({x for x in ids if ids.count(x) > 1})
    if dup:
        raise r.fail(f"{side}.objects", f"duplicate ids {dup}")
    for o in objects:
        if not ((lo <= o.position_m) & (o.position_m <= hi)).all():
            raise r.fail(
                f"{side}.objects[{ids.index(o.id)}].position_m",
                f"{o.id!r} at {o.position_m.tolist()} is outside the workspace box "
                f"{lo.tolist()}..{hi.tolist()}",
            )
    motion = None
    if "motion" in doc:
        mdoc = r.table(doc, "motion", side)
        mpath = f"{side}.motion"
        r.known_keys(mdoc, mpath, {"objects", "amplitude_m", "period_min_s", "period_max_s"})
        moving = r.strings(mdoc, "objects", mpath)
        for m in moving:
            if m not in ids:
                raise r.fail(f"{mpath}.objects", f"unknown object {m!r} (ids: {', '.join(ids)})")
        pmin = r.number(mdoc, "period_min_s", mpath, default=4.0, lo=0.1, hi=1e4)
        pmax = r.number(mdoc, "period_max_s", mpath, default=10.0, lo=pmin, hi=1e4)
        amp = r.number(mdoc, "amplitude_m", mpath, default=0.03, lo=0.0, hi=0.5)
        motion = MotionSpec(moving, amp, pmin, pmax)
    return Workspace(side, base, q0, table, tuple(objects), lo, hi, motion)


def _object(
    r: _Reader, doc: dict[str, Any], path: str, previous: list[SceneObject], table: Table
) -> SceneObject:
    r.known_keys(doc, path, {"id", "kind", "position_m", "on", "radius_m", "color", "landmark"})
    oid = r.string(doc, "id", path)
    kind = r.string(doc, "kind", path)
    if kind not in OBJECT_KINDS:
        raise r.fail(f"{path}.kind", f"{kind!r} is not one of {', '.join(OBJECT_KINDS)}")
    radius = r.number(doc, "radius_m", path, default=_DEFAULT_RADIUS[kind], lo=0.005, hi=0.3)
    color = doc.get("color", "gray")
    if isinstance(color, str):
        if color not in _COLORS:
            raise r.fail(f"{path}.color", f"unknown colour {color!r} (use {', '.join(_COLORS)})")
        rgba = _COLORS[color]
    else:
        v = r.vector(doc, "color", path, 4)
        rgba = (float(v[0]), float(v[1]), float(v[2]), float(v[3]))
    on = doc.get("on")
    if on is not None:
        if kind != "ball":
            raise r.fail(f"{path}.on", "only a ball can lie on another object")
        below = next((o for o in previous if o.id == on), None)
        if below is None or below.kind != "cup":
            raise r.fail(f"{path}.on", f"{on!r} is not a cup listed before this ball")
        if "position_m" in doc:
            raise r.fail(f"{path}.position_m", "give either 'on' or 'position_m', not both")
        position = _ro(below.position_m + np.array([0.0, 0.0, radius]))
    else:
        position = r.vector(doc, "position_m", path, 3)
    landmark_default = on is None
    landmark = doc.get("landmark", landmark_default)
    if not isinstance(landmark, bool):
        raise r.fail(f"{path}.landmark", f"expected true or false, got {landmark!r}")
    if position[2] < table.top_m + (radius if kind == "ball" else 0.0) - 1e-9:
        raise r.fail(
            f"{path}.position_m",
            f"{oid!r} at z = {position[2]} m is below the table top ({table.top_m} m)",
        )
    return SceneObject(oid, kind, position, radius, rgba, landmark)


def _task(
    r: _Reader, doc: dict[str, Any], kind: str, local: Workspace, remote: Workspace
) -> TaskSpec:
    def need(object_id: str, key: str, kinds: tuple[str, ...]) -> None:
        for ws in (local, remote):
            ids = [o.id for o in ws.objects]
            if object_id not in ids:
                raise r.fail(f"task.{key}", f"{object_id!r} is not an object of {ws.side} ({ids})")
            if ws.object(object_id).kind not in kinds:
                raise r.fail(f"task.{key}", f"{object_id!r} must be a {' or '.join(kinds)}")

    if kind == "pick-and-place":
        r.known_keys(doc, "task", {"ball", "start", "via", "goal"})
        t = TaskSpec(
            kind,
            ball=r.string(doc, "ball", "task"),
            start=r.string(doc, "start", "task"),
            via=r.strings(doc, "via", "task"),
            goal=r.string(doc, "goal", "task"),
        )
        need(t.ball, "ball", ("ball",))
        for key, cup in [("start", t.start), ("goal", t.goal)] + [("via", c) for c in t.via]:
            need(cup, key, ("cup",))
        if t.start == t.goal:
            raise r.fail("task.goal", f"the goal cup must differ from the start cup {t.start!r}")
        return t
    if kind == "moving-balls":
        r.known_keys(doc, "task", {"balls", "container"})
        t = TaskSpec(
            kind,
            balls=r.strings(doc, "balls", "task"),
            container=r.string(doc, "container", "task"),
        )
        if not t.balls:
            raise r.fail("task.balls", "list at least one ball")
        for b in t.balls:
            need(b, "balls", ("ball",))
        need(t.container, "container", ("container",))
        return t
    if kind == "free-space":
        r.known_keys(doc, "task", {"goal"})
        t = TaskSpec(kind, goal=r.string(doc, "goal", "task"))
        need(t.goal, "goal", ("cup",))
        return t
    r.known_keys(doc, "task", {"valves", "angle_deg"})
    t = TaskSpec(
        kind,
        valves=r.strings(doc, "valves", "task"),
        angle_deg=r.number(doc, "angle_deg", "task", default=90.0, lo=5.0, hi=150.0),
    )
    if not t.valves:
        raise r.fail("task.valves", "list at least one valve")
    for v in t.valves:
        need(v, "valves", ("valve",))
    return t
