"""Peer watchdog and coupling engagement: when the peer falls silent, hold; re-engage smoothly.

Both are pure state machines driven by the caller's monotonic clock, so they are tested
without processes or networks.

The watchdog judges freshness by the **receiver's** monotonic clock: the caller tells it
when a new sample was accepted (the link's tracker decides what is new: one tracker, see
:mod:`telemap.protocol.tracker`), and the peer is stale when no new sample arrived for
``timeout_ns`` **of time this site was running and able to receive**. A stall of this
site (its loop did not run: a loaded machine, a SIGSTOP) is excused with
:meth:`PeerWatchdog.excuse`: the peer's silence is not counted over it, and the site
records the stall as its own event. Zenoh's session lease takes about a second to notice
a frozen peer, and the sender's clock need not agree with ours, so neither is used here.

The engagement machine turns freshness into what the controller tracks::

    WAITING ──fresh, peer ready──▶ ENGAGING ──ramp done, peer coupled──▶ ENGAGED
       ▲                             │  ▲                                  │
       └──── disengage ──────────────┘  └──fresh, peer ready── HOLDING ◀───┘
                                                   (stale, or peer not ready)

Coupling is **two-sided**. Each site publishes ``ready`` (it sees the peer fresh and may
couple: enabled, mapping ready) and ``engaged`` (it is ENGAGING or ENGAGED). A site
starts ENGAGING only when it is ready and the peer reports ready, stays coupled only
while both hold, and becomes ENGAGED only once the peer reports engaging or engaged (a
peer that is ready engages on the tick it sees this site ready). When one
side holds, it stops reporting ready, and the other holds on the first tick that sees it:
one one-way latency plus a tick. ``ready`` does not depend on the peer's phase, so two
waiting sites that see each other both report ready and both start engaging: no
deadlock at start, nor after a restart of either side.

- ENGAGING ramps the target from the pose held at the start of the ramp to the mapped
  peer target, with a minimum-jerk blend ``s(t) = 10τ³ − 15τ⁴ + 6τ⁵``, τ = t / T, so
  engaging (the first time, or after a hold) never steps the target. The ramp is long
  enough for the distance to cover: T = max(``ramp_s``, 15/8 · d / ``approach_speed_m_s``)
  with d the distance to the mapped target when the ramp starts (15/8 is the peak of
  ṡ·T), so a robot that comes back to a far operator does so at a bounded speed.
  The orientation is blended the same way (:func:`rotvec_between`, :func:`rotated`: a
  slerp from the held orientation, T also long enough for the angle at
  ``approach_rate_rad_s``), and the blend's rate ṡ (:attr:`Engagement.blend_rate`) lets a
  site feed the ramp's own velocity forward, so the damping does not hold the arm back
  from its ramp. A site may size the ramp by a distance of its own (both sites pass the
  larger of the two workspaces' distances, so both ramps last the same).
- :attr:`Engagement.force_scale` (s², 1 once engaged) fades the operator's whole coupling
  wrench in while the remote approaches (the local site scales it by it).
- A site that is not :attr:`Engagement.settled` (the remote still braking to rest) does
  not start a ramp and reports not ready: a ramp starts from rest, so the switch from the
  braking gains to the tracking ones steps nothing.
- HOLDING keeps the pose held when the peer went stale (the remote robot stays put with
  damping), and scales the coupling gains by a fade that goes to zero over ``fade_s``
  (the local side: the operator stops feeling a stale peer).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from telemap.errors import ConfigError
from telemap.robot.min_jerk import min_jerk

Vec3 = npt.NDArray[np.float64]


class Phase(enum.Enum):
    """Where the coupling of a site stands."""

    WAITING = "waiting"
    ENGAGING = "engaging"
    ENGAGED = "engaged"
    HOLDING = "holding"


class PeerWatchdog:
    """Freshness of the peer's stream on the receiver's clock, over the time it was awake.

    Args:
        timeout_ns: Silence (of time this site was running) after which the peer is
            stale [ns].
    """

    def __init__(self, timeout_ns: int) -> None:
        if timeout_ns <= 0:
            raise ConfigError(f"watchdog timeout must be positive, got {timeout_ns} ns")
        self.timeout_ns = int(timeout_ns)
        self.last_new_ns: int | None = None
        """Receive time of the newest sample, moved on by every own stall since [ns]."""
        self.stale_events = 0
        self._fresh = False

    def observe(self, receive_ns: int) -> None:
        """A new sample (accepted by the link's tracker) arrived at ``receive_ns`` [ns].

        A sample stamped before a stall that this site only reads after it (it waited in
        the mailbox while the process was stopped) does not bring the silence back: the
        newer of the two times counts.
        """
        if self.last_new_ns is None or receive_ns > self.last_new_ns:
            self.last_new_ns = receive_ns

    def excuse(self, stalled_ns: int) -> None:
        """This site did not run for ``stalled_ns`` [ns]: not counted as the peer's silence."""
        if self.last_new_ns is not None and stalled_ns > 0:
            self.last_new_ns += int(stalled_ns)

    def fresh(self, now_ns: int) -> bool:
        """Whether the peer sent a new sample within the timeout, judged at ``now_ns``."""
        gap = self.gap_ns(now_ns)
        fresh = gap is not None and gap <= self.timeout_ns
        if self._fresh and not fresh:
            self.stale_events += 1
        self._fresh = fresh
        return fresh

    def gap_ns(self, now_ns: int) -> int | None:
        """Awake time since the last new sample [ns], None before the first one."""
        if self.last_new_ns is None:
            return None
        return now_ns - self.last_new_ns


@dataclass(frozen=True)
class EngagementConfig:
    """Timing of engagement.

    Attributes:
        ramp_s: Duration of the blend from the held pose to the mapped target [s].
        fade_s: Duration of the coupling fade-out while holding [s].
        approach_speed_m_s: Peak speed of the ramp's blend toward a far target [m/s]
            (the ramp lasts longer than ``ramp_s`` when the distance needs it).
        approach_rate_rad_s: Peak angular speed of the orientation's blend [rad/s].
    """

    ramp_s: float = 0.5
    fade_s: float = 0.1
    approach_speed_m_s: float = 0.25
    approach_rate_rad_s: float = 1.0

    def __post_init__(self) -> None:
        if not (0.0 < self.approach_speed_m_s <= 2.0):
            raise ConfigError(
                f"engagement approach speed {self.approach_speed_m_s} m/s must be in (0, 2]"
            )
        if not (0.0 < self.approach_rate_rad_s <= 10.0):
            raise ConfigError(
                f"engagement approach rate {self.approach_rate_rad_s} rad/s must be in (0, 10]"
            )
        if not (0.0 < self.ramp_s <= 10.0):
            raise ConfigError(f"engagement ramp {self.ramp_s} s must be in (0, 10]")
        if not (0.0 < self.fade_s <= 10.0):
            raise ConfigError(f"engagement fade {self.fade_s} s must be in (0, 10]")


HOLD_REASONS = ("peer_stale", "peer_not_ready")
"""Why a site holds: the peer fell silent, or the peer reports it is not ready."""


class Engagement:
    """The coupling state machine of one site (see the module docstring).

    Call :meth:`update` once per tick with the peer's freshness, what the peer reports
    and the current end-effector position; then :meth:`target` blends the mapped target.
    :attr:`ready` is what this site reports to the peer.
    """

    def __init__(self, config: EngagementConfig | None = None) -> None:
        self.config = config or EngagementConfig()
        self.phase = Phase.WAITING
        self.hold_position = np.zeros(3)
        self.events: list[str] = []
        self._since_s = 0.0
        self._ramp_from = np.zeros(3)
        self._ramp_s = self.config.ramp_s
        self._ramp_tau = 0.0
        self._ramp_t = 0.0
        self._fade_from = 1.0
        self.gain_scale = 0.0
        self.blend = 0.0
        self.blend_rate = 0.0
        self.holds = 0
        self.hold_reasons = dict.fromkeys(HOLD_REASONS, 0)
        self.ready = False
        self.enabled = True
        self.settled = True
        self.coupled = False
        """Whether the peer's mapped state drives this site now (ENGAGING or ENGAGED).

        An attribute kept by :meth:`_enter` (the one place the phase changes), not a
        property: the tick and the sites read it several times a tick, and each Python
        3.11 look-up of an enum member (``Phase.ENGAGED``) costs about 0.1 µs.
        """
        self._started = False

    def update(
        self,
        time_s: float,
        peer_fresh: bool,
        position_m: Vec3,
        peer_ready: bool = True,
        peer_coupled: bool = True,
    ) -> Phase:
        """Advance the machine at ``time_s`` [s].

        Args:
            time_s: Now [s].
            peer_fresh: The peer's stream is fresh (and this site could map it).
            position_m: The current end-effector position [m].
            peer_ready: The peer reports ``ready`` (it sees us and may couple).
            peer_coupled: The peer reports ``engaged`` (it is engaging or engaged).
        """
        cfg = self.config
        if not self._started:
            self._started = True
            self.hold_position = position_m.copy()
        if not self.enabled:
            self.ready = False
            if self.phase is not Phase.WAITING:
                self._enter(Phase.WAITING, time_s, position_m, "disengaged")
            self.blend, self.gain_scale = 0.0, 0.0
            return self.phase
        coupled = self.coupled  # at the start of this update: ENGAGING or ENGAGED
        self.ready = peer_fresh
        if not coupled and not self.settled:
            self.ready = False  # not at rest yet (braking): neither engage nor invite the peer
        both = self.ready and peer_ready
        if not coupled and both:
            self._ramp_from = position_m.copy()
            self._ramp_s = cfg.ramp_s
            self._ramp_tau = 0.0
            self._ramp_t = time_s
            self._fade_from = self.gain_scale
            self._enter(Phase.ENGAGING, time_s, position_m, "peer fresh and ready")
        elif coupled and not both:
            reason = "peer_stale" if not peer_fresh else "peer_not_ready"
            self.holds += 1
            self.hold_reasons[reason] += 1
            self._fade_from = self.gain_scale
            why = "peer stale" if not peer_fresh else "peer not ready"
            self._enter(Phase.HOLDING, time_s, position_m, why)
        elapsed = time_s - self._since_s
        self.blend_rate = 0.0
        phase = self.phase
        if phase is Phase.ENGAGED:  # the common case first (one enum look-up a tick)
            self.blend, self.gain_scale = 1.0, 1.0
        elif phase is Phase.ENGAGING:
            # τ advances at 1/T with T sized by target() to the current distance, so the
            # blend's speed ṡ·d stays bounded while the target moves away (an operator
            # walking off during the ramp) and s stays continuous.
            self._ramp_tau += (time_s - self._ramp_t) / self._ramp_s
            self._ramp_t = time_s
            s, ds = min_jerk(self._ramp_tau)
            self.blend = s
            self.blend_rate = ds / self._ramp_s if s < 1.0 else 0.0
            self.gain_scale = self._fade_from + (1.0 - self._fade_from) * self.blend
            if self.blend >= 1.0 and peer_coupled:
                self._enter(Phase.ENGAGED, time_s, position_m, "ramp done, peer coupled")
        elif phase is Phase.HOLDING:
            self.blend = 0.0
            self.gain_scale = self._fade_from * (1.0 - min_jerk(elapsed / cfg.fade_s)[0])
        else:
            self.blend, self.gain_scale = 0.0, 0.0
        return self.phase

    @property
    def ramp_s(self) -> float:
        """Duration of the current (or last) engagement ramp [s]."""
        return self._ramp_s

    @property
    def force_scale(self) -> float:
        """Scale of the operator's coupling spring: s² while engaging, 1 once engaged."""
        if self.phase is Phase.ENGAGED:
            return 1.0
        if self.phase is Phase.ENGAGING:
            return self.blend * self.blend
        return 0.0

    @property
    def ramp_from(self) -> Vec3:
        """The position the current (or last) ramp started from [m] (read-only view)."""
        view = self._ramp_from.view()
        view.flags.writeable = False
        return view

    def target(
        self,
        mapped_position_m: Vec3,
        out: Vec3,
        *,
        distance_m: float = 0.0,
        angle_rad: float = 0.0,
    ) -> Vec3:
        """Blend the mapped target: hold pose + s · (mapped − ramp start), into ``out``.

        Every call while engaging sizes the ramp (see the module docstring) to the larger
        of the distance to ``mapped_position_m`` and ``distance_m`` [m], and to
        ``angle_rad``: the next tick's progress uses it.
        """
        if self.phase is Phase.ENGAGED:
            out[:] = mapped_position_m
        elif self.phase is Phase.ENGAGING:
            np.subtract(mapped_position_m, self._ramp_from, out=out)
            d = max(float(np.sqrt(out @ out)), distance_m)
            cfg = self.config
            self._ramp_s = max(
                cfg.ramp_s,
                1.875 * d / cfg.approach_speed_m_s,
                1.875 * abs(angle_rad) / cfg.approach_rate_rad_s,
            )
            out *= self.blend
            out += self._ramp_from
        else:
            out[:] = self.hold_position
        return out

    def _enter(self, phase: Phase, time_s: float, position_m: Vec3, why: str) -> None:
        self.phase = phase
        self.coupled = phase is Phase.ENGAGING or phase is Phase.ENGAGED
        self._since_s = time_s
        if phase in (Phase.HOLDING, Phase.WAITING):
            self.hold_position = position_m.copy()
        self.events.append(why)


Quat = tuple[float, float, float, float]


def rotvec_between(q0_wxyz: Quat, q1_wxyz: Quat) -> tuple[float, float, float]:
    """Rotation vector r (world frame) with exp(r) R0 = R1, the shorter way [rad] (3,)."""
    w0, x0, y0, z0 = q0_wxyz
    w1, x1, y1, z1 = q1_wxyz
    # q = q1 ⊗ conj(q0)
    w = w1 * w0 + x1 * x0 + y1 * y0 + z1 * z0
    x = -w1 * x0 + x1 * w0 - y1 * z0 + z1 * y0
    y = -w1 * y0 + x1 * z0 + y1 * w0 - z1 * x0
    z = -w1 * z0 - x1 * y0 + y1 * x0 + z1 * w0
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(n, w) / n
    return (k * x, k * y, k * z)


def rotated(rotvec: tuple[float, float, float], scale: float, q0_wxyz: Quat) -> Quat:
    """exp(scale · rotvec) ⊗ q0: q0 turned by ``scale`` times ``rotvec`` (world frame)."""
    rx, ry, rz = rotvec
    n = math.sqrt(rx * rx + ry * ry + rz * rz)
    half = 0.5 * scale * n
    if abs(half) < 1e-12:
        return q0_wxyz
    k = math.sin(half) / n
    a, b, c, d = math.cos(half), k * rx, k * ry, k * rz
    w0, x0, y0, z0 = q0_wxyz
    return (
        a * w0 - b * x0 - c * y0 - d * z0,
        a * x0 + b * w0 + c * z0 - d * y0,
        a * y0 - b * z0 + c * w0 + d * x0,
        a * z0 + b * y0 - c * x0 + d * w0,
    )
