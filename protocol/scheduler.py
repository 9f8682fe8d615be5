"""Real-time delivery of a :class:`~protocol.injection.DelayLine`: one thread, precise sleeps.

The thread waits on a condition variable until about :data:`SPIN_NS` before the earliest
delivery time, then sleeps once until :data:`YIELD_NS` before it and finally yields
(``time.sleep(0)``, which releases the GIL) until the monotonic clock reaches it, so that
deliveries land within a fraction of a millisecond of their schedule without burning a
core between messages. On Linux the thread's timer slack is set to 1 µs
(``prctl(PR_SET_TIMERSLACK)``; the default is 50 µs), so that one sleep wakes close to
its deadline. At 1 kHz with 20 ms of delay a message is always due within the next
millisecond: the thread's CPU was 12.8 % of a core with 100 µs sleep slices and 250 µs
of yielding per message, 8.4–9.4 % with this (``/proc/self/task/TID/stat``, a loaded
machine); most of the rest is the per-message Python. It calls the item's send function
outside the lock, and records the lateness (actual − scheduled delivery) of each.

Threading: :meth:`DelayedSender.submit` is called by the control loop; the send
functions run on the scheduler thread (Zenoh ``Publisher.put`` is thread-safe).
:meth:`close` stops the thread and discards what is still queued.
"""

from __future__ import annotations

import ctypes
import sys
import threading
import time
from collections.abc import Callable

from telemap.protocol.injection import DelayLine, InjectionConfig
from telemap.protocol.stats import Histogram

SPIN_NS = 1_000_000
"""How long before a delivery the thread stops waiting and starts short sleeps [ns]."""

YIELD_NS = 20_000
"""How long before a delivery the thread stops sleeping and yields until it is due [ns]."""
_PR_SET_TIMERSLACK = 29

SendFn = Callable[[bytes], object]


class DelayedSender:
    """Send payloads through a seeded delay line in real time (monotonic clock).

    Args:
        config: The injection of this direction.
        lateness: Histogram receiving each delivery's lateness [ns], measured just
            before the send function is called (optional).
        lock: Lock held while recording into ``lateness`` (shared with its readers).
        on_error: Called with the exception if a send function raises (the thread
            survives); default ignores it.
        name: Thread name.
    """

    def __init__(
        self,
        config: InjectionConfig,
        *,
        lateness: Histogram | None = None,
        lock: threading.Lock | None = None,
        on_error: Callable[[BaseException], object] | None = None,
        name: str = "telemap-delay",
    ) -> None:
        self._line: DelayLine[tuple[SendFn, bytes]] = DelayLine(config, unit_ns=1)
        self._cond = threading.Condition()
        self._closed = False
        self._lateness = lateness
        self._stats_lock = lock or threading.Lock()
        self._on_error = on_error
        self.delivered = 0
        self.discarded = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def injector_dropped(self) -> dict[str, int]:
        """Messages dropped by the injector, by reason (``"loss"``, ``"outage"``)."""
        with self._cond:
            return dict(self._line.injector.dropped)

    @property
    def last_drop_reason(self) -> str | None:
        """Reason of the newest drop (see :attr:`Injector.last_drop_reason`)."""
        return self._line.injector.last_drop_reason

    def submit(
        self, send: SendFn, payload: bytes, *, now_ns: int | None = None, reliable: bool = False
    ) -> int | None:
        """Schedule ``send(payload)``; returns the delivery time [ns], or None if dropped.

        Args:
            send: Function called with the payload at the delivery time.
            payload: The bytes to send.
            now_ns: Send time (default ``time.monotonic_ns()``).
            reliable: Never lost, held through outages (commands).
        """
        now = time.monotonic_ns() if now_ns is None else now_ns
        with self._cond:
            if self._closed:
                return None
            before = self._line.next_due()
            due = self._line.push((send, payload), now, reliable=reliable)
            if due is not None and (before is None or due < before):
                self._cond.notify()
        return due

    def pending(self) -> int:
        """Number of payloads waiting for their delivery time."""
        with self._cond:
            return len(self._line)

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop the thread (pending payloads are discarded and counted)."""
        with self._cond:
            self._closed = True
            self.discarded += self._line.clear()
            self._cond.notify()
        self._thread.join(timeout_s)

    def _run(self) -> None:
        _fine_timer_slack()
        cond = self._cond
        line = self._line
        mono = time.monotonic_ns
        while True:
            with cond:
                while not self._closed:
                    due = line.next_due()
                    if due is None:
                        cond.wait()
                        continue
                    wait_ns = due - mono() - SPIN_NS
                    if wait_ns <= 0:
                        break
                    cond.wait(wait_ns * 1e-9)
                if self._closed:
                    return
                target = line.next_due()
            if target is None:
                continue
            # Approach the target: one sleep, then yields (the GIL is released in both).
            left = target - mono()
            if left > YIELD_NS:
                time.sleep((left - YIELD_NS) * 1e-9)
            while mono() < target:
                time.sleep(0)
            with cond:
                batch = line.pop_due_with_time(mono())
            for due, (send, payload) in batch:
                late = mono() - due
                try:
                    send(payload)
                except Exception as exc:
                    if self._on_error is not None:
                        self._on_error(exc)
                if self._lateness is not None:
                    with self._stats_lock:
                        self._lateness.add(late)
                self.delivered += 1


def _fine_timer_slack() -> None:
    """Set the calling thread's timer slack to 1 µs (Linux; elsewhere nothing)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_TIMERSLACK, 1000, 0, 0, 0)
        except (OSError, AttributeError):  # no libc to ask: the default slack
            pass
