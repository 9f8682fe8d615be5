"""What a site reports when it stops: tracking error, percentiles, its ``<site>.json``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


class TrackingError:
    """The distance [m] between the end effector and the mapped peer position, while engaged.

    :meth:`add` is a few float operations (it runs every tick); :attr:`rms_m` and
    :attr:`max_m` are NaN until a sample was added.
    """

    def __init__(self) -> None:
        self._sq_sum = 0.0
        self._n = 0
        self._max = 0.0

    def add(self, err_m: float) -> None:
        """Count one tick's error [m]."""
        self._sq_sum += err_m * err_m
        self._n += 1
        if err_m > self._max:
            self._max = err_m

    @property
    def rms_m(self) -> float:
        """Root mean square of the errors [m]."""
        return math.sqrt(self._sq_sum / self._n) if self._n else math.nan

    @property
    def max_m(self) -> float:
        """Largest error [m]."""
        return self._max if self._n else math.nan


def dropped_both_ways(incoming: dict[str, int], outgoing: dict[str, int]) -> dict[str, int]:
    """Dropped messages per reason, summed over both directions of the link."""
    dropped = dict(incoming)
    for reason, k in outgoing.items():
        dropped[reason] = dropped.get(reason, 0) + k
    return dropped


class Percentiles:
    """A bounded sample of values for p50/p99 (keeps every value up to ``capacity``)."""

    def __init__(self, capacity: int = 1 << 20) -> None:
        self._values = np.empty(capacity)
        self._n = 0

    def add(self, value: float) -> None:
        if self._n < len(self._values):
            self._values[self._n] = value
            self._n += 1

    def summary(self, scale: float = 1.0, *, start: int = 0) -> dict[str, float]:
        """p50, p99, max and count of the values from index ``start`` on ({} if none)."""
        if self._n <= start:
            return {}
        v = self._values[start : self._n] * scale
        return {
            "p50": float(np.percentile(v, 50)),
            "p99": float(np.percentile(v, 99)),
            "max": float(v.max()),
            "n": int(self._n),
        }


def write_summary(path: Path | None, summary: dict[str, Any]) -> None:
    """Write a site's summary as JSON (NaN written as null)."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, np.generic):
            return clean(v.item())
        return v

    path.write_text(json.dumps(clean(summary), indent=2) + "\n")
