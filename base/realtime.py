"""Realtime scheduling of a control loop, as libfranka's realtime mode asks of its host.

:func:`enter_realtime` puts the calling thread under ``SCHED_FIFO`` at a fixed priority
(``os.sched_setscheduler``) and locks the process's memory (``mlockall(MCL_CURRENT |
MCL_FUTURE)`` through libc), so neither the other processes of the machine (a SCHED_OTHER
task never preempts a SCHED_FIFO one) nor a page fault hold up a tick. Each step needs a
privilege (root, ``CAP_SYS_NICE`` / ``CAP_IPC_LOCK``, or the ``rtprio`` / ``memlock``
limits of ``/etc/security/limits.conf``); where one is refused the loop runs on without it
and the result says why, in one line, for the site to print as a warning.

:func:`pin_to_cpu` pins every thread of the process to one CPU (``--cpu``; the demo with
``--realtime`` puts the local site on one CPU and the remote site on another). Without
it, on this 2-core VM, the two sites' SCHED_FIFO loops meet on one core while a
non-realtime thread of either (Zenoh's receive path, the delay thread) holds its
process's GIL: the loop then waits for a thread that the other loop keeps off the CPU.
Measured back to back (``telemap demo --realtime``, 20 s, 20 ms each way, machine loaded
by other work): p99 period jitter 1.9–2.1 ms and 9–11 % of ticks late unpinned, 0.18–0.33
ms and 0.1–0.4 % pinned.

The process's other threads (Zenoh's runtime, started with the session, which carry the
peer's states to the loop's mailbox) get a higher normal priority (nice
:data:`NETWORK_NICE`), not SCHED_FIFO: on a loaded machine a nice-0 network thread would
wait behind every other process, and the peer's states with it; under SCHED_FIFO Zenoh's
threads used up the kernel's realtime budget (95 % of each second) and every realtime
thread, the loops too, was then throttled for 50 ms each second (measured here).

And it asks the kernel to keep every CPU's wake-up latency at 0 µs while the process lives
(:func:`hold_wakeup_latency`: PM QoS through ``/dev/cpu_dma_latency``, as ``cyclictest``
does), so an idle CPU polls instead of halting. A halted virtual CPU is woken through its
host, and late: on this 2-core VM (``cpuidle`` driver ``haltpoll``) two bare paced loops
(``benchmarks/bench_machine.py``, 2 minutes, two pairs interleaved) woke late 21–44 times
per CPU without it and 6–16 times with it. The request is the open file: the kernel drops
it when the process closes it or ends, however it ends, so a killed site leaves nothing
behind. Its cost is power: the machine's idle CPUs spin while a realtime site runs.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from dataclasses import dataclass

from telemap.errors import ConfigError

DEFAULT_PRIORITY = 80
"""SCHED_FIFO priority of the loop (libfranka's default is 80; 1..99, 99 highest)."""

NETWORK_NICE = -10
"""Nice value of the process's other (Zenoh) threads, and of the router's threads."""

_MCL_CURRENT, _MCL_FUTURE = 1, 2

CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
"""Linux's PM QoS request for the CPUs' wake-up latency (the kernel's ``pm_qos_interface``)."""

_latency_request: int | None = None
"""The open request of this process (a file descriptor), or None."""


@dataclass(frozen=True)
class RealtimeStatus:
    """What :func:`enter_realtime` obtained.

    Attributes:
        fifo_priority: The SCHED_FIFO priority of the loop thread, or None if refused.
        memory_locked: Whether ``mlockall`` succeeded.
        wakeup_latency_us: The CPUs' wake-up latency this process holds them to [µs]
            (:func:`hold_wakeup_latency`), or None if refused.
        problems: One short reason per refused step (empty when everything worked).
    """

    fifo_priority: int | None
    memory_locked: bool
    wakeup_latency_us: int | None = None
    problems: tuple[str, ...] = ()

    @property
    def complete(self) -> bool:
        """Every step worked."""
        return (
            self.fifo_priority is not None
            and self.memory_locked
            and self.wakeup_latency_us is not None
        )

    def warning(self) -> str | None:
        """One line for the log when a step was refused, else None."""
        if not self.problems:
            return None
        return "--realtime: " + "; ".join(self.problems) + " (running on without it)"

    def as_dict(self) -> dict[str, object]:
        """For the site's summary."""
        return {
            "fifo_priority": self.fifo_priority,
            "memory_locked": self.memory_locked,
            "wakeup_latency_us": self.wakeup_latency_us,
            "problems": list(self.problems),
        }


def enter_realtime(
    priority: int | None = DEFAULT_PRIORITY, *, other_threads: int | None = NETWORK_NICE
) -> RealtimeStatus:
    """Make the calling thread SCHED_FIFO at ``priority``, lock all memory and hold the
    CPUs' wake-up latency at 0 µs (:func:`hold_wakeup_latency`).

    Args:
        priority: SCHED_FIFO priority, 1..99, or None to lock memory only.
        other_threads: Nice value of the process's other threads that exist now (all of
            them when ``priority`` is None), or None to leave them alone.

    Returns:
        What worked; never raises for a refused privilege.
    """
    if priority is not None and not 1 <= priority <= 99:
        raise ValueError(f"SCHED_FIFO priority must be in 1..99, got {priority}")
    problems: list[str] = []
    fifo: int | None = None
    if priority is None:
        if other_threads is not None:
            problems += _other_threads_nice(other_threads, include_me=True)
    elif not hasattr(os, "sched_setscheduler"):
        problems.append(f"SCHED_FIFO is not available on {sys.platform}")
    else:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            fifo = priority
            if other_threads is not None:
                problems += _other_threads_nice(other_threads)
        except OSError as exc:
            problems.append(
                f"SCHED_FIFO priority {priority} refused ({exc.strerror}; needs root, "
                "CAP_SYS_NICE or an rtprio limit)"
            )
    locked = False
    if not sys.platform.startswith("linux"):
        problems.append(f"mlockall is not available on {sys.platform}")
    else:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if int(libc.mlockall(_MCL_CURRENT | _MCL_FUTURE)) == 0:
                locked = True
            else:
                err = ctypes.get_errno()
                problems.append(
                    f"mlockall refused ({os.strerror(err)}; needs root, CAP_IPC_LOCK or "
                    "a memlock limit)"
                )
        except (OSError, AttributeError) as exc:
            problems.append(f"mlockall unavailable ({exc})")
    refused = hold_wakeup_latency(0)
    if refused is not None:
        problems.append(refused)
    return RealtimeStatus(fifo, locked, None if refused else 0, tuple(problems))


def hold_wakeup_latency(us: int = 0, device: str = CPU_LATENCY_DEVICE) -> str | None:
    """Ask the kernel to keep every CPU's wake-up latency at most ``us`` microseconds for
    as long as this process lives (or until :func:`release_wakeup_latency`).

    A PM QoS request: ``device`` open, a 32-bit value written to it. The kernel honours the
    smallest of all open requests, and drops this one when the file is closed, which it
    does itself when the process ends, however it ends. One request per process: a second
    call replaces the first.

    Returns:
        None when held, else one short reason (never raises for a refused privilege or a
        missing device).
    """
    global _latency_request
    import struct

    if not 0 <= us <= 2**31 - 1:
        raise ValueError(f"wake-up latency must be in 0..{2**31 - 1} µs, got {us}")
    if not sys.platform.startswith("linux"):
        return f"CPU wake-up latency is Linux's PM QoS, not available on {sys.platform}"
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        hint = "needs root" if isinstance(exc, PermissionError) else "no PM QoS device here"
        return f"CPU wake-up latency {us} µs refused ({device}: {exc.strerror}; {hint})"
    try:
        os.write(fd, struct.pack("=i", us))
    except OSError as exc:
        os.close(fd)
        return f"CPU wake-up latency {us} µs refused ({device}: {exc.strerror})"
    release_wakeup_latency()
    _latency_request = fd
    return None


def release_wakeup_latency() -> None:
    """Drop this process's wake-up latency request, if it holds one."""
    global _latency_request
    if _latency_request is not None:
        with contextlib.suppress(OSError):
            os.close(_latency_request)
        _latency_request = None


def thread_ids() -> list[int]:
    """The native ids of this process's threads now (``[0]``, this thread, off Linux)."""
    try:
        return [int(entry) for entry in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def enter_batch(nice: int) -> None:
    """Put every thread of this process (and those it starts later) under ``SCHED_BATCH``
    at ``nice``: a batch task never preempts a running one when it wakes up. Best effort:
    what the OS refuses is left as it is (a background process, e.g. a recording writer).
    """
    for tid in thread_ids():
        with contextlib.suppress(AttributeError, OSError):
            os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0))
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, tid, nice)


def allowed_cpus() -> set[int]:
    """The CPUs this process may run on (all of them where the OS cannot say)."""
    if hasattr(os, "sched_getaffinity"):
        return set(os.sched_getaffinity(0))
    return set(range(os.cpu_count() or 1))


def check_cpu(cpu: int) -> None:
    """Refuse a ``--cpu`` this process may not run on, naming the ones it may.

    Raises:
        ConfigError: ``cpu`` is not one of :func:`allowed_cpus`, or pinning is not
            available here.
    """
    if not hasattr(os, "sched_setaffinity"):
        raise ConfigError(f"--cpu {cpu}: pinning to a CPU is not available on {sys.platform}")
    allowed = allowed_cpus()
    if type(cpu) is not int or cpu not in allowed:
        raise ConfigError(
            f"--cpu {cpu}: not a CPU this process may run on "
            f"(one of {', '.join(map(str, sorted(allowed)))})"
        )


def pin_to_cpu(cpu: int) -> None:
    """Pin every thread of this process to ``cpu``; threads started later inherit it.

    Raises:
        ConfigError: As :func:`check_cpu`.
    """
    check_cpu(cpu)
    for tid in thread_ids():
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.sched_setaffinity(tid, {cpu})


def _other_threads_nice(nice: int, include_me: bool = False) -> list[str]:
    import threading

    me = threading.get_native_id()
    for tid in thread_ids():
        if tid != me or include_me:
            try:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
            except PermissionError:
                return [f"nice {nice} for the network threads refused (needs CAP_SYS_NICE)"]
            except OSError:  # the thread ended meanwhile
                pass
    return []


def leave_realtime() -> None:
    """Put the calling thread back under SCHED_OTHER (e.g. before a slow teardown) and drop
    the wake-up latency request."""
    release_wakeup_latency()
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
