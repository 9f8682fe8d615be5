"""Stopping on SIGINT and SIGTERM, the same way in every telemap process.

Handlers are installed explicitly rather than relying on Python's KeyboardInterrupt: a
process started in the background by a non-interactive shell (CI, nohup, a launcher)
inherits SIGINT *ignored*, and Python then never raises KeyboardInterrupt.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Callable, Iterator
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
def _routed(handler: Callable[[int, FrameType | None], None]) -> Iterator[None]:
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, before in previous.items():
            signal.signal(s, before)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[StopFlag]:
    """Route SIGINT and SIGTERM to a :class:`StopFlag` for the duration of the block."""
    flag = StopFlag()
    with _routed(flag):
        yield flag


def _raise_interrupt(signum: int, _frame: FrameType | None) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def interrupt_on_signals() -> Iterator[None]:
    """SIGINT and SIGTERM raise KeyboardInterrupt in the main thread during the block.

    For code that waits in blocking calls rather than polling a flag (the sweep's pool of
    trials): a ``kill`` or a batch scheduler's time limit stops it as Ctrl-C does.
    """
    with _routed(_raise_interrupt):
        yield
