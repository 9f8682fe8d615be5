"""What a site holds and what it writes down about itself (the tick: :mod:`telemap.core.tick`).

:class:`SiteBase` builds, once, every part of a site: robot, controller, link, watchdog,
engagement, the mapping holder (:mod:`telemap.core.mappings`), the passivity layer
(:mod:`telemap.core.site_passivity`), the re-engagement peaks
(:mod:`telemap.core.reengagement`), the grid drawing (:mod:`telemap.core.grid_job`), and the
counters and buffers the tick advances. It also keeps the site's record: a sample of the
columns :data:`SCALARS` and :data:`VECTORS` every ``sample_every`` ticks (a few array stores
into :class:`telemap.core.recording.Recorder`), the events, and the figures of
``<site>.json`` (:meth:`SiteBase.summary`; the pieces of it in :mod:`telemap.core.summary`).

:class:`telemap.core.tick.SiteCore` derives from it and adds the control step and its hooks.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from telemap.core.grid_job import GridDrawing
from telemap.core.mappings import LOCKSTEP_LEARN_S, MappingHolder
from telemap.core.options import SiteOptions, log
from telemap.core.recording import Recorder
from telemap.core.reengagement import ReengagementPeaks
from telemap.core.safety import Engagement, PeerWatchdog, Phase
from telemap.core.site_passivity import SitePassivity
from telemap.core.summary import TrackingError, dropped_both_ways
from telemap.protocol import EEState, Link, Site
from telemap.robot import CartesianState, ImpedanceController, JointState, native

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
    "energy_in_j",
    "energy_out_j",
    "energy_dissipated_j",
    "damping_n_s_per_m",
    "drift_m",
    "energy_rot_in_j",
    "energy_rot_out_j",
    "energy_rot_dissipated_j",
    "damping_rot_n_m_s_per_rad",
)
"""The time series a site records, in the order :meth:`SiteBase._statistics` fills them."""
VECTORS = ("ee", "target")
"""The 3-vectors a site records: its end effector and its controller's target [m]."""


TICK_PHASES = (
    "robot_in", "receive", "inputs", "engagement", "control", "publish", "send", "physics",
    "after",
)  # fmt: skip
"""The parts of :meth:`telemap.core.tick.SiteCore.tick`, in order, whose wall time the
tick adds up (the summary's ``timing.phases_ms``): the joint state and the model
(``robot_in``), the peer's messages, the site's inputs (the operator, perception), the
watchdog and engagement, the target, law, passivity and torque write (``control``), the own
messages, the lockstep frame's put (``send``; in real time the puts are in ``publish``),
the physics step, and the re-engagement figures and statistics (``after``). Up to ten
clock reads a tick, about 1 µs."""


class SiteBase:
    """A site's parts, counters and record; :class:`telemap.core.tick.SiteCore` ticks it.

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
        # in lockstep the tick closes itself once it has sent everything (see SiteCore.tick)
        self._lockstep = getattr(link, "lockstep", None) is not None
        self.rec = recorder
        self.object_ids = object_ids
        self.watchdog = PeerWatchdog(round(opts.watchdog_s * 1e9))
        self.engagement = Engagement()
        self.holder = MappingHolder(
            opts.mapping,
            threshold_m=opts.threshold_m,
            neighbors=opts.neighbors,
            on_event=self.event,
            tick=(lambda: self.ticks) if opts.clock == "lockstep" else None,
            learn_ticks=round(LOCKSTEP_LEARN_S * opts.rate_hz),
        )
        self.seq = 0
        self.objects_seq = 0
        self.command_seq = 0
        self.ticks = 0
        self.phase_ns = [0] * len(TICK_PHASES)
        """Wall time [ns] spent in each of :data:`TICK_PHASES` so far."""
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

    # -- the record ------------------------------------------------------------------------
    def chart_n1(self) -> float:
        """The chart centre this site mapped with in this tick (-1: none), for the record."""
        return -1.0

    def _statistics(self, ee: CartesianState, js: JointState) -> None:
        if self.engagement.phase is Phase.ENGAGED and not math.isnan(self.mapped_position[0]):
            # in Python floats: the same IEEE differences as numpy's, without a temporary array
            px, py, pz = ee.position_m.tolist()
            mx, my, mz = self.mapped_position.tolist()
            ex, ey, ez = px - mx, py - my, pz - mz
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
            rtt = self._incoming.last_rtt_ns()
            s[3] = rtt * 1e-6 if rtt is not None else math.nan
            s[4] = (now - peer.stamp_ns) * 1e-6 if peer is not None else math.nan
            s[5] = sum(self._incoming.dropped.values())
            s[6] = self.slack_ms
            s[7] = float(self.gripper_closed)
            s[8] = self.chart_n1()
            s[9:18] = self.passivity.record_values()
            self._vectors[0] = ee.position_m
            self._vectors[1] = self.ctl.last_target_position_m
            self.rec.sample(self.time_s, s, self._vectors, ee.quat_wxyz, js.q, js.gripper_width_m)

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
            "tracking_error_final_m": self.tracking.last_m,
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
