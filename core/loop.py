"""The paced loop that runs a site: ticks at the configured rate, and its timing figures.

The tick comes from a :class:`telemap.rate.TickSource` (:func:`telemap.core.clock.tick_source`):
the wall clock at ``--rate`` for the simulator, the robot's own clock for a real Franka,
or, with ``--clock lockstep``, :class:`telemap.core.clock.LockstepClock` (control ticks in
step with the peer; the tick's time is ``k × period``). A lockstep peer that stops
answering ends the loop with the reason (``stopped_by: "lockstep_timeout"``), never a hang;
one that stops in order ends it once its last messages are delivered (``"peer_stopped"``).
A backend with a ``fault`` attribute (a real robot's reflex) puts the site on hold: the
loop logs the reason as an event, and when the operator has recovered the robot the
controller restarts from g + c (no torque step).
"""

from __future__ import annotations

import gc
from collections.abc import Callable
from typing import Any

import numpy as np

from telemap.core.clock import LockstepClock, tick_source
from telemap.core.histogram import LogHistogram
from telemap.core.late_ticks import LateTickCauses
from telemap.core.options import log, monotonic_ns
from telemap.core.tick import SiteCore
from telemap.errors import TelemapError
from telemap.rate import tighten_timer_slack
from telemap.realtime import enter_realtime, leave_realtime, pin_to_cpu
from telemap.signals import StopFlag

WARMUP_S = 3.0
"""Start of the steady-state timing figures [s of loop time]."""
LOCKSTEP_START_TIMEOUT_S = 60.0
"""In lockstep, how long [s] a site waits for its peer's subscriber before tick 0 (at least
its ``--lockstep-timeout``, which bounds each later tick's wait): a peer process started
beside it may take longer than that to import its libraries on a loaded machine (more
than 10 s was seen, an experiment trial's local on 2 cores beside another trial and a
soak), and the run then failed without a tick."""


LOCKSTEP_STOPS = {"lockstep_timeout": "lockstep_timeout", "too_large": "lockstep_frame_too_large"}
"""A lockstep error's reason -> the loop's ``stopped_by``: the peer's frame did not come in
time, or this site's frame would not fit its transport (nothing sent)."""


def freeze_startup_objects() -> int:
    """Collect once, then move every object alive now out of the collector's reach.

    A site's start-up leaves about 55 000 tracked objects (modules, models, scenes) that
    live as long as the process. A full collection walks them all: 27–50 ms on this
    project's VM, long enough for the peer's watchdog (50 ms) to see a silence, whenever
    Python decides to run one. Frozen (``gc.freeze``), they are never walked again: a full
    collection then costs about 10 µs (``gc.collect()`` timed before and after). The loop
    itself makes few cycles, so the collector stays on for them.

    Returns:
        The number of frozen objects (in the summary's ``timing.gc_frozen_objects``).
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def warm_up_blas() -> None:
    """Have numpy's BLAS set up its work buffer now, in the loop's thread, not in a tick.

    OpenBLAS maps a 32 MB buffer at a thread's first matrix product. Under ``mlockall``
    (``--realtime``) the kernel fills and locks it at once: the first 3x3 product then took
    16 ms in a bare process, and 14-88 ms in the local site's tick that first ran the
    operator's hand (``robot.operator_hand``: right after engaging), which the remote saw
    as a 50 ms silence and held (one 10-minute soak). Done before :func:`enter_realtime`, the
    buffer is mapped before the memory is locked, and locked with the rest at start.
    """
    a = np.eye(3)
    a.dot(a)


def run_loop(
    core: SiteCore, stop: StopFlag, on_tick: Callable[[int], bool] | None = None
) -> dict[str, Any]:
    """Pace ``core.tick`` at the configured rate until stopped or the duration is over.

    Args:
        core: The site.
        stop: Set by a signal handler.
        on_tick: Called after every tick with the tick count (e.g. to draw a viewer);
            returning False stops the loop.
    """
    opts = core.opts
    tighten_timer_slack()
    if opts.cpu is not None:
        pin_to_cpu(opts.cpu)  # before SCHED_FIFO: the loop never runs on another core
    warm_up_blas()
    realtime = enter_realtime() if opts.realtime else None
    if realtime is not None and (warning := realtime.warning()) is not None:
        log(opts.site, f"warning: {warning}")
    lockstep = LockstepClock(core.link, lambda: stop.stop) if opts.clock == "lockstep" else None
    clock = lockstep if lockstep is not None else tick_source(core.robot, opts.rate_hz)
    now_ns = lockstep.now_ns if lockstep is not None else monotonic_ns
    has_faults = hasattr(core.robot, "fault")
    fault: str | None = None
    max_ticks = None if opts.duration_s is None else round(opts.duration_s * opts.rate_hz)
    # constant memory however long the session (a sample store grew 24 kB/s)
    work, jitter, periods, jitter_after_warmup = (LogHistogram() for _ in range(4))
    late_after_warmup = longest_after_warmup = 0
    nominal_ms = 1e3 / opts.rate_hz
    period_ns = round(1e9 / opts.rate_hz)
    warmup = round(WARMUP_S * opts.rate_hz)
    streak = longest = 0
    stopped_by = None
    causes = LateTickCauses()
    # A lockstep tick has no deadline (its slack is 0): none is ever late, so the causes'
    # two getrusage a tick (for the late ones) would measure nothing.
    track_causes = lockstep is None
    frozen = freeze_startup_objects()
    wait_ns = 0
    if lockstep is not None:
        start_s = max(opts.lockstep_timeout_s, LOCKSTEP_START_TIMEOUT_S)
        if not lockstep.start(start_s):
            stopped_by = "signal" if stop.stop else "lockstep_timeout"
            core.event(f"lockstep: the peer did not subscribe within {start_s:g} s")
    loop_start_ns = monotonic_ns()
    # the loop's own share of the lockstep's blocked time (tick 0's, in start(), is not)
    blocked_start_ns = 0 if lockstep is None else lockstep.blocked_ns
    while stopped_by is None and not stop.stop and (max_ticks is None or core.ticks < max_ticks):
        t0 = monotonic_ns()
        if track_causes:
            causes.tick_started(t0)
        try:
            core.tick(now_ns())
            work.add((monotonic_ns() - t0) * 1e-6)
            if on_tick is not None and not on_tick(core.ticks):
                break
            if track_causes:
                causes.tick_ended()
            t1 = monotonic_ns()
            timing = clock.wait()
            wait_ns += monotonic_ns() - t1
        except TelemapError as exc:
            # the lockstep's ends, wherever a frame is sent or awaited (the tick closes its
            # own; the clock closes one the tick did not, and flushes before a wait)
            stopped_by = LOCKSTEP_STOPS.get(getattr(exc, "reason", None) or "")
            if lockstep is None or stopped_by is None:
                raise
            core.event(str(exc), "ERROR")
            break
        if lockstep is not None and lockstep.peer_finished:
            core.event(f"lockstep: the peer {core.peer} stopped; stopping at tick {core.ticks}")
            stopped_by = "peer_stopped"
            break
        if has_faults and core.robot.fault != fault:
            fault = _on_fault(core, fault, core.robot.fault)
        core.slack_ms = timing.slack_ns * 1e-6
        period_ms = timing.period_ns * 1e-6
        periods.add(period_ms)
        jitter.add(abs(period_ms - nominal_ms))
        streak = streak + 1 if timing.slack_ns < 0 else 0
        longest = max(longest, streak)
        if core.ticks > warmup:
            jitter_after_warmup.add(abs(period_ms - nominal_ms))
            if timing.slack_ns < 0:
                late_after_warmup += 1
                causes.late(monotonic_ns(), period_ns)
                longest_after_warmup = max(longest_after_warmup, streak)
    loop_ns = monotonic_ns() - loop_start_ns
    if realtime is not None:
        leave_realtime()  # teardown (flushing, closing) need not preempt anybody
    timing_summary = {
        "rate_hz": opts.rate_hz,
        "realtime": None if realtime is None else realtime.as_dict(),
        "cpu": opts.cpu,
        "gc_frozen_objects": frozen,
        "period_ms": periods.summary(),
        "work_ms": work.summary(),
        "jitter_ms": jitter.summary(),
        # Steady state: without the first seconds, while the peer process starts up
        # (on a shared 2-core machine its imports take the CPU from this loop).
        "warmup_s": WARMUP_S,
        "jitter_ms_after_warmup": jitter_after_warmup.summary(),
        "overruns_after_warmup": late_after_warmup,
        # why (telemap.core.late_ticks): the work, a wait, another task, or the machine
        "overrun_causes_after_warmup": dict(causes.counts),
        # when: bursts of late ticks, seconds from the first tick (core.late_ticks)
        "late_bursts_after_warmup": causes.bursts,
        "late_bursts_dropped": causes.bursts_dropped,
        "longest_overrun_streak": longest,
        "longest_overrun_streak_after_warmup": longest_after_warmup,
        "overruns": clock.overruns,
        "stopped_by": stopped_by or ("signal" if stop.stop else "duration"),
        "clock": opts.clock,
        "phases_ms": _phases_ms(
            core,
            wait_ns,
            loop_ns,
            wait_ns if lockstep is None else lockstep.blocked_ns - blocked_start_ns,
        ),
    }
    if lockstep is not None:
        timing_summary["lockstep"] = lockstep.summary()
    return timing_summary


def _phases_ms(core: SiteCore, wait_ns: int, loop_ns: int, blocked_ns: int) -> dict[str, float]:
    """Where a tick's wall time went (``wait_ns``: in the clock's waits, ``blocked_ns`` of
    it blocked): mean [ms] per tick of the tick's parts
    (:data:`telemap.core.site_base.TICK_PHASES`), the lockstep clock's own work (``deliver``:
    flushing this site's unsent ticks, delivering the peer's messages due; 0 in real time),
    the clock's ``wait`` (blocked: in lockstep for the peer's frame, in real time for the
    next period) and the ``rest`` of the loop (its figures, ``on_tick``); they add up to
    ``loop`` (the loop's wall time over its ticks)."""
    n = max(core.ticks, 1)
    out = core.phase_means_ms()
    out["deliver"] = (wait_ns - blocked_ns) * 1e-6 / n
    out["wait"] = blocked_ns * 1e-6 / n
    out["rest"] = max(loop_ns * 1e-6 / n - sum(out.values()), 0.0)
    out["loop"] = loop_ns * 1e-6 / n
    return out


def _on_fault(core: SiteCore, before: str | None, now: str | None) -> str | None:
    """The robot stopped (hold, with the reason) or was recovered (restart from g + c)."""
    if now is not None:
        core.event(f"robot fault, holding: {now}", "WARN")
    else:
        core.ctl.reset()
        core.event(f"robot recovered after: {before}; the controller restarts from g + c")
    return now
