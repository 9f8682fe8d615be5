"""Percentiles of a loop's timing in constant memory, however long the loop runs.

The loop adds three values per tick (work, period, jitter). Keeping every value costs
24 kB/s, grows the process for as long as a session lasts (hours) and had to stop
counting somewhere; :class:`LogHistogram` counts them instead in logarithmic bins of
:data:`RESOLUTION` relative width, so a percentile is known to ±0.5 % of its value, the
memory is fixed at construction (a list of ~2800 counts) and ``add`` allocates nothing.
"""

from __future__ import annotations

import math

RESOLUTION = 0.01
"""Relative width of a bin: a reported percentile is within ±0.5 % of the true value."""
LOWEST = 1e-6
"""Values below this (in the caller's unit) are counted as 0."""
HIGHEST = 1e6
"""Values above this are counted in the last bin (the exact maximum is kept apart)."""


class LogHistogram:
    """Counts of positive values in log-spaced bins, for p50/p99/max over a whole run."""

    def __init__(self) -> None:
        self._log_lo = math.log(LOWEST)
        self._per_log = 1.0 / math.log1p(RESOLUTION)
        self._bins = math.ceil((math.log(HIGHEST) - self._log_lo) * self._per_log) + 2
        self._counts = [0] * self._bins  # [0]: below LOWEST, [i >= 1]: bin i - 1
        self._n = 0
        self._max = -math.inf

    def add(self, value: float) -> None:
        """Count ``value`` (≥ 0; anything below :data:`LOWEST` counts as 0)."""
        self._n += 1
        if value > self._max:
            self._max = value
        if value < LOWEST:
            self._counts[0] += 1
            return
        i = int((math.log(value) - self._log_lo) * self._per_log) + 1
        self._counts[i if i < self._bins else self._bins - 1] += 1

    def _value_of(self, i: int) -> float:
        if i == 0:
            return 0.0
        # the bin's geometric centre
        return math.exp(self._log_lo + (i - 0.5) / self._per_log)

    def percentile(self, q: float) -> float:
        """The value below which ``q`` percent of the counted values lie (NaN if none)."""
        if self._n == 0:
            return math.nan
        rank = q / 100.0 * (self._n - 1)
        seen = 0
        for i, c in enumerate(self._counts):
            seen += c
            if seen > rank:
                return min(self._value_of(i), self._max)
        return self._max

    def summary(self, scale: float = 1.0) -> dict[str, float]:
        """p50, p99, max (times ``scale``) and count ({} if nothing was counted)."""
        if self._n == 0:
            return {}
        return {
            "p50": self.percentile(50) * scale,
            "p99": self.percentile(99) * scale,
            "max": self._max * scale,
            "n": self._n,
        }
