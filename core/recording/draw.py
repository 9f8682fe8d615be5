"""The writer process's drawing of a workspace: the robot from its URDF, the objects as shapes.

Runs in the writer process only (:mod:`telemap.core.recording.writer`), never in the loop.

**Two robots in one recording** (rerun-sdk 0.41): a URDF logged by ``rerun.urdf.UrdfTree``
names its coordinate frames after its links and logs its fixed joints at ``/tf_static``;
loaded twice as is, the second robot's frames and static transforms would replace the
first's. So each site loads it with

- ``entity_path_prefix=<site>``: meshes at ``/<site>/panda/visual_geometries/...`` (0.41
  takes the prefix as one path part: ``"local/world"`` would become one escaped part);
- ``frame_prefix="<site>/"``: frames ``<site>/panda_link0`` ... ``<site>/panda_hand``;
- ``static_transform_entity_path=/<site>/tf_static``: its fixed joints apart from the peer's.

The root frame ``<site>/panda_link0`` is attached to the workspace's frame
``tf#/<site>/world`` by the base pose (a static transform at ``/<site>/robot_base``), and
every sampled row gives one transform per moving joint at ``/<site>/tf/<joint>`` (the 7
arm joints from q, both fingers at half the gripper opening), computed with
``UrdfJoint.compute_transform_columns`` and sent with ``send_columns``.

Objects are drawn in their simulator body's frame at ``/<site>/world/scene/<id>`` (and the
board under a ball at ``.../<id>_board``), the way :mod:`telemap.robot.workspace_mjcf` builds
them, in the scene file's colours; the moving bodies get a transform per row.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from telemap.core.recording.scene import ARM_JOINTS, FINGER_JOINTS, SceneSpec
from telemap.robot.scenario import SceneObject

_GREY = (128, 128, 128, 255)
_DARK = (50, 50, 50, 255)
_TABLE = (191, 153, 115, 255)
_CUP_RIM_M = 0.015
_CONTAINER_HEIGHT_M = 0.07


def _rgba(obj: SceneObject, alpha: float | None = None) -> tuple[int, int, int, int]:
    r, g, b, a = obj.rgba
    return (round(255 * r), round(255 * g), round(255 * b), round(255 * (alpha or a)))


def _column(rr: Any, z0: float, z1: float, radius: float, color: Any) -> Any:
    """A vertical cylinder from z0 to z1 [m] in the body frame."""
    h = max(z1 - z0, 1e-4)
    return rr.Cylinders3D(
        lengths=[h], radii=[radius], centers=[[0.0, 0.0, z0 + 0.5 * h]], colors=[color],
        fill_mode="solid",
    )  # fmt: skip


def scene_entity(site: str, body: str) -> str:
    """Entity of a simulator body (``obj_<id>`` or ``stand_<id>``) in the recording."""
    kind, _, oid = body.partition("_")
    return f"{site}/world/scene/{oid}" + ("_board" if kind == "stand" else "")


class SceneDrawing:
    """Logs a workspace's static parts once, then a transform per joint and body per row.

    Args:
        rr: The ``rerun`` module.
        stream: The recording stream.
        site: ``local`` or ``remote``.
        spec: What to draw.

    Raises:
        Exception: Rerun cannot load the URDF (the writer reports it to the site).
    """

    def __init__(self, rr: Any, stream: Any, site: str, spec: SceneSpec) -> None:
        import rerun.urdf as rru

        self.rr, self.stream, self.site, self.spec = rr, stream, site, spec
        paths = [str(spec.package_root), *filter(None, [os.environ.get("ROS_PACKAGE_PATH")])]
        os.environ["ROS_PACKAGE_PATH"] = os.pathsep.join(paths)
        tree = rru.UrdfTree.from_file_path(
            spec.urdf_path,
            entity_path_prefix=site,
            frame_prefix=f"{site}/",
            static_transform_entity_path=f"/{site}/tf_static",
        )
        joints = {j.name: j for j in tree.joints()}
        missing = [n for n in (*ARM_JOINTS, *FINGER_JOINTS) if n not in joints]
        if missing:
            raise ValueError(f"the URDF {spec.urdf_path} has no joint {', '.join(missing)}")
        self.arm = [joints[n] for n in ARM_JOINTS]
        self.fingers = [joints[n] for n in FINGER_JOINTS]
        tree.log_urdf_to_recording(stream)
        root = tree.root_link().name
        w, x, y, z = spec.base_quat_wxyz
        stream.log(
            f"{site}/robot_base",
            rr.Transform3D(
                translation=spec.base_position_m, quaternion=rr.Quaternion(xyzw=[x, y, z, w]),
                parent_frame=f"tf#/{site}/world", child_frame=f"{site}/{root}",
            ),
            static=True,
        )  # fmt: skip
        self._log_static_scene()

    def _log_static_scene(self) -> None:
        rr, stream, site, spec = self.rr, self.stream, self.site, self.spec
        t = spec.table
        stream.log(
            f"{site}/world/scene/table",
            rr.Boxes3D(centers=[t.center_m], half_sizes=[0.5 * t.size_m], colors=[_TABLE],
                       fill_mode="solid"),
            static=True,
        )  # fmt: skip
        top = t.top_m
        sampled = set(spec.bodies)
        for o in spec.objects:
            p = o.position_m
            r = o.radius_m
            base_pose = [float(p[0]), float(p[1]), top]
            if o.kind == "cup":
                parts = {"": [_column(rr, 0.0, p[2] - top + _CUP_RIM_M, r + 0.005, _rgba(o))]}
                poses = {"": base_pose}
            elif o.kind == "container":
                bottom = p[2] - top - _CONTAINER_HEIGHT_M
                parts = {
                    "": [_column(rr, 0.0, bottom, r + 0.008, _GREY)],
                    "/wall": [_column(rr, bottom, p[2] - top, r, _rgba(o, alpha=0.6))],
                }
                poses = {"": base_pose}
            elif o.kind == "ball":
                parts = {
                    "": [rr.Ellipsoids3D(half_sizes=[[r, r, r]], colors=[_rgba(o)],
                                         fill_mode="solid")],
                    "_board": [_column(rr, 0.0, p[2] - r - top, 0.03, _GREY)] if o.landmark else [],
                }  # fmt: skip
                poses = {"": p.tolist(), "_board": base_pose}
            else:  # valve: a wheel and a handle bar that turn on a vertical hinge, on a stand
                parts = {
                    "": [
                        rr.Cylinders3D(lengths=[0.012], radii=[0.045], centers=[[0, 0, -0.02]],
                                       colors=[_rgba(o)], fill_mode="solid"),
                        rr.Boxes3D(half_sizes=[[r, 0.008, 0.012]], colors=[_DARK],
                                   fill_mode="solid"),
                    ],
                    "_stand": [_column(rr, 0.0, p[2] - top - 0.03, 0.02, _GREY)],
                }  # fmt: skip
                poses = {"": p.tolist(), "_stand": base_pose}
            moving = {"": f"obj_{o.id}", "_board": f"stand_{o.id}"}
            for suffix, archetypes in parts.items():
                path = f"{site}/world/scene/{o.id}{suffix}"
                for a in archetypes:
                    stream.log(path, a, static=True)
                if suffix in poses and moving.get(suffix) not in sampled:
                    stream.log(path, rr.Transform3D(translation=poses[suffix]), static=True)

    def columns(
        self,
        times: list[Any],
        joints: np.ndarray,
        body_pos: np.ndarray,
        body_quat_wxyz: np.ndarray,
    ) -> None:
        """One transform per moving joint and per sampled body for every row."""
        rr, stream, site = self.rr, self.stream, self.site
        for k, joint in enumerate(self.arm):
            stream.send_columns(
                f"{site}/tf/{joint.name}", indexes=times,
                columns=joint.compute_transform_columns(joints[:, k].tolist(), clamp=False),
                strict=True,
            )  # fmt: skip
        half = (0.5 * joints[:, 7]).tolist()
        for joint in self.fingers:
            stream.send_columns(
                f"{site}/tf/{joint.name}", indexes=times,
                columns=joint.compute_transform_columns(half, clamp=False), strict=True,
            )  # fmt: skip
        for b, body in enumerate(self.spec.bodies):
            q = body_quat_wxyz[:, b]
            stream.send_columns(
                scene_entity(site, body), indexes=times,
                columns=rr.Transform3D.columns(
                    translation=body_pos[:, b].copy(), quaternion=q[:, [1, 2, 3, 0]].copy()
                ),
                strict=True,
            )  # fmt: skip
