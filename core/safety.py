"""Peer watchdog and coupling engagement: when the peer falls silent, hold; re-engage smoothly.

Both are pure state machines driven by the caller's monotonic clock, so they are tested
without processes or networks.

The watchdog judges freshness by the **receiver's** monotonic clock and the peer's
sequence numbers: a sample counts as new only when its sequence number grows, and the peer
is stale when no new sample arrived for ``timeout_ns``. Zenoh's session lease takes about
a second to notice a frozen peer, and the sender's clock need not agree with ours, so
neither is used here.

The engagement machine turns freshness into what the controller tracks::

    WAITING ──peer fresh──▶ ENGAGING ──ramp done──▶ ENGAGED
       ▲                        │  ▲                    │
       └──── disengage ─────────┘  └──peer fresh── HOLDING ◀──peer stale──┘

- ENGAGING ramps the target from the pose held at the start of the ramp to the mapped
  peer target, with a minimum-jerk blend ``s(t) = 10τ³ − 15τ⁴ + 6τ⁵``, τ = t / ramp, so
  engaging (the first time, or after a hold) never steps the target.
- HOLDING keeps the pose held when the peer went stale (the remote robot stays put with
  damping), and scales the coupling gains by a fade that goes to zero over ``fade_s``
  (the local side: the operator stops feeling a stale peer).
"""

from __future__ import annotations

import enum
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
    """Freshness of the peer's stream on the receiver's clock.

    Args:
        timeout_ns: Gap without a new sample after which the peer is stale [ns].
    """

    def __init__(self, timeout_ns: int) -> None:
        if timeout_ns <= 0:
            raise ConfigError(f"watchdog timeout must be positive, got {timeout_ns} ns")
        self.timeout_ns = int(timeout_ns)
        self.last_seq = -1
        self.last_new_ns: int | None = None
        self.stale_events = 0
        self._fresh = False

    def observe(self, seq: int, receive_ns: int) -> bool:
        """Note a sample; returns True when it is new (its sequence number grew)."""
        if seq <= self.last_seq:
            return False
        self.last_seq = seq
        self.last_new_ns = receive_ns
        return True

    def fresh(self, now_ns: int) -> bool:
        """Whether the peer sent a new sample within the timeout, judged at ``now_ns``."""
        fresh = self.last_new_ns is not None and now_ns - self.last_new_ns <= self.timeout_ns
        if self._fresh and not fresh:
            self.stale_events += 1
        self._fresh = fresh
        return fresh

    def gap_ns(self, now_ns: int) -> int | None:
        """Time since the last new sample [ns], None before the first one."""
        return None if self.last_new_ns is None else now_ns - self.last_new_ns


@dataclass(frozen=True)
class EngagementConfig:
    """Timing of engagement.

    Attributes:
        ramp_s: Duration of the blend from the held pose to the mapped target [s].
        fade_s: Duration of the coupling fade-out while holding [s].
    """

    ramp_s: float = 0.5
    fade_s: float = 0.1

    def __post_init__(self) -> None:
        if not (0.0 < self.ramp_s <= 10.0):
            raise ConfigError(f"engagement ramp {self.ramp_s} s must be in (0, 10]")
        if not (0.0 < self.fade_s <= 10.0):
            raise ConfigError(f"engagement fade {self.fade_s} s must be in (0, 10]")


class Engagement:
    """The coupling state machine of one site (see the module docstring).

    Call :meth:`update` once per tick with the peer's freshness and the current
    end-effector position; then :meth:`target` blends the mapped target.
    """

    def __init__(self, config: EngagementConfig | None = None) -> None:
        self.config = config or EngagementConfig()
        self.phase = Phase.WAITING
        self.hold_position = np.zeros(3)
        self.events: list[str] = []
        self._since_s = 0.0
        self._ramp_from = np.zeros(3)
        self._fade_from = 1.0
        self.gain_scale = 0.0
        self.blend = 0.0
        self.holds = 0
        self.enabled = True
        self._started = False

    def update(self, time_s: float, peer_fresh: bool, position_m: Vec3) -> Phase:
        """Advance the machine at ``time_s`` [s]; ``position_m`` is the current EE position."""
        cfg = self.config
        if not self._started:
            self._started = True
            self.hold_position = position_m.copy()
        phase = self.phase
        if not self.enabled:
            if phase is not Phase.WAITING:
                self._enter(Phase.WAITING, time_s, position_m, "disengaged")
            self.blend, self.gain_scale = 0.0, 0.0
            return self.phase
        if phase in (Phase.WAITING, Phase.HOLDING) and peer_fresh:
            self._ramp_from = position_m.copy()
            self._fade_from = self.gain_scale
            self._enter(Phase.ENGAGING, time_s, position_m, "peer fresh: engaging")
        elif phase in (Phase.ENGAGING, Phase.ENGAGED) and not peer_fresh:
            self.holds += 1
            self._fade_from = self.gain_scale
            self._enter(Phase.HOLDING, time_s, position_m, "peer stale: holding")
        elapsed = time_s - self._since_s
        if self.phase is Phase.ENGAGING:
            self.blend = min_jerk(elapsed / cfg.ramp_s)[0]
            self.gain_scale = self._fade_from + (1.0 - self._fade_from) * self.blend
            if self.blend >= 1.0:
                self._enter(Phase.ENGAGED, time_s, position_m, "engaged")
        elif self.phase is Phase.ENGAGED:
            self.blend, self.gain_scale = 1.0, 1.0
        elif self.phase is Phase.HOLDING:
            self.blend = 0.0
            self.gain_scale = self._fade_from * (1.0 - min_jerk(elapsed / cfg.fade_s)[0])
        else:
            self.blend, self.gain_scale = 0.0, 0.0
        return self.phase

    def target(self, mapped_position_m: Vec3, out: Vec3) -> Vec3:
        """Blend the mapped target: hold pose + s · (mapped − ramp start), into ``out``."""
        if self.phase is Phase.ENGAGED:
            out[:] = mapped_position_m
        elif self.phase is Phase.ENGAGING:
            np.subtract(mapped_position_m, self._ramp_from, out=out)
            out *= self.blend
            out += self._ramp_from
        else:
            out[:] = self.hold_position
        return out

    @property
    def coupled(self) -> bool:
        """Whether the peer's mapped state drives this site now."""
        return self.phase in (Phase.ENGAGING, Phase.ENGAGED)

    def _enter(self, phase: Phase, time_s: float, position_m: Vec3, why: str) -> None:
        self.phase = phase
        self._since_s = time_s
        if phase in (Phase.HOLDING, Phase.WAITING):
            self.hold_position = position_m.copy()
        self.events.append(why)
