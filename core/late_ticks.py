"""Why a tick was late: a late wake-up, its own work on the CPU, a wait, another task, or
the machine.

A late tick (its work ended past the next deadline) has one of six causes, told apart by
its work's duration and the loop thread's own resource usage over the work and over the
wait before it (``getrusage(RUSAGE_THREAD)``: CPU time, voluntary and involuntary context
switches):

- ``woke_late``: the work alone fits in a period; the tick started late because the
  loop's sleep before it ended late (the timer, the scheduler, or the host).
- ``woke_blocked``: the same, but waking from that sleep the thread blocked again (more
  than the sleep's own voluntary switch): it waited for the GIL, held by another thread of
  the site, or for a lock.
- ``waited``: the work took longer than a period and the thread blocked during it (a
  voluntary switch): a lock, the GIL held by another thread of the site, I/O.
- ``preempted``: the scheduler ran another task on its CPU (an involuntary switch).
- ``on_cpu``: no switch, and the thread was on the CPU for most of the work
  (≥ :data:`ON_CPU_SHARE`): the work itself took that long — the code, or a CPU made
  slower from outside (on a VM, the host's other guests).
- ``off_cpu_unseen``: no switch, yet the thread was off the CPU for most of the work: the
  guest's scheduler never took the CPU away, so the virtual CPU itself was not running
  (the hypervisor descheduled it).

On this project's 2-core VM, in ``--realtime`` runs, the long ticks were ``on_cpu`` or
``off_cpu_unseen`` and came in bursts of 0.1–0.3 s that hit both sites' processes at the
same moment, with ``mj_step`` alone taking 1–3 ms instead of 60 µs: the machine, not the
site (``benchmarks/bench_soak.py`` prints the split).

When: late ticks less than :data:`BURST_GAP_S` apart form a burst; the first
:data:`MAX_BURSTS` bursts are kept with their start and end (seconds from the loop's
first tick), their ticks and causes (:attr:`LateTickCauses.bursts`), so that a soak's
late ticks can be set beside what else happened then (a recording's file block, another
process, the host).

Cost: two ``getrusage`` a tick (about 1.4 µs each here), and one more for a late tick.
"""

from __future__ import annotations

import resource
from collections.abc import Callable
from typing import Any

__all__ = ["BURST_GAP_S", "CAUSES", "MAX_BURSTS", "ON_CPU_SHARE", "LateTickCauses"]

CAUSES = ("woke_late", "woke_blocked", "on_cpu", "waited", "preempted", "off_cpu_unseen")
"""The causes a late tick is counted under (see the module docstring)."""
ON_CPU_SHARE = 0.75
"""A switch-free late tick is ``on_cpu`` when the thread ran for at least this share of it."""
BURST_GAP_S = 0.1
"""Late ticks less than this apart [s] are one burst."""
MAX_BURSTS = 200
"""Bursts kept with their times (later ones are only counted: constant memory)."""


def _thread_usage() -> resource.struct_rusage:
    return resource.getrusage(resource.RUSAGE_THREAD)


class LateTickCauses:
    """Counts of the late ticks by cause (see the module docstring).

    From the loop thread: :meth:`tick_started` at the start of every tick's work,
    :meth:`tick_ended` at its end (before the wait for the next tick), and :meth:`late`
    right after a late tick's wait (a late tick does not sleep, so that is its end).

    Args:
        usage: This thread's resource usage (``getrusage(RUSAGE_THREAD)`` by default; a
            test gives its own).
    """

    __slots__ = (
        "_end_nvcsw", "_start", "_t0", "_usage", "_wake_nvcsw", "bursts", "bursts_dropped",
        "counts",
    )  # fmt: skip

    def __init__(self, usage: Callable[[], Any] = _thread_usage) -> None:
        self._usage = usage
        self._start: tuple[int, float, int, int] | None = None
        self._end_nvcsw: int | None = None
        self._wake_nvcsw = 0
        self._t0: int | None = None
        self.counts = dict.fromkeys(CAUSES, 0)
        self.bursts: list[dict[str, Any]] = []
        """``start_s``, ``end_s`` (from the first tick), ``ticks`` and ``causes`` of each of
        the first :data:`MAX_BURSTS` bursts of late ticks."""
        self.bursts_dropped = 0
        """Late ticks of the bursts after those (counted, not kept)."""

    def tick_started(self, now_ns: int) -> None:
        """A tick's work starts at ``now_ns`` (monotonic)."""
        r = self._usage()
        if self._t0 is None:
            self._t0 = now_ns
        self._start = (now_ns, r.ru_utime + r.ru_stime, r.ru_nvcsw, r.ru_nivcsw)
        end = self._end_nvcsw
        self._wake_nvcsw = 0 if end is None else r.ru_nvcsw - end

    def tick_ended(self) -> None:
        """A tick's work ends; the wait for the next tick follows."""
        self._end_nvcsw = self._usage().ru_nvcsw

    def late(self, now_ns: int, period_ns: int) -> str:
        """The tick started at the last :meth:`tick_started` was late; count it and return
        its cause (``period_ns``: the loop's nominal period)."""
        start = self._start
        if start is None:  # no tick started: nothing measured its work
            cause = "woke_late"
        else:
            r = self._usage()
            cause = self.classify(
                (now_ns - start[0]) * 1e-9, period_ns * 1e-9,
                r.ru_utime + r.ru_stime - start[1], r.ru_nvcsw - start[2],
                r.ru_nivcsw - start[3], self._wake_nvcsw,
            )  # fmt: skip
        self.counts[cause] += 1
        self._when(now_ns, cause)
        return cause

    def _when(self, now_ns: int, cause: str) -> None:
        t = 0.0 if self._t0 is None else round((now_ns - self._t0) * 1e-9, 4)
        bursts = self.bursts
        last = bursts[-1] if bursts else None
        if last is not None and not self.bursts_dropped and t - last["end_s"] < BURST_GAP_S:
            last["end_s"] = t
            last["ticks"] += 1
            last["causes"][cause] = last["causes"].get(cause, 0) + 1
        elif len(bursts) < MAX_BURSTS:
            bursts.append({"start_s": t, "end_s": t, "ticks": 1, "causes": {cause: 1}})
        else:
            self.bursts_dropped += 1

    @staticmethod
    def classify(
        work_s: float,
        period_s: float,
        cpu_s: float,
        voluntary: int,
        involuntary: int,
        wake_voluntary: int = 1,
    ) -> str:
        """The cause of one late tick from its work's wall and CPU time [s], the period [s],
        the context switches during the work, and the voluntary switches during the wait
        before it (the sleep's own is one)."""
        if work_s <= period_s:
            return "woke_blocked" if wake_voluntary > 1 else "woke_late"
        if voluntary > 0:
            return "waited"
        if involuntary > 0:
            return "preempted"
        return "on_cpu" if cpu_s >= ON_CPU_SHARE * work_s else "off_cpu_unseen"
