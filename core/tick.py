"""The tick skeleton both sites share (the loop that paces it is :mod:`telemap.core.loop`).

:class:`SiteCore.tick` is the whole control step; subclasses fill in three hooks:

- :meth:`SiteCore.inputs`: site-specific inputs of this tick (the operator's hand on the
  local arm; perception of the moving objects and the task monitor on the remote side);
- :meth:`SiteCore.target`: the mapped peer state this site tracks (paper eq. 3);
- :meth:`SiteCore.state_extras`: the fields of the own state message that differ.

The parts the tick works on, and the record it keeps (a sample of the columns
:data:`~telemap.core.site_base.SCALARS` and :data:`~telemap.core.site_base.VECTORS`, the
events, the summary), are :class:`telemap.core.site_base.SiteBase`'s, which
:class:`SiteCore` derives from. Nothing in the tick builds models, looks up names or opens
files: all of that happens in ``SiteBase.__init__``.
"""

from __future__ import annotations

import math
from time import perf_counter_ns
from typing import Any

import numpy as np

from telemap.core.options import monotonic_ns
from telemap.core.safety import Phase
from telemap.core.site_base import TICK_PHASES, FloatArray, SiteBase
from telemap.protocol import Command, CommandKind, EEState, ObjectSet
from telemap.robot import CartesianState, CartesianTarget, ControlMode

MAX_STALL_EVENTS = 50
"""Own stalls written as events; the summary counts all of them."""


def _vec3(a: FloatArray) -> tuple[float, float, float]:
    x, y, z = a.tolist()
    return (x, y, z)


def _quat(a: FloatArray) -> tuple[float, float, float, float]:
    w, x, y, z = a.tolist()
    return (w, x, y, z)


class SiteCore(SiteBase):
    """One site: the control step and its hooks, on the parts of :class:`SiteBase`.

    See the module docstring; the constructor's arguments are :class:`SiteBase`'s.
    """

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
        """One control step (read → map → control → publish → step → record).

        The phase and coupling that :meth:`~telemap.core.safety.Engagement.update` decides
        are read once and passed on (to the re-engagement figures and the own state), and
        the parts used several times are local names: a tick runs a thousand times a second.
        """
        acc = self.phase_ns  # where the time goes: t and t1 alternate at the parts' borders
        t = perf_counter_ns()
        robot = self.robot
        eng = self.engagement
        js = robot.read()
        ee = self.ctl.observe(js)
        self.ee = ee
        self.time_s = time_s = js.time_s
        last_ns = self._last_tick_ns
        if last_ns and now_ns - last_ns > self._stall_ns:
            self._stall(now_ns - last_ns, ee)
        self._last_tick_ns = now_ns
        t1 = perf_counter_ns()
        acc[0] += t1 - t
        self._receive(now_ns)
        t = perf_counter_ns()
        acc[1] += t - t1
        self.inputs(ee, now_ns)
        t1 = perf_counter_ns()
        acc[2] += t1 - t
        alive = self.link.peer_alive
        if alive != self.peer_alive_before:
            self.event(f"peer {self.peer} {'appeared' if alive else 'is gone (liveliness)'}")
            self.peer_alive_before = alive
            if alive:
                self.peer_stopped = False  # a (re)started peer may couple again
        eng.enabled = (
            not self.peer_stopped
            and self.coupling_allowed()
            and not (self._robot_can_fault and robot.fault is not None)
        )  # a faulted robot holds this site, and (not ready) its peer too
        eng.settled = self.settled()
        ready = self.holder.ready
        if ready and not self._grid_logged:
            self._grid_logged = True
            if self._grid is not None:
                self._grid.start(self.holder.mapping, self.holder.local_objects)
        watchdog = self.watchdog
        fresh = alive and watchdog.fresh(now_ns) and ready
        before = eng.phase
        peer = self.peer_state
        phase = eng.update(
            time_s,
            fresh and peer is not None,
            ee.position_m,
            peer_ready=peer is not None and peer.ready,
            peer_coupled=peer is not None and peer.engaged,
        )
        gap = watchdog.gap_ns(now_ns)
        if phase is not before:
            self.reengagement.phase_changed(before, phase, time_s)
            if phase is Phase.ENGAGING and peer is not None:
                self.on_engage(ee, peer)
            cause = eng.events[-1] if eng.events else ""
            if gap is None:
                why = f" ({cause})"
            else:
                why = (
                    f" ({cause}; last new peer sample {max(gap, 0) * 1e-6:.3f} ms ago, "
                    f"previous tick {max(self._prev_gap_ns, 0) * 1e-6:.3f} ms)"
                )
            self.event(f"{before.value} -> {phase.value}{why}")
        self._prev_gap_ns = gap if gap is not None else 0
        t = perf_counter_ns()
        acc[3] += t - t1
        self.mapped_position.fill(math.nan)  # target() sets it when it maps
        coupled = eng.coupled
        if coupled and peer is not None:
            target = self.target(ee, peer)
            tau = self.ctl.compute(target, ControlMode.TRACK)
            tau = self.passivity.coupled(ee, tau)
        else:
            target_u, mode = self.uncoupled(ee)
            tau = self.ctl.compute(target_u, mode)
            self.passivity.uncoupled()
        robot.write(tau)
        t1 = perf_counter_ns()
        acc[4] += t1 - t
        # Everything the peer gets from this tick is decided: send it before the physics
        # step (the state is the one read at the tick's start either way). In lockstep the
        # tick closes here, so the peer's next tick can start while this one steps (at
        # 0 ms the two sites wait for each other's frame every tick).
        self._publish(ee, now_ns, coupled, phase)
        t = perf_counter_ns()
        acc[5] += t - t1
        if self._lockstep:
            self.link.end_tick()
            t1 = perf_counter_ns()
            acc[6] += t1 - t
            t = t1
        robot.step()
        t1 = perf_counter_ns()
        acc[7] += t1 - t
        if coupled:
            self.reengagement.add(time_s, phase, self.ctl, self.uncoupled_force)
        self._prev_position[:] = ee.position_m
        self._statistics(ee, js)
        if self._grid is not None and self._grid.busy:
            self._grid.step()
        self.ticks += 1
        acc[8] += perf_counter_ns() - t1

    def phase_means_ms(self) -> dict[str, float]:
        """Mean wall time per tick [ms] of each of :data:`TICK_PHASES` (0.0 before a tick)."""
        n = max(self.ticks, 1)
        return {name: ns * 1e-6 / n for name, ns in zip(TICK_PHASES, self.phase_ns, strict=True)}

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
                if msg.echo_stamp_ns and self.passivity.tdpa:  # the cap follows the delay
                    self.passivity.observe_round_trip(
                        receive_ns - msg.echo_stamp_ns - msg.echo_age_ns
                    )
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
        p = self.passivity
        if p.offer(msg.passivity_energy_j, msg.passivity_energy_rot_j, msg.incarnation):
            return True
        with self.link.stats.lock:  # shared with the link's callbacks
            self._incoming.dropped["energy_decreasing"] += 1
        if p.refused <= MAX_STALL_EVENTS:
            self.event(
                f"refused a {self.peer} state: its passivity energy "
                f"{msg.passivity_energy_j!r} J (rotation {msg.passivity_energy_rot_j!r} J) "
                f"is below the last {p.peer_in_j!r} J ({p.energy_rot_ref.peer_in_j!r} J)",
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

    def _publish(self, ee: CartesianState, now_ns: int, coupled: bool, phase: Phase) -> None:
        """Publish this tick's own state (``coupled`` and ``phase``: the engagement's now)."""
        self.seq += 1
        extras = self.state_extras()
        link = self.link
        echo_stamp_ns, echo_age_ns = link.echo(now_ns)
        passivity = self.passivity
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
            engaged=coupled,
            holding=phase is Phase.HOLDING,
            ready=self.engagement.ready,
            sim_time_s=self.time_s,
            incarnation=link.incarnation,
            passivity_energy_j=passivity.energy_sent_j,
            passivity_energy_rot_j=passivity.energy_rot_sent_j,
            **extras,
        )
        link.publish_state(state)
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
