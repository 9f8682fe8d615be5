"""A site's summary figures: tracking error, drops of both directions, NaN-free JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from telemap.core.summary import Percentiles, TrackingError, dropped_both_ways, write_summary


def test_tracking_error_is_nan_until_a_sample_then_rms_max_and_last() -> None:
    err = TrackingError()
    assert math.isnan(err.rms_m)
    assert math.isnan(err.max_m)
    assert math.isnan(err.last_m)
    for e in (0.003, 0.004, 0.001):
        err.add(e)
    assert err.rms_m == np.sqrt((0.003**2 + 0.004**2 + 0.001**2) / 3)
    assert err.max_m == 0.004
    assert err.last_m == 0.001  # the drift left at the end


def test_drops_of_both_directions_add_up_per_reason() -> None:
    out = dropped_both_ways({"stale": 2, "decode": 1}, {"stale": 3, "injected": 4})
    assert out == {"stale": 5, "decode": 1, "injected": 4}


def test_percentiles_keep_the_first_capacity_values() -> None:
    p = Percentiles(4)
    for v in (1.0, 2.0, 3.0, 4.0, 100.0):
        p.add(v)
    s = p.summary()
    assert s["max"] == 4.0
    assert s["n"] == 4
    assert p.summary(start=4) == {}


def test_the_summary_file_writes_nan_as_null(tmp_path: Path) -> None:
    path = tmp_path / "run" / "local.json"
    write_summary(path, {"rms": math.nan, "n": np.int64(3), "xs": (1.0, math.inf)})
    assert json.loads(path.read_text()) == {"rms": None, "n": 3, "xs": [1.0, None]}
