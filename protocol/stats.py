"""Link statistics: counts, drops by reason, message age, round trip, rate, per direction.

Recording is O(1) (fixed-resolution histograms allocated at construction, in
``array.array`` buffers), because it runs in Zenoh callbacks next to a 1 kHz loop;
percentiles are computed only by :meth:`LinkStats.snapshot`. A valid state is recorded in
one call, :meth:`DirectionStats.record_state`, which only appends its four numbers and
folds them into the figures every :data:`STATE_BATCH` states or when a figure is read.
Percentiles cover the whole run (for the summary); ``last_*`` fields give the newest
values (for live plots).

Definitions (receiver side of a direction):
    - age = receive time − sender ``stamp_ns``, both ``time.monotonic_ns()`` [ns]. Valid
      only when both processes share CLOCK_MONOTONIC (one host); across hosts use RTT.
    - RTT = now − echo_stamp_ns − echo_age_ns [ns], all on the receiver's clock.
    - rate = 1 / (exponentially averaged inter-arrival time) [Hz].

Thread safety: each recorder method is called from one Zenoh callback thread at a time
for a given direction. Drops and the counters of objects and commands are recorded under
:attr:`LinkStats.lock`, which :meth:`LinkStats.snapshot` takes too, so it sees them
consistent; valid states are recorded without it by :meth:`DirectionStats.record_state`
(one writer, the state callback; the append atomic under the GIL) and folded under the
direction's own fold lock, by the callback or by a reader, whichever comes first: a
state recorded before a reader asks is in every figure it reads.
"""

from __future__ import annotations

import array
import math
import threading
from collections import Counter
from typing import Any

import numpy as np

_INT64_MAX = 2**63 - 1
STATE_BATCH = 32
"""Valid states the state callback records before it folds them into the figures."""


class Histogram:
    """Fixed-resolution histogram of non-negative durations [ns], for exact-enough percentiles.

    Args:
        resolution_ns: Bin width [ns] (default 10 µs).
        max_ns: Values at or above this go to the overflow bin (default 2 s).
    """

    __slots__ = ("_bins", "_count", "_last", "_max", "_min", "_n_bins", "_total", "resolution_ns")

    def __init__(self, resolution_ns: int = 10_000, max_ns: int = 2_000_000_000) -> None:
        self.resolution_ns = resolution_ns
        self._n_bins = max_ns // resolution_ns + 1
        # array.array: ~3x cheaper to increment than a numpy array, and numpy reads it
        # without a copy (np.frombuffer) when percentiles are asked for.
        self._bins = array.array("q", bytes(8 * self._n_bins))
        self._count = 0
        self._min = _INT64_MAX
        self._max = -1
        self._last: int | None = None
        self._total = 0.0  # a float: a peer's absurd stamps must not make a huge int

    def add(self, value_ns: int) -> None:
        """Record one duration [ns]; negative values (clock disagreement) count as 0."""
        v = value_ns if value_ns > 0 else 0
        i = v // self.resolution_ns
        n = self._n_bins
        self._bins[i if i < n else n - 1] += 1
        self._count += 1
        self._total += v
        self._last = value_ns
        if v < self._min:
            self._min = v
        if v > self._max:
            self._max = v

    @property
    def count(self) -> int:
        """Number of recorded values."""
        return self._count

    @property
    def total_ns(self) -> float:
        """Sum of the recorded values (negatives as 0) [ns]."""
        return self._total

    @property
    def last_ns(self) -> int | None:
        """The newest recorded value as given (negative ones too) [ns], None when empty."""
        return self._last

    @property
    def min_ns(self) -> int | None:
        """Smallest recorded value [ns] (negatives as 0), None when empty."""
        return self._min if self._count else None

    @property
    def max_ns(self) -> int | None:
        """Largest recorded value [ns], None when empty."""
        return self._max if self._count else None

    def percentile_ns(self, q: float) -> float | None:
        """The ``q``-quantile (q in [0, 1]) as the centre of its bin [ns], None when empty.

        Exact for q = 0 (min) and q = 1 (max); otherwise within half a bin of the sample
        quantile, clipped to [min, max].
        """
        return self.percentiles_ns((q,))[0]

    def percentiles_ns(self, qs: tuple[float, ...]) -> list[float | None]:
        """Several quantiles at once (one cumulative sum), see :meth:`percentile_ns`."""
        if self.count == 0 or self.min_ns is None or self.max_ns is None:
            return [None] * len(qs)
        cum = np.cumsum(np.frombuffer(self._bins, dtype=np.int64))
        last = self._n_bins - 1
        out: list[float | None] = []
        for q in qs:
            if q <= 0.0:
                out.append(float(self.min_ns))
                continue
            if q >= 1.0:
                out.append(float(self.max_ns))
                continue
            rank = max(1, math.ceil(q * self.count))
            i = int(np.searchsorted(cum, rank))
            if i >= last:  # overflow bin: the largest value is the best estimate
                out.append(float(self.max_ns))
                continue
            centre = (i + 0.5) * self.resolution_ns
            out.append(float(min(max(centre, self.min_ns), self.max_ns)))
        return out

    def summary_ms(self) -> dict[str, float | int | None]:
        """``{"count", "p50", "p90", "p99", "mean", "min", "max", "last"}``, times in [ms]."""

        def ms(v: float | int | None) -> float | None:
            return None if v is None else round(v * 1e-6, 4)

        p50, p90, p99 = self.percentiles_ns((0.5, 0.9, 0.99))
        return {
            "count": self.count,
            "p50": ms(p50),
            "p90": ms(p90),
            "p99": ms(p99),
            "mean": ms(self.total_ns / self.count) if self.count else None,
            "min": ms(self.min_ns),
            "max": ms(self.max_ns),
            "last": ms(self.last_ns),
        }


class DirectionStats:
    """Statistics of one direction of a link (e.g. ``remote → local`` seen at local).

    Attributes:
        received: Valid messages accepted, by stream (``"state"``, ``"objects"``, ``"cmd"``);
            one Counter for the object's life.
        dropped: Messages refused, by reason (decode reasons, ``"duplicate"``,
            ``"out_of_order"``, ``"wrong_site"``, ``"wrong_type"``, ``"cmd_overflow"``; on
            the sending side
            ``"loss"``, ``"outage"``, ``"shutdown"``).
        sent: Messages handed to Zenoh, by stream (sending side).
        age: Histogram of state message age [ns] (receiving side).
        rtt: Histogram of measured round trip [ns] (receiving side).
        lateness: Histogram of injected-delivery lateness vs schedule [ns] (sending side).
    """

    def __init__(self) -> None:
        self._received: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self.sent: Counter[str] = Counter()
        self._age = Histogram()
        self._rtt = Histogram()
        self._states: list[tuple[int, int, int, int]] = []  # recorded, not yet folded
        self._fold_lock = threading.Lock()
        self.lateness = Histogram(resolution_ns=1_000, max_ns=1_000_000_000)
        self.first_arrival_ns: int | None = None
        """Arrival time of the first valid state message (monotonic [ns]), or None."""
        self.last_arrival_ns: int | None = None
        """Arrival time of the newest valid state message (monotonic [ns]), or None."""
        self._mean_dt = math.nan  # EWMA of the inter-arrival time [ns], NaN before two

    def arrival(self, now_ns: int) -> None:
        """Record the arrival time of a valid state message, for the rate."""
        last = self.last_arrival_ns
        if last is None:
            self.first_arrival_ns = now_ns
        else:
            m = self._mean_dt
            dt = now_ns - last
            self._mean_dt = float(dt) if m != m else m + 0.02 * (dt - m)  # m != m: NaN
        self.last_arrival_ns = now_ns

    def record_state(
        self, now_ns: int, stamp_ns: int, echo_stamp_ns: int, echo_age_ns: int
    ) -> None:
        """Record a valid state message received at ``now_ns`` (the 1 kHz path).

        Counts it, adds its age (``now_ns - stamp_ns``) and, when it carries an echo, the
        round trip ``now_ns - echo_stamp_ns - echo_age_ns`` (negative ones are skipped),
        and records the arrival for the rate. All times monotonic [ns], each in
        [0, 2**63 - 1]. One writer only (the state callback), no lock.

        The callback only appends the four numbers; every :data:`STATE_BATCH` states it
        folds them into the figures (:meth:`fold`), and so does every reader first
        (``received``, ``age``, ``rtt``, ``rate_hz``, :meth:`snapshot`), so no reader
        sees a figure without the states recorded before it asked. This keeps the
        statistics off the path from the socket to the mailbox (benchmarks/bench_protocol).
        """
        states = self._states
        states.append((now_ns, stamp_ns, echo_stamp_ns, echo_age_ns))
        if len(states) >= STATE_BATCH:
            self.fold()

    def fold(self) -> None:
        """Fold the states recorded since the last fold into the figures (any thread)."""
        with self._fold_lock:
            states = self._states
            n = len(states)
            if n == 0:
                return
            batch = states[:n]
            del states[:n]  # an append from the callback meanwhile lands after these n
            age_add = self._age.add
            rtt_add = self._rtt.add
            arrival = self.arrival
            for now, stamp, echo_stamp, echo_age in batch:
                age_add(now - stamp)
                if echo_stamp:
                    rtt = now - echo_stamp - echo_age
                    if rtt >= 0:
                        rtt_add(rtt)
                arrival(now)
            self._received["state"] += n

    @property
    def received(self) -> Counter[str]:
        """Valid messages accepted, by stream (the recorded states folded in first)."""
        if self._states:
            self.fold()
        return self._received

    @property
    def age(self) -> Histogram:
        """Histogram of state message age [ns] (the recorded states folded in first)."""
        if self._states:
            self.fold()
        return self._age

    @property
    def rtt(self) -> Histogram:
        """Histogram of measured round trip [ns] (the recorded states folded in first)."""
        if self._states:
            self.fold()
        return self._rtt

    def last_rtt_ns(self) -> int | None:
        """The newest measured round trip [ns], None before one, without folding.

        For a loop that plots it every few ticks: it reads the newest few recorded states
        and falls back on the histogram's newest value.
        """
        for now, _, echo_stamp, echo_age in reversed(self._states[-4:]):
            if echo_stamp and now - echo_stamp - echo_age >= 0:
                return now - echo_stamp - echo_age
        return self._rtt.last_ns

    @property
    def rate_hz(self) -> float:
        """Recent state message rate [Hz] (EWMA over ~50 messages), 0 before two arrivals."""
        if self._states:
            self.fold()
        m = self._mean_dt
        return 1e9 / m if m == m and m else 0.0  # m == m: not NaN

    def snapshot(self) -> dict[str, Any]:
        """Plain-data view (JSON-ready)."""
        self.fold()
        n = self._received.get("state", 0)
        span = (
            (self.last_arrival_ns - self.first_arrival_ns) * 1e-9
            if self.first_arrival_ns is not None and self.last_arrival_ns is not None
            else 0.0
        )
        return {
            "received": dict(self.received),
            "dropped": dict(self.dropped),
            "dropped_total": sum(self.dropped.values()),
            "sent": dict(self.sent),
            "age_ms": self.age.summary_ms(),
            "rtt_ms": self.rtt.summary_ms(),
            "injection_lateness_ms": self.lateness.summary_ms(),
            "rate_hz": round(self.rate_hz, 3),
            "mean_rate_hz": round((n - 1) / span, 3) if n > 1 and span > 0 else 0.0,
        }


class LinkStats:
    """Statistics of both directions of a site's link.

    Attributes:
        incoming: Peer → own site, measured here (age, RTT, drops of bad input).
        outgoing: Own site → peer, measured here (sent, injected drops, lateness).
        lock: Taken by the recorders and by :meth:`snapshot`.
        peer_appeared: Times the peer's liveliness token appeared.
        peer_disappeared: Times it disappeared.
    """

    def __init__(self, own_site: str, peer_site: str) -> None:
        self.own_site = own_site
        self.peer_site = peer_site
        self.incoming = DirectionStats()
        self.outgoing = DirectionStats()
        self.lock = threading.Lock()
        self.peer_appeared = 0
        self.peer_disappeared = 0

    def snapshot(self) -> dict[str, Any]:
        """Both directions as plain data, keyed ``"<from>_to_<to>"``, plus peer events.

        Example: at the local site, ``snapshot()["remote_to_local"]["age_ms"]["p50"]`` is
        the measured one-way latency remote → local.
        """
        with self.lock:
            return {
                f"{self.peer_site}_to_{self.own_site}": self.incoming.snapshot(),
                f"{self.own_site}_to_{self.peer_site}": self.outgoing.snapshot(),
                "peer_appeared": self.peer_appeared,
                "peer_disappeared": self.peer_disappeared,
            }
