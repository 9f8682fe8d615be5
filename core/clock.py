"""The loop's side of the clock seam: which :class:`telemap.rate.TickSource` paces a site.

One rule: a backend whose ``clock`` attribute is a tick source paces the loop itself (a real
Franka: libfranka's ``readOnce`` blocks until the robot's next 1 kHz packet); a backend
whose ``clock`` is None (the MuJoCo simulator, which has no time of its own) is paced by the
wall clock at ``--rate``. Either way the loop calls ``wait()`` once after every tick.
"""

from __future__ import annotations

from typing import Any

from telemap.rate import LoopTiming, RateLimiter, TickSource

__all__ = ["WallClock", "tick_source"]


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


def tick_source(robot: Any, rate_hz: float) -> TickSource:
    """The robot's own clock if it has one (``robot.clock`` not None), else the wall clock."""
    clock = getattr(robot, "clock", None)
    if clock is None:
        return WallClock(rate_hz)
    if not isinstance(clock, TickSource):
        raise TypeError(f"{type(robot).__name__}.clock must be a TickSource or None")
    return clock
