"""The tick skeleton both sites share (the loop that paces it is :mod:`telemap.core.loop`).

:class:`SiteCore.tick` is the whole control step; subclasses fill in three hooks:

- :meth:`SiteCore.inputs`: site-specific inputs of this tick (the operator's hand on the
  local arm; perception of the moving objects and the task monitor on the remote side);
- :meth:`SiteCore.target`: the mapped peer state this site tracks (paper eq. 3);
- :meth:`SiteCore.state_extras`: the fields of the own state message that differ.

Nothing in the tick builds models, looks up names or opens files: all of that happens in
``__init__``. Recording is a few array stores (:class:`telemap.core.recording.Recorder`)
of the columns :data:`SCALARS` and :data:`VECTORS`.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from telemap.core.grid_job import GridDrawing
from telemap.core.mappings import MappingHolder
from telemap.core.options import SiteOptions, log, monotonic_ns
from telemap.core.recording import Recorder
from telemap.core.reengagement import ReengagementPeaks
from telemap.core.safety import Engagement, PeerWatchdog, Phase
from telemap.core.site_passivity import SitePassivity
from telemap.core.summary import TrackingError, dropped_both_ways
from telemap.protocol import Command, CommandKind, EEState, Link, ObjectSet, Site
from telemap.robot import (
    CartesianState,
    CartesianTarget,
    ControlMode,
    ImpedanceController,
    JointState,
    native,
)

FloatArray = np.ndarray

SCALARS = (
    "tracking_error_m",
    "coupling_force_n",
    "latency_ms",
    "rtt_ms",
    "age_ms",
    "drops",
    "slack_ms",
    "gripper_closed",
    "chart_n1",
)
"""The time series a site records, in the order :meth:`SiteCore._statistics` fills them."""
MAX_STALL_EVENTS = 50
"""Own stalls written as events; the summary counts all of them."""
VECTORS = ("ee", "target")
"""The 3-vectors a site records: its end effector and its controller's target [m]."""


def _vec3(a: FloatArray) -> tuple[float, float, float]:
    x, y, z = a.tolist()
    return (x, y, z)


def _quat(a: FloatArray) -> tuple[float, float, float, float]:
    w, x, y, z = a.tolist()
    return (w, x, y, z)


class SiteCore:
    """One site: robot, controller, link, safety, mapping, recording. See module docstring.

    Args:
        opts: Validated options.
        robot: The robot backend (simulated workspace or a real robot).
        controller: Impedance controller for this robot.
        link: The Zenoh link to the peer site.
        recorder: Rerun recorder, or None.
        object_ids: Ids of this workspace's objects, in the order the mapping uses.
        grid_box_local_m: (lo, hi) corners [m] of the local workspace box, where the
            mapping's grid is drawn for the recording.
    """

    peer: str

    def __init__(
        self,
        opts: SiteOptions,
        robot: Any,
        controller: ImpedanceController,
        link: Link,
        recorder: Recorder | None,
        object_ids: tuple[str, ...],
        grid_box_local_m: tuple[FloatArray, FloatArray] | None = None,
    ) -> None:
        self.opts = opts
        self.site = opts.site
        self.peer = "remote" if opts.site == "local" else "local"
        self._site_literal: Site = "local" if opts.site == "local" else "remote"
        self.robot = robot
        # A backend that can stop by itself (a real robot's reflex) says why in ``fault``.
        self._robot_can_fault = hasattr(robot, "fault")
        self.ctl = controller
        self.link = link
        self.rec = recorder
        self.object_ids = object_ids
        self.watchdog = PeerWatchdog(round(opts.watchdog_s * 1e9))
        self.engagement = Engagement()
        self.holder = MappingHolder(
            opts.mapping,
            threshold_m=opts.threshold_m,
            neighbors=opts.neighbors,
            on_event=self.event,
        )
        self.seq = 0
        self.objects_seq = 0
        self.command_seq = 0
        self.ticks = 0
        self.time_s = 0.0
        self.ee: CartesianState | None = None
        self.peer_state: EEState | None = None
        self.peer_receive_ns = 0
        self.peer_alive_before = False
        self.peer_stopped = False
        self.target_position = np.zeros(3)
        self.mapped_position = np.full(3, math.nan)
        self.gripper_closed = False
        self.tracking = TrackingError()
        self._next_objects_ns = 0
        self._peer_objects_seq = -1
        self._prev_gap_ns = 0
        self.slack_ms = 0.0  # set by the loop after each tick (time left before its deadline)
        self._incoming = link.stats.incoming
        self._last_slot: tuple[EEState, int] | None = None
        # Own stalls: a tick that starts this long after the previous one is a stall of
        # this site (not the peer's silence: the watchdog excuses it, see core.safety).
        self._period_ns = round(1e9 / opts.rate_hz)
        self._stall_ns = max(5 * self._period_ns, round(opts.watchdog_s * 1e9) // 2)
        self._last_tick_ns = 0
        self._prev_position = np.zeros(3)
        self.stalls = 0
        self.stall_max_ns = 0
        self.stall_total_ns = 0
        # Re-engagement (from a hold to REENGAGE_TAIL_S after engaged) vs fault-free ticks.
        self.reengagement = ReengagementPeaks()
        # The part of the law's force that is the uncoupled arm's own damping, fading out
        # while engaging (the local site sets it): not coupling force (see core.reengagement).
        self.uncoupled_force = np.zeros(3)
        self._scalars = np.zeros(len(SCALARS))
        self._vectors = np.zeros((2, 3))
        self.events: list[str] = []
        self._events_lock = threading.Lock()
        self.grid_box_local_m = grid_box_local_m
        self._grid_logged = False
        # The grid's lines are built here (a few ms) rather than in a tick; their image
        # under Φ is mapped one line per tick (core.grid_job).
        self._grid: GridDrawing | None = None
        if recorder is not None and grid_box_local_m is not None:
            self._grid = GridDrawing(recorder, opts.site, grid_box_local_m, self.event)
        # Passivity (core.site_passivity): the port is observed in every mode; the
        # controller and the energy sent only with --passivity tdpa.
        self.passivity = SitePassivity(opts, controller)

    # -- hooks ---------------------------------------------------------------------------
    def inputs(self, ee: CartesianState, now_ns: int) -> None:
        """Site-specific inputs of this tick."""

    def target(self, ee: CartesianState, peer: EEState) -> CartesianTarget:
        """The mapped peer state this site tracks while coupled."""
        raise TypeError(f"{type(self).__name__} must define target()")

    def uncoupled(self, ee: CartesianState) -> tuple[CartesianTarget | None, ControlMode]:
        """What the robot does while not coupled (waiting or holding)."""
        return None, ControlMode.HOLD

    def on_engage(self, ee: CartesianState, peer: EEState) -> None:
        """Coupling (re-)starts this tick (e.g. the direct mapping re-anchors its offset)."""

    def state_extras(self) -> dict[str, Any]:
        """Fields of the own state message that the subclass sets (chart, clutch, ...)."""
        return {}

    def own_objects(self) -> FloatArray | None:
        """Positions of this workspace's objects to publish now, or None."""
        return None

    def chart_n1(self) -> float:
        """The chart centre this site mapped with in this tick (-1: none), for the record."""
        return -1.0

    def on_command(self, cmd: Command) -> None:
        """A command from the peer or an operator tool."""

    def coupling_allowed(self) -> bool:
        """Whether this site may couple now (besides a fresh peer): not clutched, say."""
        return True

    def settled(self) -> bool:
        """Whether an engagement ramp may start now (the remote: not braking any more)."""
        return True

    def _command(self, cmd: Command) -> None:
        if cmd.kind is CommandKind.DISENGAGE:
            # The peer stops in order: uncouple without counting a watchdog hold.
            self.peer_stopped = True
            self.event(f"peer {self.peer} disengaged ({cmd.reason or 'no reason given'})")
        else:
            self.on_command(cmd)

    def farewell(self, reason: str) -> None:
        """Tell the peer that this site stops (it uncouples without a watchdog hold)."""
        self.command_seq += 1
        self.link.send_command(
            Command(kind=CommandKind.DISENGAGE, site=self._site_literal, seq=self.command_seq,
                    stamp_ns=monotonic_ns(), reason=reason, incarnation=self.link.incarnation)
        )  # fmt: skip

    # -- the tick ------------------------------------------------------------------------
    def tick(self, now_ns: int) -> None:
        """One control step (read → map → control → publish → record)."""
        js = self.robot.read()
        ee = self.ctl.observe(js)
        self.ee = ee
        self.time_s = js.time_s
        if self._last_tick_ns and now_ns - self._last_tick_ns > self._stall_ns:
            self._stall(now_ns - self._last_tick_ns, ee)
        self._last_tick_ns = now_ns
        self._receive(now_ns)
        self.inputs(ee, now_ns)
        alive = self.link.peer_alive
        if alive != self.peer_alive_before:
            self.event(f"peer {self.peer} {'appeared' if alive else 'is gone (liveliness)'}")
            self.peer_alive_before = alive
            if alive:
                self.peer_stopped = False  # a (re)started peer may couple again
        self.engagement.enabled = (
            not self.peer_stopped
            and self.coupling_allowed()
            and not (self._robot_can_fault and self.robot.fault is not None)
        )  # a faulted robot holds this site, and (not ready) its peer too
        self.engagement.settled = self.settled()
        ready = self.holder.ready
        if ready and not self._grid_logged:
            self._grid_logged = True
            if self._grid is not None:
                self._grid.start(self.holder.mapping, self.holder.local_objects)
        fresh = alive and self.watchdog.fresh(now_ns) and ready
        before = self.engagement.phase
        peer = self.peer_state
        phase = self.engagement.update(
            self.time_s,
            fresh and peer is not None,
            ee.position_m,
            peer_ready=peer is not None and peer.ready,
            peer_coupled=peer is not None and peer.engaged,
        )
        if phase is not before:
            self.reengagement.phase_changed(before, phase, self.time_s)
        if phase is Phase.ENGAGING and before is not Phase.ENGAGING and self.peer_state:
            self.on_engage(ee, self.peer_state)
        gap = self.watchdog.gap_ns(now_ns)
        if phase is not before:
            cause = self.engagement.events[-1] if self.engagement.events else ""
            if gap is None:
                why = f" ({cause})"
            else:
                why = (
                    f" ({cause}; last new peer sample {max(gap, 0) * 1e-6:.3f} ms ago, "
                    f"previous tick {max(self._prev_gap_ns, 0) * 1e-6:.3f} ms)"
                )
            self.event(f"{before.value} -> {phase.value}{why}")
        self._prev_gap_ns = gap if gap is not None else 0
        self.mapped_position[:] = math.nan
        if self.engagement.coupled and self.peer_state is not None:
            target = self.target(ee, self.peer_state)
            tau = self.ctl.compute(target, ControlMode.TRACK)
            tau = self.passivity.coupled(ee, tau)
        else:
            target_u, mode = self.uncoupled(ee)
            tau = self.ctl.compute(target_u, mode)
            self.passivity.uncoupled()
        self.robot.write(tau)
        self.robot.step()
        if self.engagement.coupled:
            self.reengagement.add(self.time_s, self.engagement.phase, self.ctl,
                                  self.uncoupled_force)  # fmt: skip
        self._prev_position[:] = ee.position_m
        self._publish(ee, now_ns)
        self._statistics(ee, js)
        if self._grid is not None and self._grid.busy:
            self._grid.step()
        self.ticks += 1

    def passivity_drift(self) -> list[float] | None:
        """The remote passivity controller's drift [m] to subtract from the target, or None."""
        return self.passivity.drift_m

    def _stall(self, interval_ns: int, ee: CartesianState) -> None:
        """This site's loop did not run for ``interval_ns``: its own event, not the peer's."""
        stalled = interval_ns - self._period_ns
        self.watchdog.excuse(stalled)
        self.stalls += 1
        self.stall_total_ns += stalled
        self.stall_max_ns = max(self.stall_max_ns, stalled)
        if self.stalls > MAX_STALL_EVENTS:
            return  # counted in the summary; the events keep the first ones
        moved_mm = float(np.linalg.norm(ee.position_m - self._prev_position)) * 1e3
        more = " (further stalls are only counted)" if self.stalls == MAX_STALL_EVENTS else ""
        self.event(
            f"own stall: the loop did not run for {stalled * 1e-6:.1f} ms (excused from the "
            f"peer's silence; {self.engagement.phase.value}, the robot moved {moved_mm:.1f} mm "
            f"meanwhile){more}",
            "WARN",
        )

    def _receive(self, now_ns: int) -> None:
        latest = self.link.latest_state()
        if latest is not None and latest is not self._last_slot:
            # The link's tracker accepted a new state (one tracker: see protocol.tracker).
            self._last_slot = latest
            msg, receive_ns = latest
            if self._energy_ok(msg):
                self.watchdog.observe(receive_ns)
                self.peer_state = msg
                self.peer_receive_ns = receive_ns
        objs = self.link.latest_objects()
        if objs is not None and objs[0].seq != self._peer_objects_seq:
            self._peer_objects_seq = objs[0].seq
            self.peer_objects(objs[0])
        for cmd in self.link.drain_commands():
            self._command(cmd)

    def _energy_ok(self, msg: EEState) -> bool:
        """The peer's cumulative input energy does not decrease (per incarnation).

        A decreasing value is refused like a bad message: counted in the link's dropped
        (``energy_decreasing``), the last valid state kept.
        """
        if self.passivity.offer(msg.passivity_energy_j, msg.incarnation):
            return True
        with self.link.stats.lock:  # shared with the link's callbacks
            self._incoming.dropped["energy_decreasing"] += 1
        if self.passivity.refused <= MAX_STALL_EVENTS:
            self.event(
                f"refused a {self.peer} state: its passivity energy "
                f"{msg.passivity_energy_j!r} J is below the last "
                f"{self.passivity.peer_in_j!r} J",
                "WARN",
            )
        return False

    def peer_objects(self, msg: ObjectSet) -> None:
        """The peer's object set: reorder to our ids, then offer it to the mapping."""
        if tuple(msg.ids) != self.object_ids:
            try:
                order = [msg.ids.index(i) for i in self.object_ids]
            except ValueError:
                self.holder.refuse(
                    f"the {self.peer} objects {list(msg.ids)} do not match ours "
                    f"{list(self.object_ids)}"
                )
                return
            positions = np.asarray(msg.positions_m)[order]
        else:
            positions = np.asarray(msg.positions_m)
        if self.site == "local":
            self.holder.set_objects(remote=positions)
        else:
            self.holder.set_objects(local=positions)

    def _publish(self, ee: CartesianState, now_ns: int) -> None:
        self.seq += 1
        extras = self.state_extras()
        echo_stamp_ns, echo_age_ns = self.link.echo(now_ns)
        state = EEState(
            site=self._site_literal,
            seq=self.seq,
            stamp_ns=now_ns,
            position_m=_vec3(ee.position_m),
            orientation_wxyz=_quat(ee.quat_wxyz),
            linear_velocity_m_s=_vec3(ee.linear_velocity),
            angular_velocity_rad_s=_vec3(ee.angular_velocity),
            echo_stamp_ns=echo_stamp_ns,
            echo_age_ns=echo_age_ns,
            gripper_closed=self.gripper_closed,
            engaged=self.engagement.coupled,
            holding=self.engagement.phase is Phase.HOLDING,
            ready=self.engagement.ready,
            sim_time_s=self.time_s,
            incarnation=self.link.incarnation,
            passivity_energy_j=self.passivity.energy_sent_j,
            **extras,
        )
        self.link.publish_state(state)
        if now_ns >= self._next_objects_ns:
            self._next_objects_ns = now_ns + round(self.opts.objects_period_s * 1e9)
            positions = self.own_objects()
            if positions is not None:
                self.objects_seq += 1
                self.link.publish_objects(
                    ObjectSet(
                        site=self._site_literal,
                        seq=self.objects_seq,
                        stamp_ns=now_ns,
                        ids=self.object_ids,
                        positions_m=tuple(_vec3(p) for p in positions),
                        incarnation=self.link.incarnation,
                    )
                )

    def _statistics(self, ee: CartesianState, js: JointState) -> None:
        if self.engagement.phase is Phase.ENGAGED and not math.isnan(self.mapped_position[0]):
            ex, ey, ez = (ee.position_m - self.mapped_position).tolist()
            err = math.sqrt(ex * ex + ey * ey + ez * ez)
            self.tracking.add(err)
        else:
            err = math.nan
        if self.rec is not None and self.ticks % self.opts.sample_every == 0:
            s = self._scalars
            s[0] = err
            fx, fy, fz = self.ctl.last_wrench[:3].tolist()
            s[1] = math.sqrt(fx * fx + fy * fy + fz * fz)
            peer = self.peer_state
            now = self._last_tick_ns  # this tick's time (k × period in lockstep)
            s[2] = (self.peer_receive_ns - peer.stamp_ns) * 1e-6 if peer is not None else math.nan
            rtt = self._incoming.rtt.last_ns
            s[3] = rtt * 1e-6 if rtt is not None else math.nan
            s[4] = (now - peer.stamp_ns) * 1e-6 if peer is not None else math.nan
            s[5] = sum(self._incoming.dropped.values())
            s[6] = self.slack_ms
            s[7] = float(self.gripper_closed)
            s[8] = self.chart_n1()
            self._vectors[0] = ee.position_m
            self._vectors[1] = self.ctl.last_target_position_m
            self.rec.sample(self.time_s, s, self._vectors, ee.quat_wxyz, js.q, js.gripper_width_m)

    # -- events and summary ----------------------------------------------------------------
    def event(self, text: str, level: str = "INFO") -> None:
        """A link or safety event: a log line, and a text entry in the recording."""
        line = f"[t={self.time_s:7.3f}s] {text}"
        with self._events_lock:
            self.events.append(line)
        log(self.site, line)
        if self.rec is not None:
            self.rec.event(self.time_s, text, level)

    def summary(self) -> dict[str, Any]:
        """The site's figures for ``<site>.json``."""
        stats = self.link.stats.snapshot()
        incoming = stats[f"{self.peer}_to_{self.site}"]
        outgoing = stats[f"{self.site}_to_{self.peer}"]
        return {
            "site": self.site,
            "scenario": self.opts.scenario,
            "mapping": self.opts.mapping,
            "duration_s": self.time_s,
            "ticks": self.ticks,
            "tracking_error_rms_m": self.tracking.rms_m,
            "tracking_error_max_m": self.tracking.max_m,
            "latency_from_peer_ms": incoming["age_ms"],
            "round_trip_ms": incoming["rtt_ms"],
            "dropped": dropped_both_ways(incoming["dropped"], outgoing["dropped"]),
            "holds": self.engagement.holds,
            "holds_by_reason": dict(self.engagement.hold_reasons),
            "stalls": {
                "count": self.stalls,
                "max_ms": self.stall_max_ns * 1e-6,
                "total_ms": self.stall_total_ns * 1e-6,
            },
            "reengagement": self.reengagement.summary(self.ctl, self.engagement),
            "objects_refused": self.holder.refused,
            "mapping_rebuilds": self.holder.rebuilds,
            "max_torque_nm": self.ctl.max_abs_tau_nm,
            # ticks in which each safety limit acted (robot.controller.LIMITS)
            "safety_limit_ticks": dict(self.ctl.limit_ticks),
            "max_torque_rate_nm_per_s": self.ctl.max_tau_rate_nm_per_s,
            "max_ee_speed_m_per_s": self.ctl.max_ee_speed_mps,
            "passivity": self.passivity.summary(),
            "law_backend": native.BACKEND,  # "c", or "python" (robot._native not built)
            "events": self.events[-200:],
        }
