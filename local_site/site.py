"""The local site: the operator's robot.

The operator moves the local arm (by hand on a real robot; here the virtual operator's
hand force, or a person in MuJoCo's viewer). The local arm tracks the remote end effector
mapped back into the local workspace (paper eq. 3b)::

    x_d^l, ẋ_d^l = Φ⁻¹(x^r, ẋ^r),    R_d^l = R^r,    ω_d^l = ω^r

so the operator feels the remote robot through the coupling force f = kp (x_d − x) + ….

The local site **owns the chart centre** of the locally linear mapping: it chooses n1
from its own end-effector position (with the mapping's hysteresis) and sends the chart in
every state message; the remote maps that state with the same chart, so Φ and Φ⁻¹ used by
the two sites are exact inverses of one chart.

Uncoupled (waiting for the peer, or the peer went stale, or clutched), the local arm is
gravity-compensated and damped, and the coupling force fades out, so the operator never
feels a stale remote. Engaging (again), the coupling spring fades in with the ramp
(:attr:`telemap.core.safety.Engagement.force_scale`) while the remote comes to the
operator's pose: re-engaging does not yank the operator toward where the remote was.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from telemap.core.safety import Phase, rotated, rotvec_between
from telemap.core.summary import MotionStats, measured_round_trip_s
from telemap.core.tick import SiteCore
from telemap.mapping import DirectMapping, LocallyLinearMapping, MappingError
from telemap.protocol import NO_CHART, Chart, Command, CommandKind, EEState
from telemap.robot import CartesianState, CartesianTarget, ControlMode


def _quat_tuple(q: np.ndarray) -> tuple[float, float, float, float]:
    w, x, y, z = q.tolist()
    return (w, x, y, z)


class LocalSite(SiteCore):
    """The local site's tick hooks (see the module docstring).

    Args:
        operator_factory: Builds the virtual operator given the time [s] it starts at
            (the first engagement), or None when a person or nobody moves the arm.
        object_positions_m: The local objects (N,3) [m], static, in the local world frame.
        kwargs: Passed to :class:`telemap.core.tick.SiteCore`.
    """

    def __init__(
        self, *, operator_factory: Any, object_positions_m: np.ndarray, **kwargs: Any
    ) -> None:
        super().__init__(**kwargs)
        self.operator_factory = operator_factory
        self.operator: Any = None
        self._remote_seen: Any = None
        self.objects_m = np.array(object_positions_m, dtype=float)
        self.objects_m.flags.writeable = False
        self.holder.set_objects(local=self.objects_m)
        self.clutched = False
        self.clutches = 0
        self.motion = MotionStats.for_options(self.opts)
        self.chart = NO_CHART
        self._chart_report: Any = None  # the mapping's chart that self.chart copies
        self.action: Any = None
        self.operator_done_at_s: float | None = None  # when its plan ended (hands off)
        self._fade_target = np.zeros(3)
        self._zero3 = np.zeros(3)
        self._ramp_from_peer = np.zeros(3)
        self._ramp_from_remote = np.zeros(3)
        self._ramp_quat = (1.0, 0.0, 0.0, 0.0)

    def inputs(self, ee: CartesianState, now_ns: int) -> None:
        """Apply the operator's hand wrench and gripper; handle clutching.

        The virtual operator starts at the first engagement (a person would wait for the
        coupling too); with the direct mapping it is told where the remote objects are and,
        every tick, the remote end effector as received (the delayed view it settles on).
        """
        self.motion.add(
            ee.position_m, ee.linear_velocity, ee.angular_velocity, self.ctl.last_wrench,
            self.engagement.coupled, self.time_s,
        )  # fmt: skip
        if self.operator is None:
            if self.operator_factory is None or self.engagement.phase is not Phase.ENGAGED:
                return
            self.operator = self.operator_factory(self.time_s + 0.2)
            self.event("operator starts")
        m = self.holder.mapping
        remote = self.holder.remote_objects
        if isinstance(m, DirectMapping):
            if remote is not None and remote is not self._remote_seen:
                self._remote_seen = remote
                self.operator.observe_remote(self.object_ids, remote, m.offset)
            peer = self.peer_state
            if peer is not None:  # the delayed view it settles on
                self.operator.observe_remote_ee(peer.position_m, peer.linear_velocity_m_s)
        self.action = action = self.operator.step(self.time_s, ee)
        if action.done and self.operator_done_at_s is None:
            self.operator_done_at_s = self.time_s
            self.event("operator done")
        self.robot.apply_external_wrench(action.wrench)
        if action.gripper_closed != self.gripper_closed:
            self.gripper_closed = action.gripper_closed
            self.robot.set_gripper(closed=self.gripper_closed)
        if action.clutch_request != self.clutched:
            self.set_clutch(action.clutch_request, ee)

    def set_clutch(self, clutched: bool, ee: CartesianState) -> None:
        """Clutch (disengage to relocate the hand) or re-engage (direct mapping re-anchors)."""
        self.clutched = clutched
        self.clutches += int(clutched)
        m = self.holder.mapping
        if isinstance(m, DirectMapping) and clutched and self.peer_state is not None:
            m.clutch(np.asarray(self.peer_state.position_m))
        self.event("clutched" if clutched else "unclutched: re-engaging")

    def on_engage(self, ee: CartesianState, peer: EEState) -> None:
        """Direct mapping: re-anchor the offset at the current pair, so nothing jumps."""
        m = self.holder.mapping
        if isinstance(m, DirectMapping):
            m.engage(ee.position_m, np.asarray(peer.position_m))
            if self.operator is not None and self.holder.remote_objects is not None:
                self.operator.observe_remote(self.object_ids, self.holder.remote_objects, m.offset)

    def coupling_allowed(self) -> bool:
        return not self.clutched

    def on_command(self, cmd: Command) -> None:
        if cmd.kind is CommandKind.CLUTCH and self.ee is not None:
            self.set_clutch(True, self.ee)
        elif cmd.kind is CommandKind.UNCLUTCH and self.ee is not None:
            self.set_clutch(False, self.ee)

    def target(self, ee: CartesianState, peer: EEState) -> CartesianTarget:
        """x_d = Φ⁻¹(x^r) with the local-owned centre, blended by the engagement ramp."""
        m = self.holder.mapping
        if m is None:  # cannot happen while coupled: engagement requires a ready mapping
            return CartesianTarget.build(ee.position_m)
        centre: int | None = None
        if isinstance(m, LocallyLinearMapping):
            centre = m.select_center(ee.position_m)
        x_d, v_d = m.backward(peer.position_m, peer.linear_velocity_m_s, center=centre)
        if isinstance(m, LocallyLinearMapping):
            c = m.chart
            # the mapping keeps one report per chart and sector: a new wire chart only
            # when the report changed (a centre, a sector or a rebuild)
            if c is not None and c is not self._chart_report:
                self._chart_report = c
                self.chart = Chart(c.n1, c.n2, c.c, c.d)
        self.mapped_position[:] = x_d
        eng = self.engagement
        v = v_d if v_d is not None else self._zero3
        if eng.phase is not Phase.ENGAGING:
            self._fade_target[:] = x_d
            self.uncoupled_force[:] = 0.0
            return CartesianTarget.build(x_d, v, peer.orientation_wxyz, peer.angular_velocity_rad_s)
        return self._ramp_target(m, centre, ee, peer, x_d, v)

    def _ramp_target(
        self, m: Any, centre: int | None, ee: CartesianState, peer: EEState,
        x_d: np.ndarray, v_d: np.ndarray,
    ) -> CartesianTarget:  # fmt: skip
        """While engaging: the operator feels only the remote's deviation from its ramp.

        The remote's ramp (see :mod:`telemap.remote_site.site`) goes from where it held,
        x₀ (seen here as Φ⁻¹(x^r) when this ramp starts), toward the operator:
        x₀ + s (x^l − x₀), and turns from its held orientation toward the operator's. What
        pulls the operator is the mapped remote's deviation from that expected pose,
        e = Φ⁻¹(x^r) − (x₀ + s (x^l − x₀)) (and its rate, and the same for the
        orientation), not the distance still to cover; the whole coupling wrench (spring,
        damping, orientation) is faded in by g = s², and the uncoupled arm's damping faded
        out by 1 − g (the law is linear in the target: target = x^l + g e, ẋ_t = g (ė + ẋ^l),
        R_t = exp(g e_R) R^l, ω_t = g (ė_ω + ω^l)). At s = 1 this is the coupling of
        eq. 3b, continuously.
        """
        eng = self.engagement
        s, ds, g = eng.blend, eng.blend_rate, eng.force_scale
        q_l = _quat_tuple(ee.quat_wxyz)
        if s == 0.0:
            self._ramp_from_peer[:] = x_d
            self._ramp_from_remote[:] = peer.position_m
            self._ramp_quat = peer.orientation_wxyz
        r_from = rotvec_between(self._ramp_quat, q_l)
        angle = math.sqrt(r_from[0] ** 2 + r_from[1] ** 2 + r_from[2] ** 2)
        x_l, v_l = ee.position_m, ee.linear_velocity
        x0 = self._ramp_from_peer
        gap = x_l - x0
        distance = max(float(np.sqrt(gap @ gap)), self._remote_distance(m, centre, ee))
        eng.target(x_d, self.target_position, distance_m=distance, angle_rad=angle)  # sizes it
        err = x_d - x0 - s * gap
        derr = v_d - ds * gap - s * v_l
        pos = x_l + g * err
        vel = g * (derr + v_l)
        q_exp = rotated(r_from, s, self._ramp_quat)
        e_rot = rotvec_between(q_exp, peer.orientation_wxyz)
        w_l = ee.angular_velocity
        w_exp = ds * np.asarray(r_from) + s * w_l
        w = g * (np.asarray(peer.angular_velocity_rad_s) - w_exp + w_l)
        self.uncoupled_force[:] = (g - 1.0) * self.ctl.gains.kv * v_l
        self._fade_target[:] = pos
        return CartesianTarget.build(pos, vel, rotated(e_rot, g, q_l), w)

    def _remote_distance(self, m: Any, centre: int | None, ee: CartesianState) -> float:
        """|Φ(x^l) − x₀^r| [m]: what the remote has left to cover, in its workspace (both
        sites' ramps are sized by the larger of the two workspaces' distances)."""
        try:
            y, _ = m.forward(ee.position_m, None, center=centre)
        except MappingError:
            return 0.0
        d = np.asarray(y) - self._ramp_from_remote
        return float(np.sqrt(d @ d))

    def uncoupled(self, ee: CartesianState) -> tuple[CartesianTarget | None, ControlMode]:
        """Free and damped; while holding, the last coupling force fades out."""
        if self.engagement.phase is Phase.HOLDING and self.engagement.gain_scale > 0.0:
            s = self.engagement.gain_scale
            pos = ee.position_m + s * (self._fade_target - ee.position_m)
        else:
            pos = ee.position_m
        return CartesianTarget.build(pos), ControlMode.TRACK

    def state_extras(self) -> dict[str, Any]:
        m = self.holder.mapping
        chart = self.chart
        if (
            isinstance(m, LocallyLinearMapping)
            and not self.engagement.coupled
            and self.ee is not None
        ):
            # Uncoupled, keep the centre current so the remote's first target is right.
            n1 = m.select_center(self.ee.position_m)
            chart = Chart(n1, -1, -1, -1)
        return {"chart": chart, "clutched": self.clutched}

    def chart_n1(self) -> float:
        return float(self.chart.n1) if self.engagement.coupled else -1.0

    def own_objects(self) -> np.ndarray:
        return self.objects_m

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        if self.action is not None:
            out["operator"] = {
                "phase": self.action.phase,
                "done": self.action.done,
                "done_at_s": self.operator_done_at_s,
            }
        out["clutched_at_end"] = self.clutched
        out["clutches"] = self.clutches
        out["motion"] = self.motion.summary(measured_round_trip_s(out))
        return out
