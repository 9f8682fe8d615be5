"""The remote site: the robot in the remote workspace, where the objects are (and move).

The remote arm tracks the local end effector mapped into the remote workspace
(paper eq. 3a)::

    x_d^r, ẋ_d^r = Φ(x^l, ẋ^l),    R_d^r = R^l,    ω_d^r = ω^l

with the chart that came with the local state (the local site owns the centre), so the
remote applies exactly the inverse of what the local applies. Its gripper follows the
local gripper. It perceives its objects (a camera-like source, ~30 Hz, possibly noisy and
moving), rebuilds the mapping from every newer valid set, publishes the set to the local
site, and monitors the task. Uncoupled (waiting, peer stale or clutched), it holds its
current pose with damping.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from telemap.core.safety import Phase, rotated, rotvec_between
from telemap.core.summary import MotionStats, measured_round_trip_s
from telemap.core.tick import SiteCore
from telemap.mapping import DirectMapping, MappingError
from telemap.protocol import EEState
from telemap.robot import CartesianState, CartesianTarget, ControlMode

HOLD_MASS_KG = 5.0
"""Effective end-effector mass used to size the holding damping [kg]."""
HOLD_INERTIA = 0.05
"""Effective end-effector rotational inertia used to size the holding damping [kg m²]."""
BRAKED_SPEED_MPS = 0.01
"""End-effector speed below which a braking arm is held where it is [m/s]."""
MONITOR_EVERY = 10
"""Task progress is evaluated every N-th tick (100 Hz at 1 kHz: ~40 µs a call saved)."""
BRAKE_KV = 200.0
"""Translational damping while braking to rest [N s/m] (τ = m / kv ≈ 25 ms at 5 kg)."""


def _quat_tuple(q: np.ndarray) -> tuple[float, float, float, float]:
    w, x, y, z = q.tolist()
    return (w, x, y, z)


class RemoteSite(SiteCore):
    """The remote site's tick hooks (see the module docstring).

    Args:
        perception: Object source with ``perceive() -> (ids, positions) | None``.
        monitor: Task monitor with ``update()`` and ``summary()``, or None.
        initial_objects_m: Object positions (N,3) [m] known at start (first perception).
        kwargs: Passed to :class:`telemap.core.tick.SiteCore`.
    """

    def __init__(
        self, *, perception: Any, monitor: Any, initial_objects_m: np.ndarray, **kwargs: Any
    ) -> None:
        super().__init__(**kwargs)
        self.perception = perception
        self.monitor = monitor
        self.objects_m = np.array(initial_objects_m, dtype=float)
        self.holder.set_objects(remote=self.objects_m)
        self._zero3 = np.zeros(3)
        self._ramp_velocity = np.zeros(3)
        self._ramp_quat = (1.0, 0.0, 0.0, 0.0)
        self._peer_clutched = False
        self._braking = False
        self.motion = MotionStats.for_options(self.opts)
        # One gains set per control mode, set once: TRACK keeps the controller's gains.
        g = self.ctl.gains_for(ControlMode.TRACK)
        hold = replace(
            g, kv=2.0 * math.sqrt(g.kp * HOLD_MASS_KG), kvr=2.0 * math.sqrt(g.kpr * HOLD_INERTIA)
        )
        self.ctl.set_gains(ControlMode.HOLD, hold)
        self.ctl.set_gains(ControlMode.BRAKE, replace(hold, kv=BRAKE_KV, d_null=5.0))

    def inputs(self, ee: CartesianState, now_ns: int) -> None:
        """Perceive the objects (rebuild the mapping on a new frame), follow the gripper."""
        self.motion.add(
            ee.position_m, ee.linear_velocity, ee.angular_velocity, self.ctl.last_wrench,
            self.engagement.coupled, self.time_s,
        )  # fmt: skip
        frame = self.perception.perceive()
        if frame is not None:
            _ids, positions = frame
            if self.holder.set_objects(remote=positions):
                if self.rec is not None and not np.array_equal(positions, self.objects_m):
                    self.rec.objects(self.time_s, positions, list(self.object_ids))
                self.objects_m = np.array(positions, dtype=float)
        peer = self.peer_state
        if peer is not None:
            if peer.clutched != self._peer_clutched:
                self._peer_clutched = peer.clutched
                m = self.holder.mapping
                if isinstance(m, DirectMapping) and peer.clutched:
                    m.clutch(ee.position_m)
                self.event("local clutched: holding" if peer.clutched else "local unclutched")
            if self.engagement.coupled and peer.gripper_closed != self.gripper_closed:
                self.gripper_closed = peer.gripper_closed
                self.robot.set_gripper(closed=self.gripper_closed)
        if self.monitor is not None and self.ticks % MONITOR_EVERY == 0:
            self.monitor.update()

    def _target(self, ee: CartesianState, peer: EEState) -> CartesianTarget:
        """x_d = Φ(x^l) with the chart the local sent, blended by the engagement ramp."""
        m = self.holder.mapping
        if m is None:
            return CartesianTarget.build(ee.position_m)
        n1 = peer.chart.n1
        centre = n1 if n1 >= 0 else None
        y_d, v_d = m.forward(peer.position_m, peer.linear_velocity_m_s, center=centre)
        self.mapped_position[:] = y_d
        eng = self.engagement
        v = v_d if v_d is not None else self._zero3
        if eng.phase is not Phase.ENGAGING:
            blended = eng.target(y_d, self.target_position)
            return CartesianTarget.build(
                blended, v, peer.orientation_wxyz, peer.angular_velocity_rad_s
            )
        # Engaging: position and orientation blend from the pose held at the ramp's start
        # (min-jerk, see core.safety), and the ramp's own velocity is fed forward.
        s, ds = eng.blend, eng.blend_rate
        if s == 0.0:
            self._ramp_quat = _quat_tuple(ee.quat_wxyz)
        r = rotvec_between(self._ramp_quat, peer.orientation_wxyz)
        blended = eng.target(
            y_d, self.target_position,
            distance_m=self._local_distance(m, eng.ramp_from, peer, centre),
            angle_rad=math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]),
        )  # fmt: skip
        vel = self._ramp_velocity
        np.subtract(y_d, eng.ramp_from, out=vel)
        vel *= ds
        vel += s * v
        w = np.asarray(peer.angular_velocity_rad_s) * s + np.asarray(r) * ds
        return CartesianTarget.build(blended, vel, rotated(r, s, self._ramp_quat), w)

    @staticmethod
    def _local_distance(m: Any, start: np.ndarray, peer: EEState, centre: int | None) -> float:
        """|Φ⁻¹(x₀) − x^l| [m]: what is left to cover, in the local workspace (both sites'
        ramps are sized by the larger of the two workspaces' distances)."""
        try:
            x_l, _ = m.backward(start, None, center=centre)
        except MappingError:
            return 0.0
        d = np.asarray(x_l) - np.asarray(peer.position_m)
        return float(np.sqrt(d @ d))

    def on_engage(self, ee: CartesianState, peer: EEState) -> None:
        """Direct mapping: re-anchor the offset at the current pair, so nothing jumps."""
        m = self.holder.mapping
        if isinstance(m, DirectMapping):
            m.engage(np.asarray(peer.position_m), ee.position_m)

    def coupling_allowed(self) -> bool:
        return not self._peer_clutched

    def settled(self) -> bool:
        """A ramp starts from rest: not while braking (BRAKE's kv would step out)."""
        return not self._braking

    def uncoupled(self, ee: CartesianState) -> tuple[CartesianTarget | None, ControlMode]:
        """Brake to rest with damping, then hold the pose where the arm stopped.

        Braking is pure damping (the target is the current pose, at zero velocity) with
        :data:`BRAKE_KV` (the controller's BRAKE gains); below :data:`BRAKED_SPEED_MPS` the
        controller's HOLD mode takes the pose, with kv = 2√(kp m) (its HOLD gains). The
        paper's kv = 10 N s/m would leave the arm under-damped (ζ ≈ 0.1 at the Panda's ~5 kg
        effective mass): a spring to the pose where the link dropped would overshoot it by
        centimetres and swing back.
        """
        if self._braking and self.ctl.last_ee_speed_mps > BRAKED_SPEED_MPS:
            brake = CartesianTarget.build(ee.position_m, None, ee.quat_wxyz)
            return brake, ControlMode.BRAKE
        self._braking = False
        return None, ControlMode.HOLD

    def target(self, ee: CartesianState, peer: EEState) -> CartesianTarget:
        self._braking = True  # if the coupling stops, brake first
        t = self._target(ee, peer)
        d = self.passivity_drift()
        if d is None or not (d[0] or d[1] or d[2]):
            return t
        # --passivity tdpa: the remote passivity controller's drift (core.passivity.DriftPC)
        # moves the target back along the arm's motion; the mapped target is still what
        # the tracking error is measured against.
        x, y, z = t.position_m.tolist()
        return CartesianTarget(
            np.array((x - d[0], y - d[1], z - d[2])),
            t.linear_velocity,
            t.rotation,
            t.angular_velocity,
        )

    def chart_n1(self) -> float:
        peer = self.peer_state
        return float(peer.chart.n1) if self.engagement.coupled and peer is not None else -1.0

    def own_objects(self) -> np.ndarray:
        return self.objects_m

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        out["motion"] = self.motion.summary(measured_round_trip_s(out))
        if self.monitor is not None:
            st = self.monitor.status
            out["task"] = {
                "completed": st.completed,
                "progress": st.progress,
                "duration_s": st.completed_at_s,
                "visited": list(st.visited),
            }
        return out
