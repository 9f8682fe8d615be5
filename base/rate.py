"""Loop pacing on a monotonic clock, in the manner of *loop-rate-limiters*.

:class:`RateLimiter` has one verb, :meth:`RateLimiter.sleep`: it waits until the next tick
of a fixed-rate schedule. When the loop is late it re-anchors the schedule from now instead
of bursting to catch up (a late control loop must not run several ticks back to back), and
counts the overrun. It measures the loop period, the slack (time left before the deadline
when the work of a tick was done) and overruns, for recording.

Waiting is a coarse ``time.sleep`` to about ``spin_s`` before the deadline, then a short
spin on ``time.perf_counter_ns``. Linux sleeps overshoot by the thread's timer slack
(50 µs by default); :func:`tighten_timer_slack` brings that down to 1 µs, so the spin
can stay short — a spin holds a core and the GIL, which the other site and the Zenoh
callbacks need on a 2-core machine.

Why not the *loop-rate-limiters* package itself (1.2.0): its ``sleep()`` re-anchors the
next tick from the clock *after* every sleep (``next_tick = perf_counter() + period``),
not only when late, so each sleep's overshoot is added to the period, and it sleeps with
``time.sleep`` alone (no spin finish). Measured on the 2-core development machine, a bare
loop paced by it at 1000 Hz ran 867 ticks in one second (894 with the timer slack
tightened), against 979–984 with this class. It also keeps no overrun count nor the
measured period, and its schedule is private (name-mangled), so neither can be added
around it without reaching into it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from telemap.errors import ConfigError


@dataclass(frozen=True)
class LoopTiming:
    """What the last tick measured.

    Attributes:
        period_ns: Time between the starts of the last two ticks [ns].
        slack_ns: Time that was left before the deadline when ``sleep`` was called [ns];
            negative when the tick overran.
        overruns: Ticks so far whose work did not fit in the period.
        ticks: Ticks so far.
    """

    period_ns: int
    slack_ns: int
    overruns: int
    ticks: int


@runtime_checkable
class TickSource(Protocol):
    """Where a paced loop takes its tick from: one verb, :meth:`wait`.

    The default is the wall clock (:class:`RateLimiter` behind
    :class:`telemap.core.clock.WallClock`); a robot with a clock of its own (libfranka's
    ``readOnce`` returns at the robot's 1 kHz packets) is another; a lockstep clock would be
    a third. The loop calls :meth:`wait` once after every tick.

    """

    @property
    def overruns(self) -> int:
        """Ticks so far whose work did not fit in the period."""
        ...

    def wait(self) -> LoopTiming:
        """Block until the next tick; return what the tick that just ended measured."""
        ...


class RateLimiter:
    """Pace a loop at ``frequency_hz`` on the monotonic clock.

    Args:
        frequency_hz: Loop rate in [Hz].
        spin_s: How long before a deadline to stop sleeping and spin, in [s].
    """

    def __init__(self, frequency_hz: float, *, spin_s: float = 6e-5) -> None:
        if not (frequency_hz > 0.0) or frequency_hz > 1e5:
            raise ConfigError(f"loop rate must be in (0, 100000] Hz, got {frequency_hz!r}")
        self.frequency_hz = float(frequency_hz)
        self.period_ns = round(1e9 / frequency_hz)
        self._spin_ns = max(0, round(spin_s * 1e9))
        self._next_ns = time.perf_counter_ns() + self.period_ns
        self._last_start_ns = time.perf_counter_ns()
        self.ticks = 0
        self.overruns = 0
        self.last = LoopTiming(self.period_ns, self.period_ns, 0, 0)

    @property
    def dt_s(self) -> float:
        """The loop period in [s]."""
        return self.period_ns * 1e-9

    def sleep(self) -> LoopTiming:
        """Wait for the next tick; re-anchor from now when late. Returns the tick's timing."""
        now = time.perf_counter_ns()
        slack = self._next_ns - now
        if slack < 0:
            # Late: count it and re-anchor so the next tick is one full period from now.
            self.overruns += 1
            self._next_ns = now + self.period_ns
        else:
            coarse = slack - self._spin_ns
            if coarse > 0:
                time.sleep(coarse * 1e-9)
            while time.perf_counter_ns() < self._next_ns:
                pass
            self._next_ns += self.period_ns
        start = time.perf_counter_ns()
        period = start - self._last_start_ns
        self._last_start_ns = start
        self.ticks += 1
        self.last = LoopTiming(period, slack, self.overruns, self.ticks)
        return self.last


def tighten_timer_slack(slack_ns: int = 1000) -> bool:
    """Set this thread's timer slack (Linux ``PR_SET_TIMERSLACK``); False where unsupported."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(29, ctypes.c_ulong(slack_ns), 0, 0, 0)) == 0  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        return False
