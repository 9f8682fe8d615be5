"""Realtime scheduling of a control loop, as libfranka's realtime mode asks of its host.

:func:`enter_realtime` puts the calling thread under ``SCHED_FIFO`` at a fixed priority
(``os.sched_setscheduler``) and locks the process's memory (``mlockall(MCL_CURRENT |
MCL_FUTURE)`` through libc), so neither the other processes of the machine (a SCHED_OTHER
task never preempts a SCHED_FIFO one) nor a page fault hold up a tick. Each step needs a
privilege (root, ``CAP_SYS_NICE`` / ``CAP_IPC_LOCK``, or the ``rtprio`` / ``memlock``
limits of ``/etc/security/limits.conf``); where one is refused the loop runs on without it
and the result says why, in one line, for the site to print as a warning.

The process's other threads (Zenoh's runtime, started with the session, which carry the
peer's states to the loop's mailbox) get a higher normal priority (nice
:data:`NETWORK_NICE`), not SCHED_FIFO: on a loaded machine a nice-0 network thread would
wait behind every other process, and the peer's states with it; under SCHED_FIFO Zenoh's
threads used up the kernel's realtime budget (95 % of each second) and every realtime
thread, the loops too, was then throttled for 50 ms each second (measured here).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from dataclasses import dataclass

DEFAULT_PRIORITY = 80
"""SCHED_FIFO priority of the loop (libfranka's default is 80; 1..99, 99 highest)."""

NETWORK_NICE = -10
"""Nice value of the process's other (Zenoh) threads, and of the router's threads."""

_MCL_CURRENT, _MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class RealtimeStatus:
    """What :func:`enter_realtime` obtained.

    Attributes:
        fifo_priority: The SCHED_FIFO priority of the loop thread, or None if refused.
        memory_locked: Whether ``mlockall`` succeeded.
        problems: One short reason per refused step (empty when everything worked).
    """

    fifo_priority: int | None
    memory_locked: bool
    problems: tuple[str, ...] = ()

    @property
    def complete(self) -> bool:
        """Both steps worked."""
        return self.fifo_priority is not None and self.memory_locked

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
            "problems": list(self.problems),
        }


def enter_realtime(
    priority: int | None = DEFAULT_PRIORITY, *, other_threads: int | None = NETWORK_NICE
) -> RealtimeStatus:
    """Make the calling thread SCHED_FIFO at ``priority`` and lock all memory.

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
    return RealtimeStatus(fifo, locked, tuple(problems))


def _other_threads_nice(nice: int, include_me: bool = False) -> list[str]:
    import threading

    me = threading.get_native_id()
    for entry in os.listdir("/proc/self/task"):
        tid = int(entry)
        if tid != me or include_me:
            try:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
            except PermissionError:
                return [f"nice {nice} for the network threads refused (needs CAP_SYS_NICE)"]
            except OSError:  # the thread ended meanwhile
                pass
    return []


def leave_realtime() -> None:
    """Put the calling thread back under SCHED_OTHER (e.g. before a slow teardown)."""
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
