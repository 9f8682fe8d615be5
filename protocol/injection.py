"""Latency injection: constant delay, jitter, random loss and periodic outages, seeded.

The model, per message sent at time t (in the clock's units):

- with probability ``loss`` the message is dropped (reason ``"loss"``);
- during an outage — the windows [offset + k·period, offset + k·period + duration), k ≥ 0,
  counted from the first message — every message is dropped (reason ``"outage"``);
- otherwise it is delivered at t + d, d = delay + ε, where ε ~ U(−jitter, +jitter)
  (``"uniform"``) or ε ~ N(0, jitter²) (``"normal"``), clipped so that d ≥ 0;
- with ``keep_order`` (default) a message is never delivered before the previous one,
  as on one TCP link (d is raised to the previous delivery time); without it, jitter
  larger than the send period reorders messages, and receivers drop the late ones.

Reliable streams (commands) are never lost: loss does not apply, and a command sent
during an outage is held until the outage ends.

Two clocks, one model: :class:`Injector` and :class:`DelayLine` are pure (no threads, no
clock reads); times are integers in units of ``unit_ns`` nanoseconds — ``1`` for real
``time.monotonic_ns()`` stamps, the control period in [ns] for simulated ticks (delays are
then rounded to whole ticks: the lockstep clock, :mod:`telemap.protocol.lockstep`). Same
seed, same sends, same decisions, in either clock.
:class:`telemap.protocol.scheduler.DelayedSender` delivers a real-time :class:`DelayLine` from a
thread; a zero-delay, lossless config bypasses all of it (:attr:`InjectionConfig.is_identity`).
The command-line options that build a config are in :mod:`telemap.protocol.injection_args`.
"""

from __future__ import annotations

import heapq
import math
import random
from dataclasses import dataclass
from typing import Generic, Literal, TypeVar

from telemap.protocol.errors import ProtocolError

JitterDist = Literal["uniform", "normal"]
JITTER_DISTS: tuple[JitterDist, ...] = ("uniform", "normal")
MAX_DELAY_S = 60.0
"""Largest accepted delay + jitter [s]."""

_T = TypeVar("_T")


def _config_error(message: str) -> ProtocolError:
    return ProtocolError("value", message)


@dataclass(frozen=True)
class InjectionConfig:
    """What to inject on one direction of a link. Validated at construction.

    Attributes:
        delay_s: Constant one-way delay added to every message [s].
        jitter_s: Jitter amplitude [s]: half-width for ``"uniform"``, standard deviation
            for ``"normal"``.
        jitter_dist: ``"uniform"`` or ``"normal"``.
        loss: Probability in [0, 1] that a message is dropped.
        outage_s: Duration of each outage [s]; 0 for none.
        outage_period_s: Time between outage starts [s]; required when ``outage_s > 0``.
        outage_offset_s: Start of the first outage after the first message [s]; None means
            one period (so a run starts clean).
        seed: Seed of the random generator (loss and jitter draws).
        keep_order: Never deliver a message before the previous one.
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0
    jitter_dist: JitterDist = "uniform"
    loss: float = 0.0
    outage_s: float = 0.0
    outage_period_s: float = 0.0
    outage_offset_s: float | None = None
    seed: int = 0
    keep_order: bool = True

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s", "outage_s", "outage_period_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise _config_error(f"injection {name} must be a number of seconds, got {value!r}")
            if not (math.isfinite(value) and value >= 0.0):
                raise _config_error(f"injection {name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.delay_s + self.jitter_s > MAX_DELAY_S:
            raise _config_error(
                f"injection delay {self.delay_s} s + jitter {self.jitter_s} s exceeds "
                f"{MAX_DELAY_S} s"
            )
        if self.jitter_dist not in JITTER_DISTS:
            raise _config_error(
                f"injection jitter_dist {self.jitter_dist!r} must be one of {list(JITTER_DISTS)}"
            )
        if isinstance(self.loss, bool) or not isinstance(self.loss, (int, float)):
            raise _config_error(f"injection loss must be a probability, got {self.loss!r}")
        if not (0.0 <= self.loss <= 1.0):
            raise _config_error(f"injection loss {self.loss!r} must be in [0, 1]")
        object.__setattr__(self, "loss", float(self.loss))
        if self.outage_s > 0.0 and self.outage_period_s <= self.outage_s:
            raise _config_error(
                f"injection outage of {self.outage_s} s needs a period longer than it, "
                f"got outage_period_s={self.outage_period_s} (e.g. --outage 200ms/5s)"
            )
        if self.outage_offset_s is not None:
            off = self.outage_offset_s
            if (
                isinstance(off, bool)
                or not isinstance(off, (int, float))
                or not (math.isfinite(off) and off >= 0.0)
            ):
                raise _config_error(f"injection outage_offset_s must be >= 0, got {off!r}")
            object.__setattr__(self, "outage_offset_s", float(off))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise _config_error(f"injection seed must be an integer, got {self.seed!r}")
        if not isinstance(self.keep_order, bool):
            raise _config_error(f"injection keep_order must be a bool, got {self.keep_order!r}")

    @property
    def is_identity(self) -> bool:
        """True when nothing is injected: no delay, jitter, loss or outage (bypass)."""
        return (
            self.delay_s == 0.0
            and self.jitter_s == 0.0
            and self.loss == 0.0
            and (self.outage_s == 0.0)
        )

    def to_cli_args(self, *, prefix: str = "") -> list[str]:
        """The options that :func:`~telemap.protocol.injection_args.add_injection_arguments`
        parses back into this config.

        For a launcher (``telemap demo``) that forwards a direction's settings to a child.
        ``outage_offset_s`` is not representable and must be left at its default.
        """
        p = f"--{prefix}"
        args = [
            f"{p}latency",
            f"{self.delay_s!r}s",
            f"{p}jitter",
            f"{self.jitter_s!r}s",
            f"{p}jitter-dist",
            self.jitter_dist,
            f"{p}loss",
            repr(self.loss),
            f"{p}outage",
            f"{self.outage_s!r}s/{self.outage_period_s!r}s" if self.outage_s > 0 else "none",
            f"{p}injection-seed",
            str(self.seed),
        ]
        if not self.keep_order:
            args.append(f"{p}reorder")
        return args


class Injector:
    """The pure decision of :class:`InjectionConfig`: drop, or deliver at which time.

    Times are integers in units of ``unit_ns`` [ns] (1: monotonic ns; the control period:
    ticks). Holds only the random generator, the previous delivery time, the time of the
    first message (the origin of outage windows) and counters.

    Attributes:
        sent: Messages offered to :meth:`schedule`.
        dropped: Messages dropped, by reason (``"loss"``, ``"outage"``).
        last_drop_reason: Reason of the newest drop, None before the first.
    """

    def __init__(self, config: InjectionConfig, *, unit_ns: int = 1) -> None:
        if isinstance(unit_ns, bool) or not isinstance(unit_ns, int) or unit_ns < 1:
            raise _config_error(f"unit_ns must be a positive integer, got {unit_ns!r}")
        self.config = config
        self.unit_ns = unit_ns
        self._rng = random.Random(config.seed)
        scale = 1e9 / unit_ns
        self._delay = config.delay_s * scale
        self._jitter = config.jitter_s * scale
        self._normal = config.jitter_dist == "normal"
        self._outage = round(config.outage_s * scale)
        self._period = max(1, round(config.outage_period_s * scale))
        offset_s = (
            config.outage_period_s if config.outage_offset_s is None else (config.outage_offset_s)
        )
        self._offset = round(offset_s * scale)
        self._loss = config.loss  # the config is frozen: read once, not per message
        self._keep_order = config.keep_order
        self._origin: int | None = None
        self._last_due: int | None = None
        self.sent = 0
        self.dropped: dict[str, int] = {"loss": 0, "outage": 0}
        self.last_drop_reason: str | None = None

    def outage_end(self, now: int) -> int | None:
        """End of the outage window containing ``now``, or None when not in an outage."""
        if self._outage <= 0 or self._origin is None:
            return None
        t = now - self._origin - self._offset
        if t < 0:
            return None
        phase = t % self._period
        return now - phase + self._outage if phase < self._outage else None

    def schedule(self, now: int, *, reliable: bool = False) -> int | None:
        """Decide the fate of a message offered at ``now``.

        Args:
            now: Current time in clock units.
            reliable: A reliable message (command): never lost, held through outages.

        Returns:
            The delivery time in clock units (>= now), or None if dropped.
        """
        self.sent += 1
        if self._origin is None:
            self._origin = now
        rng = self._rng
        # Draw both numbers for every message, so the sequence of decisions of the
        # unreliable stream does not depend on which messages were reliable.
        u_loss = rng.random()
        if self._normal:
            eps = rng.gauss(0.0, 1.0) * self._jitter if self._jitter > 0 else 0.0
        else:
            eps = (2.0 * rng.random() - 1.0) * self._jitter if self._jitter > 0 else 0.0
        start = now
        end = self.outage_end(now)
        if end is not None:
            if not reliable:
                self.dropped["outage"] += 1
                self.last_drop_reason = "outage"
                return None
            start = end
        if not reliable and u_loss < self._loss:
            self.dropped["loss"] += 1
            self.last_drop_reason = "loss"
            return None
        due = start + max(0, round(self._delay + eps))
        if self._keep_order and self._last_due is not None and due < self._last_due:
            due = self._last_due
        self._last_due = due
        return due


class DelayLine(Generic[_T]):
    """A seeded :class:`Injector` with a queue: push items now, pop them when due.

    Pure and single-threaded: the caller supplies ``now`` (monotonic ns or tick count, in
    units of ``unit_ns``). Used directly in simulated-tick experiments and, in real time,
    by :class:`telemap.protocol.scheduler.DelayedSender`.

    Example (simulated time, 1 kHz ticks, 20 ms delay = 20 ticks)::

        line = DelayLine(InjectionConfig(delay_s=0.02), unit_ns=1_000_000)
        line.push(msg, now=tick)
        for msg in line.pop_due(now=tick): ...
    """

    def __init__(self, config: InjectionConfig, *, unit_ns: int = 1) -> None:
        self.injector = Injector(config, unit_ns=unit_ns)
        self._heap: list[tuple[int, int, _T]] = []
        self._count = 0

    def push(self, item: _T, now: int, *, reliable: bool = False) -> int | None:
        """Offer ``item`` at time ``now``; returns its delivery time, or None if dropped."""
        due = self.injector.schedule(now, reliable=reliable)
        if due is not None:
            heapq.heappush(self._heap, (due, self._count, item))
            self._count += 1
        return due

    def next_due(self) -> int | None:
        """Delivery time of the earliest queued item, or None if the line is empty."""
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now: int) -> list[_T]:
        """Remove and return, in delivery order, every item due at or before ``now``."""
        heap = self._heap
        out: list[_T] = []
        while heap and heap[0][0] <= now:
            out.append(heapq.heappop(heap)[2])
        return out

    def pop_due_with_time(self, now: int) -> list[tuple[int, _T]]:
        """Like :meth:`pop_due`, with each item's scheduled delivery time."""
        heap = self._heap
        out: list[tuple[int, _T]] = []
        while heap and heap[0][0] <= now:
            due, _, item = heapq.heappop(heap)
            out.append((due, item))
        return out

    def clear(self) -> int:
        """Drop every queued item; returns how many there were."""
        n = len(self._heap)
        self._heap.clear()
        return n

    def __len__(self) -> int:
        return len(self._heap)
