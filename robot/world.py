"""A simulated workspace: the Panda, its table and the scenario's objects in MuJoCo.

:class:`SimulatedWorkspace` implements :class:`telemap.robot.backend.RobotBackend` and adds what a
real site gets from its cameras and the world: a perception source for the landmark
positions and, on the remote side, objects that move.

The MJCF (table, objects, welds) is built by :mod:`telemap.robot.workspace_mjcf`.

**Grasping uses weld constraints.** The arm's geoms do not collide, so the fingers cannot
hold anything by friction. Instead, each graspable object (balls, valve handles) has an
inactive weld equality between ``panda_hand`` and the object. When the gripper is
commanded closed and, within :data:`GRASP_WINDOW_S` of that command, the TCP comes within
:data:`GRASP_RADIUS_M` of the object's grasp point, the weld is activated at the current
relative pose (no jump). Opening the gripper deactivates it; a released ball then falls
under gravity. A welded valve handle can only rotate about its hinge, so turning the hand
turns the valve.

**Perception** (:meth:`SimulatedWorkspace.perceive`): at ``perception_rate_hz`` (a camera,
30 Hz by default) the landmark positions are reported with optional Gaussian noise. An
object that is held or has been released by the gripper keeps the last position at which
it was seen free, so the mapping's landmarks do not ride along with the gripper.

**Moving objects** (``Workspace.motion``): each listed ball follows the seeded smooth random
path of :class:`telemap.robot.scenario.MotionSpec` (kinematically, as if a person moved its board)
until it is grasped.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from telemap.robot.errors import RobotError
from telemap.robot.rotations import quat_from_matrix
from telemap.robot.scenario import Workspace
from telemap.robot.sim import MujocoBackend
from telemap.robot.workspace_mjcf import HAND_BODY, build_scene_spec

__all__ = ["GRASP_RADIUS_M", "GRASP_WINDOW_S", "SimulatedWorkspace"]

FloatArray = NDArray[np.float64]

#: The TCP must be this close to an object's grasp point for a grasp [m].
GRASP_RADIUS_M = 0.03
#: A grasp can only start this long after the close command (the fingers are closing) [s].
GRASP_WINDOW_S = 0.5
_QUAT_ID = np.array([1.0, 0.0, 0.0, 0.0])


class SimulatedWorkspace(MujocoBackend):
    """One workspace of a scenario simulated in MuJoCo (a :class:`RobotBackend`).

    Args:
        ws: The workspace (from :func:`telemap.robot.scene.load_scenario`).
        dt_s: Control period [s].
        seed: Seed of the perception noise and of the objects' scripted motion.
        perception_rate_hz: Frame rate of :meth:`perceive` [Hz].
        perception_noise_m: Standard deviation of the position noise per axis [m].
        timestep_s: Physics step [s].
        valve_stop_deg: Where the valves' hinges stop [deg] (the task's turn angle).
    """

    def __init__(
        self,
        ws: Workspace,
        *,
        dt_s: float = 0.001,
        seed: int = 0,
        perception_rate_hz: float = 30.0,
        perception_noise_m: float = 0.0,
        timestep_s: float = 0.001,
        valve_stop_deg: float = 90.0,
    ) -> None:
        if not (math.isfinite(perception_rate_hz) and perception_rate_hz > 0):
            raise RobotError(f"perception_rate_hz must be > 0, got {perception_rate_hz!r}")
        if not (math.isfinite(perception_noise_m) and perception_noise_m >= 0):
            raise RobotError(f"perception_noise_m must be >= 0, got {perception_noise_m!r}")
        self.ws = ws
        self.seed = int(seed)
        model = build_scene_spec(ws, timestep_s=timestep_s, valve_stop_deg=valve_stop_deg).compile()
        self._objects = {o.id: o for o in ws.objects}
        self._body = {o.id: model.body(f"obj_{o.id}").id for o in ws.objects}
        self._weld = {
            o.id: model.equality(f"grasp_{o.id}").id
            for o in ws.objects
            if o.kind in ("ball", "valve")
        }
        self._hand = model.body(HAND_BODY).id
        self._free_qadr = {
            o.id: int(model.jnt_qposadr[model.joint(f"free_{o.id}").id])
            for o in ws.objects
            if o.kind == "ball"
        }
        self._free_dadr = {
            o.id: int(model.jnt_dofadr[model.joint(f"free_{o.id}").id])
            for o in ws.objects
            if o.kind == "ball"
        }
        self._hinge_qadr = {
            o.id: int(model.jnt_qposadr[model.joint(f"hinge_{o.id}").id])
            for o in ws.objects
            if o.kind == "valve"
        }
        self._mocap = {
            o.id: int(model.body_mocapid[model.body(f"stand_{o.id}").id])
            for o in ws.objects
            if o.kind == "ball"
        }
        self._landmarks = ws.object_ids
        self._holding: str | None = None
        self._released: set[str] = set()
        self._last_free = {o.id: o.position_m.copy() for o in ws.objects}
        self._close_time_s = -math.inf
        self._rng = np.random.default_rng(self.seed)
        self._noise_rng = np.random.default_rng([self.seed, 1])
        self.perception_period_s = 1.0 / float(perception_rate_hz)
        self.perception_noise_m = float(perception_noise_m)
        self._next_frame_s = 0.0
        self._motion = self._plan_motion()
        self._mv_key: tuple[str | None, int] = ("", -1)  # forces _motion_indices()
        self._mv_py: list[tuple[list[float], list[list[float]], list[float], list[float]]] = []
        super().__init__(model, dt_s=dt_s, q0=ws.q0)
        self._tcp_site = self._site

    # -- scripted motion -----------------------------------------------------------------
    def _plan_motion(self) -> list[str]:
        """Draw the motion of each moving object: 2 sinusoids along random horizontal axes."""
        m = self.ws.motion
        ids = [] if m is None else list(m.objects)
        k = len(ids)
        self._mv_x0 = np.array([self._objects[i].position_m for i in ids]).reshape(k, 3)
        ang = self._rng.uniform(0, 2 * math.pi, (k, 2))
        amp = 0.0 if m is None else 0.5 * m.amplitude_m
        # (k, 2, 3): per object, per sinusoid, the displacement vector of amplitude amp
        self._mv_vec = amp * np.stack([np.cos(ang), np.sin(ang), np.zeros((k, 2))], axis=2)
        lo, hi = (1.0, 1.0) if m is None else (m.period_min_s, m.period_max_s)
        self._mv_omega = 2 * math.pi / self._rng.uniform(lo, hi, (k, 2))
        self._mv_phase = self._rng.uniform(0, 2 * math.pi, (k, 2))
        self._mv_index = {oid: n for n, oid in enumerate(ids)}
        return ids

    def scripted_position_m(self, object_id: str, time_s: float) -> FloatArray:
        """Where the scripted motion puts ``object_id`` at ``time_s`` [m] (static: its start)."""
        n = self._mv_index.get(object_id)
        if n is None:
            return self._objects[object_id].position_m.copy()
        s = np.sin(self._mv_omega[n] * time_s + self._mv_phase[n])
        return np.asarray(self._mv_x0[n] + s @ self._mv_vec[n])

    def _motion_indices(self) -> None:
        """Index arrays of the objects still moving (rebuilt when one is grasped)."""
        active = [
            n
            for n, oid in enumerate(self._motion)
            if oid != self._holding and oid not in self._released
        ]
        ids = [self._motion[n] for n in active]
        self._mv_active = np.array(active, dtype=int)
        self._mv_qpos = np.array([self._free_qadr[i] + k for i in ids for k in range(3)], dtype=int)
        self._mv_qquat = np.array(
            [self._free_qadr[i] + 3 + k for i in ids for k in range(4)], dtype=int
        )
        self._mv_qvel = np.array([self._free_dadr[i] + k for i in ids for k in range(6)], dtype=int)
        self._mv_mocap = np.array([self._mocap[i] for i in ids], dtype=int)
        self._mv_quat = np.tile(_QUAT_ID, len(ids))
        self._mv_key = (self._holding, len(self._released))

    def _apply_motion(self) -> None:
        """Put the still-moving objects where their script says (scalar math: cheap)."""
        if self._mv_key != (self._holding, len(self._released)):
            self._motion_indices()
            a = self._mv_active
            self._mv_py = [
                (self._mv_x0[n].tolist(), self._mv_vec[n].tolist(),
                 self._mv_omega[n].tolist(), self._mv_phase[n].tolist())
                for n in a
            ]  # fmt: skip
        if not self._mv_py:
            return
        t = float(self.data.time)
        pos: list[float] = []
        vel: list[float] = []
        xy: list[list[float]] = []
        sin, cos = math.sin, math.cos
        for x0, ((ax, ay, az), (bx, by, bz)), (w1, w2), (f1, f2) in self._mv_py:
            s1, s2 = sin(w1 * t + f1), sin(w2 * t + f2)
            c1, c2 = w1 * cos(w1 * t + f1), w2 * cos(w2 * t + f2)
            px, py = x0[0] + s1 * ax + s2 * bx, x0[1] + s1 * ay + s2 * by
            pos += (px, py, x0[2] + s1 * az + s2 * bz)
            vel += (c1 * ax + c2 * bx, c1 * ay + c2 * by, c1 * az + c2 * bz, 0.0, 0.0, 0.0)
            xy.append([px, py])
        d = self.data
        d.qpos[self._mv_qpos] = pos
        d.qpos[self._mv_qquat] = self._mv_quat
        d.qvel[self._mv_qvel] = vel
        d.mocap_pos[self._mv_mocap, :2] = xy

    # -- grasping ------------------------------------------------------------------------
    def set_gripper(self, closed: bool) -> None:
        """Close or open the gripper; closing may grasp (weld), opening releases."""
        if closed and not self.gripper_closed:
            self._close_time_s = float(self.data.time)
        super().set_gripper(closed)
        if not closed and getattr(self, "_holding", None) is not None:
            self._release()

    @property
    def holding(self) -> str | None:
        """Id of the object welded to the hand, or None."""
        return self._holding

    def grasp_point_m(self, object_id: str) -> FloatArray:
        """Current grasp point of an object (ball centre, valve handle centre) [m]."""
        return self.data.xpos[self._body[object_id]].copy()

    def object_position_m(self, object_id: str) -> FloatArray:
        """Ground-truth landmark position of an object now [m] (cups: top centre)."""
        obj = self._objects.get(object_id)
        if obj is None:
            raise RobotError(f"no object {object_id!r} (ids: {', '.join(self._objects)})")
        if obj.kind in ("ball", "valve"):
            return self.grasp_point_m(object_id)
        return obj.position_m.copy()

    def valve_angle_rad(self, object_id: str) -> float:
        """Rotation of a valve from its start [rad] (counter-clockwise seen from above > 0)."""
        adr = self._hinge_qadr.get(object_id)
        if adr is None:
            raise RobotError(
                f"{object_id!r} is not a valve (valves: {', '.join(self._hinge_qadr)})"
            )
        return float(self.data.qpos[adr])

    def _try_grasp(self) -> None:
        tcp = self.data.site_xpos[self._tcp_site]
        best, best_d = None, GRASP_RADIUS_M
        for oid in self._weld:
            d = float(np.linalg.norm(self.data.xpos[self._body[oid]] - tcp))
            if d < best_d:
                best, best_d = oid, d
        if best is None:
            return
        eq = self._weld[best]
        p1, R1 = self.data.xpos[self._hand], self.data.xmat[self._hand].reshape(3, 3)
        b2 = self._body[best]
        p2, R2 = self.data.xpos[b2], self.data.xmat[b2].reshape(3, 3)
        # eq_data of a weld: anchor (3, in body2), relpose = pose of body2 in body1 (3 + 4),
        # torque scale (1).
        data = self.model.eq_data[eq]
        data[0:3] = 0.0
        data[3:6] = R1.T @ (p2 - p1)
        data[6:10] = quat_from_matrix(R1.T @ R2)
        data[10] = 1.0
        self.data.eq_active[eq] = 1
        self._holding = best
        self._last_free[best] = p2.copy()

    def _release(self) -> None:
        oid = self._holding
        if oid is None:
            return
        self.data.eq_active[self._weld[oid]] = 0
        self._holding = None
        self._released.add(oid)

    # -- hooks ---------------------------------------------------------------------------
    def _before_physics_step(self) -> None:
        super()._before_physics_step()
        if self._motion:
            self._apply_motion()

    def _after_control_step(self) -> None:
        if (
            self._holding is None
            and self.gripper_closed
            and float(self.data.time) - self._close_time_s <= GRASP_WINDOW_S
        ):
            self._try_grasp()

    # -- perception ----------------------------------------------------------------------
    def perceive(self) -> tuple[tuple[str, ...], FloatArray] | None:
        """Landmark ids and positions (N,3) [m] if a new camera frame is due, else None."""
        t = float(self.data.time)
        if t + 1e-12 < self._next_frame_s:
            return None
        self._next_frame_s = max(self._next_frame_s + self.perception_period_s, t)
        return self._landmarks, self.landmark_positions_m(noisy=True)

    def landmark_positions_m(self, *, noisy: bool = False) -> FloatArray:
        """Landmark positions now (N,3) [m]; held/released objects at their last free spot."""
        out = np.empty((len(self._landmarks), 3))
        for i, oid in enumerate(self._landmarks):
            obj = self._objects[oid]
            if obj.kind == "ball" and oid != self._holding and oid not in self._released:
                self._last_free[oid] = self.grasp_point_m(oid)
            out[i] = self._last_free[oid] if obj.kind == "ball" else self.object_position_m(oid)
        if noisy and self.perception_noise_m > 0:
            out += self._noise_rng.normal(0.0, self.perception_noise_m, out.shape)
        return out
