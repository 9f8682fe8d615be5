"""Per-cell statistics of a sweep, and ``DIR/summary.json``.

For every cell and metric: the mean, the sample standard deviation, the half-width of the
95 % confidence interval of the mean (Student's t, n − 1 degrees of freedom) and the
number of trials with a finite value; and per cell the success rate. The task duration is
taken over the successful trials only (a failed trial has none). Wall-clock figures (wall
time, real-time factor) are left out, so the file is byte-identical for the same rows.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

METRICS = (
    "task_duration_s",
    "progress",
    "clutches",
    "path_length_local_m",
    "path_length_remote_m",
    "tracking_error_rms_m",
    "tracking_error_max_m",
    "drift_m",
    "coupling_force_peak_n",
    "coupling_force_rms_n",
    "channel_energy_j",
    "oscillation_index",
    "oscillation_growth",
    "latency_l2r_p50_ms",
    "latency_r2l_p50_ms",
    "round_trip_p50_ms",
    "drops",
    "holds",
    "safety_limit_ticks",
    "sim_time_s",
    "unstable",
    "rest_verdict",
    "rest_oscillation_m_s",
    "rest_settle_s",
    "stability_index_local",
    "stability_index_remote",
    "channel_generated_j",
    "energy_in_j_local",
    "energy_out_j_local",
    "energy_dissipated_j_local",
    "energy_in_j_remote",
    "energy_out_j_remote",
    "energy_dissipated_j_remote",
)
"""The metrics summarised per cell: every row column that is not configuration
(:data:`CELL_FIELDS`, :data:`ROW_IDENTITY`), ``success`` (the cell's ``success_rate``) or
:data:`WALL_CLOCK`. A bool is summarised as 0/1: the mean of ``unstable`` is the share of
the cell's trials the stability rule (:mod:`telemap.core.summary`) calls unstable."""
WALL_CLOCK = ("wall_time_s", "real_time_factor")
ROW_IDENTITY = ("trial", "seed", "cell", "key", "passivity", "clean_exit")
"""Row columns that name a trial rather than measure it (``passivity`` repeats the cell's
layer, as the sites reported it; ``clean_exit`` is a property of the run's processes)."""
CELL_FIELDS = (
    "scenario", "mapping", "latency_l2r_ms", "latency_r2l_ms", "jitter_ms", "jitter_dist",
    "loss", "layer", "clock", "time_limit_s", "settle_s", "until", "watchdog_ms",
)  # fmt: skip

# two-sided 95 % quantiles of Student's t for 1..30 degrees of freedom
_T95 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip


def t95(dof: int) -> float:
    """The two-sided 95 % quantile of Student's t with ``dof`` degrees of freedom."""
    return _T95[dof - 1] if dof <= len(_T95) else 1.96


def _round(x: float) -> float | None:
    return float(f"{x:.9g}") if math.isfinite(x) else None


def describe(values: list[float]) -> dict[str, Any]:
    """Mean, std, 95 % CI half-width and count of the finite ``values`` (None if n/a)."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    n = len(v)
    if n == 0:
        return {"mean": None, "std": None, "ci95": None, "n": 0}
    mean = math.fsum(v) / n
    std = math.sqrt(math.fsum((x - mean) ** 2 for x in v) / (n - 1)) if n > 1 else math.nan
    ci = t95(n - 1) * std / math.sqrt(n) if n > 1 else math.nan
    return {"mean": _round(mean), "std": _round(std), "ci95": _round(ci), "n": n}


def cell_stats(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The statistics of every cell, keyed by cell name (rows in key order: deterministic)."""
    cells: dict[str, list[dict[str, Any]]] = {}
    for r in sorted(rows, key=lambda r: (r["cell"], r["trial"], r["key"])):
        cells.setdefault(r["cell"], []).append(r)
    out: dict[str, dict[str, Any]] = {}
    for name in sorted(cells):
        rs = cells[name]
        ok = [bool(r["success"]) for r in rs]
        out[name] = {
            "config": {k: rs[0][k] for k in CELL_FIELDS},
            "trials": len(rs),
            "success_rate": _round(sum(ok) / len(ok)),
            "metrics": {m: describe([r.get(m, math.nan) for r in rs]) for m in METRICS},
        }
    return out


def write_summary(out_dir: Path, rows: list[dict[str, Any]], sweep_name: str, seed: int) -> Path:
    """Write ``DIR/summary.json`` (sorted keys, no wall-clock field)."""
    summary = {"sweep": sweep_name, "base_seed": seed, "cells": cell_stats(rows)}
    path = Path(out_dir) / "summary.json"
    path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return path
