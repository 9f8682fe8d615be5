"""Run code that changes its calling thread for good in a thread of its own.

A site's loop tightens its thread's timer slack (``telemap.rate.tighten_timer_slack``) and
libfranka's ``Robot()`` puts its calling thread under SCHED_FIFO; in pytest's main thread
either would stay for every later test (and threads started later inherit them).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def in_own_thread(fn: Callable[[], T], timeout_s: float = 60.0) -> T:
    """``fn()`` in a new thread: its result, or its exception raised here."""
    result: list[T] = []
    errors: list[BaseException] = []

    def run() -> None:
        try:
            result.append(fn())
        except BaseException as exc:  # handed to the caller's thread
            errors.append(exc)

    thread = threading.Thread(target=run, name="own-thread")
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        raise TimeoutError(f"in_own_thread: {fn!r} still running after {timeout_s:g} s")
    if errors:
        raise errors[0]
    return result[0]
