"""The loop's side of the clock seam: which :class:`telemap.rate.TickSource` paces a site.

Three sources, one rule for choosing:

- ``--clock lockstep``: :class:`LockstepClock`, control ticks in conservative
  synchronisation with the peer (:mod:`telemap.protocol.lockstep`): tick k starts once
  every peer message due by k is known, and the tick's time is ``k × period``, not the
  wall clock's;
- a backend whose ``clock`` attribute is a tick source paces the loop itself (a real
  Franka: libfranka's ``readOnce`` blocks until the robot's next 1 kHz packet);
- otherwise (the MuJoCo simulator, which has no time of its own) the wall clock at
  ``--rate`` (:class:`WallClock`).

Either way the loop calls ``wait()`` once after every tick and takes the tick's time from
``now_ns()``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from telemap.core.histogram import LogHistogram
from telemap.rate import LoopTiming, RateLimiter, TickSource

__all__ = ["LockstepClock", "WallClock", "tick_source"]


class WallClock:
    """The wall clock as a tick source: :class:`telemap.rate.RateLimiter` at ``rate_hz``.

    Args:
        rate_hz: Loop rate [Hz].
    """

    def __init__(self, rate_hz: float) -> None:
        self._rate = RateLimiter(rate_hz)

    @property
    def overruns(self) -> int:
        """Ticks so far whose work did not fit in the period."""
        return self._rate.overruns

    def wait(self) -> LoopTiming:
        """Sleep until the next tick of the schedule (re-anchored from now when late)."""
        return self._rate.sleep()


class LockstepClock:
    """Control ticks in lockstep with the peer, through a link built with a ``Lockstep``.

    :meth:`wait` closes the tick (publishes its frame) unless the site's tick closed it
    already, once it had sent everything (:meth:`telemap.core.tick.SiteCore.tick` does,
    before its physics step), then blocks until the peer's messages due at the next tick
    are known and delivers them. It never sleeps for time's
    sake: the two sites run as fast as their work and each other allow.

    Args:
        link: The site's :class:`telemap.protocol.Link` (``link.lockstep`` set).
        stopped: True once the site is asked to stop (a signal): a wait gives up then.
    """

    def __init__(self, link: Any, stopped: Callable[[], bool] | None = None) -> None:
        if getattr(link, "lockstep", None) is None:
            raise TypeError("LockstepClock needs a Link built with a Lockstep")
        self._link = link
        self._ls = link.lockstep
        self._stopped = stopped
        self.period_ns = self._ls.period_ns
        self.tick = 0
        self.overruns = 0  # a lockstep tick has no deadline
        self.peer_finished = False
        self._started = False
        self._t_start = 0
        self._last = 0
        self.wait_ms = LogHistogram()

    def start(self, timeout_s: float) -> bool:
        """Tick 0: wait for the peer's subscriber (no frame lost), deliver what is due."""
        if not self._link.wait_matched(timeout_s, self._stopped):
            return False
        self._started = True
        self._t_start = self._last = time.perf_counter_ns()
        return bool(self._link.await_tick(0, self._stopped))

    @property
    def blocked_ns(self) -> int:
        """Wall time [ns] the waits spent blocked for the peer's frame so far (in
        :meth:`wait`, besides delivering the peer's messages and flushing this site's)."""
        return int(self._ls.wait_ns)

    def now_ns(self) -> int:
        """The time of the current tick [ns]: ``tick × period`` (the same in every run)."""
        return self.tick * self.period_ns

    def wait(self) -> LoopTiming:
        """Close this tick, then wait until the next one may be computed."""
        t0 = time.perf_counter_ns()
        if self._ls.tick == self.tick:  # not closed by the site's tick itself (SiteCore.tick)
            self._link.end_tick()
        self.tick += 1
        self._link.await_tick(self.tick, self._stopped)
        self.peer_finished = self._ls.peer_finished(self.tick)
        now = time.perf_counter_ns()
        self.wait_ms.add((now - t0) * 1e-6)
        period, self._last = now - self._last, now
        return LoopTiming(period, 0, 0, self.tick)

    def summary(self) -> dict[str, Any]:
        """Wall-clock figures of the lockstep (not results: they depend on the machine)."""
        wall_s = (self._last - self._t_start) * 1e-9
        sim_s = self.tick * self.period_ns * 1e-9
        return {
            "ticks": self.tick,
            "wall_s": wall_s,
            "speed_x_real_time": sim_s / wall_s if wall_s > 0 else None,
            "wait_ms": self.wait_ms.summary(),
            "waits": self._ls.waits,
            "lookahead_ticks": self._ls.lookahead,
            **self._ls.progress(),
        }


def tick_source(robot: Any, rate_hz: float) -> TickSource:
    """The robot's own clock if it has one (``robot.clock`` not None), else the wall clock."""
    clock = getattr(robot, "clock", None)
    if clock is None:
        return WallClock(rate_hz)
    if not isinstance(clock, TickSource):
        raise TypeError(f"{type(robot).__name__}.clock must be a TickSource or None")
    return clock
