"""The MJCF of a simulated workspace: the Panda (:mod:`telemap.robot.mjcf`), its table and
the scenario's objects, with an inactive weld per graspable object (how grasping works:
:mod:`telemap.robot.world`).

Cups and containers are rings of thin boxes on a column, balls are free spheres on a stand,
valves are a handle on a hinge with a stop at ``valve_stop_deg``. Every scene geom has its
own collision group (the arm's geoms do not collide).
"""

from __future__ import annotations

import math

import mujoco

from telemap.robot.mjcf import panda_spec
from telemap.robot.scenario import SceneObject, Workspace

__all__ = ["HAND_BODY", "build_scene_spec"]

#: The body of the hand, the first body of every grasp weld.
HAND_BODY = "panda_hand"
_SCENE_CONTYPE = 2
_CUP_RIM_M = 0.015
_CONTAINER_HEIGHT_M = 0.07
_BALL_MASS_KG = 0.05


def _ring(
    body: mujoco.MjsBody, radius: float, z0: float, height: float, rgba: list[float], n: int
) -> None:
    """n thin boxes forming a vertical wall of a cylinder (inner radius ``radius``)."""
    half_w = radius * math.tan(math.pi / n) + 0.004
    for k in range(n):
        a = 2 * math.pi * k / n
        g = body.add_geom()
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.size = [0.004, half_w, 0.5 * height]
        g.pos = [(radius + 0.004) * math.cos(a), (radius + 0.004) * math.sin(a), z0 + 0.5 * height]
        g.quat = [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]
        g.rgba = rgba
        g.contype = _SCENE_CONTYPE
        g.conaffinity = _SCENE_CONTYPE


def _column(
    body: mujoco.MjsBody, radius: float, z_bottom: float, z_top: float, rgba: list[float]
) -> None:
    if z_top - z_bottom < 1e-4:
        return
    g = body.add_geom()
    g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    g.size = [radius, 0.5 * (z_top - z_bottom), 0.0]
    g.pos = [0.0, 0.0, 0.5 * (z_top + z_bottom)]
    g.rgba = rgba
    g.contype = _SCENE_CONTYPE
    g.conaffinity = _SCENE_CONTYPE


def build_scene_spec(
    ws: Workspace, *, timestep_s: float = 0.001, valve_stop_deg: float = 90.0
) -> mujoco.MjSpec:
    """MjSpec of one workspace: the Panda at ``ws.base``, the table and the objects.

    Valves are quarter-turn valves: their hinge stops at -5° and at ``valve_stop_deg``.
    """
    spec = panda_spec(ws.base, timestep_s=timestep_s)
    world = spec.worldbody
    table = world.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_BOX
    table.size = (0.5 * ws.table.size_m).tolist()
    table.pos = ws.table.center_m.tolist()
    table.rgba = [0.75, 0.6, 0.45, 1.0]
    table.contype = _SCENE_CONTYPE
    table.conaffinity = _SCENE_CONTYPE
    top = ws.table.top_m
    for obj in ws.objects:
        rgba = list(obj.rgba)
        p = obj.position_m
        if obj.kind == "cup":
            b = world.add_body(name=f"obj_{obj.id}", pos=[p[0], p[1], top])
            _column(b, obj.radius_m + 0.005, 0.0, p[2] - top, rgba)
            _ring(b, obj.radius_m + 0.005, p[2] - top, _CUP_RIM_M, rgba, 10)
        elif obj.kind == "container":
            b = world.add_body(name=f"obj_{obj.id}", pos=[p[0], p[1], top])
            bottom = p[2] - top - _CONTAINER_HEIGHT_M
            _column(b, obj.radius_m + 0.008, 0.0, bottom, [0.6, 0.6, 0.6, 1.0])
            _ring(b, obj.radius_m, bottom, _CONTAINER_HEIGHT_M, rgba, 16)
        elif obj.kind == "ball":
            # a board/stand under the ball (mocap: it follows the ball's scripted motion)
            stand = world.add_body(name=f"stand_{obj.id}", pos=[p[0], p[1], top], mocap=True)
            if obj.landmark:
                _column(stand, 0.03, 0.0, p[2] - obj.radius_m - top, [0.5, 0.5, 0.5, 1.0])
            b = world.add_body(name=f"obj_{obj.id}", pos=p.tolist())
            b.add_freejoint(name=f"free_{obj.id}")
            g = b.add_geom()
            g.type = mujoco.mjtGeom.mjGEOM_SPHERE
            g.size = [obj.radius_m, 0.0, 0.0]
            g.mass = _BALL_MASS_KG
            g.rgba = rgba
            g.contype = _SCENE_CONTYPE
            g.conaffinity = _SCENE_CONTYPE
            g.condim = 6
            g.friction = [1.0, 0.01, 0.002]
            _add_weld(spec, obj)
        elif obj.kind == "valve":
            stand = world.add_body(name=f"stand_{obj.id}", pos=[p[0], p[1], top])
            _column(stand, 0.02, 0.0, p[2] - top - 0.03, [0.5, 0.5, 0.5, 1.0])
            b = world.add_body(name=f"obj_{obj.id}", pos=p.tolist())
            j = b.add_joint(
                name=f"hinge_{obj.id}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1]
            )
            j.damping = [0.3, 0.0, 0.0]
            j.frictionloss = 0.05
            j.armature = 0.001
            # a quarter-turn valve: mechanical stops at -5 deg and at the task's angle
            j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            j.range = [-math.radians(5.0), math.radians(valve_stop_deg)]
            wheel = b.add_geom()
            wheel.type = mujoco.mjtGeom.mjGEOM_CYLINDER
            wheel.size = [0.045, 0.006, 0.0]
            wheel.pos = [0.0, 0.0, -0.02]
            wheel.rgba = rgba
            wheel.mass = 0.2
            bar = b.add_geom()
            bar.type = mujoco.mjtGeom.mjGEOM_BOX
            bar.size = [obj.radius_m, 0.008, 0.012]
            bar.rgba = [0.2, 0.2, 0.2, 1.0]
            bar.mass = 0.05
            _add_weld(spec, obj)
    return spec


def _add_weld(spec: mujoco.MjSpec, obj: SceneObject) -> None:
    eq = spec.add_equality(name=f"grasp_{obj.id}")
    eq.type = mujoco.mjtEq.mjEQ_WELD
    eq.objtype = mujoco.mjtObj.mjOBJ_BODY
    eq.name1 = HAND_BODY
    eq.name2 = f"obj_{obj.id}"
    eq.active = False
    eq.solref = [0.01, 1.0]
