"""Stopping on SIGINT and SIGTERM, the same way in every telemap process.

Handlers are installed explicitly rather than relying on Python's KeyboardInterrupt: a
process started in the background by a non-interactive shell (CI, nohup, a launcher)
inherits SIGINT *ignored*, and Python then never raises KeyboardInterrupt.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from types import FrameType


class StopFlag:
    """Set by SIGINT/SIGTERM; the loop polls it each tick (no exception in the loop)."""

    def __init__(self) -> None:
        self.stop = False
        self.signal: int | None = None

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
        self.stop = True
        self.signal = signum


@contextlib.contextmanager
def stop_on_signals() -> Iterator[StopFlag]:
    """Route SIGINT and SIGTERM to a :class:`StopFlag` for the duration of the block."""
    flag = StopFlag()
    previous = {s: signal.signal(s, flag) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
