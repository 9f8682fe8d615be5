"""Helpers shared by the benchmarks: timing loops, a table printer and the JSON writer."""

from __future__ import annotations

import json
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def time_per_call_s(fn: Callable[[], object], *, repeat: int = 7, min_time_s: float = 0.2) -> float:
    """Median over ``repeat`` rounds of the time per call of ``fn`` in [s].

    Each round calls ``fn`` enough times to last about ``min_time_s``.
    """
    n = 1
    while True:
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        dt = (time.perf_counter_ns() - t0) * 1e-9
        if dt >= min_time_s / 4 or n >= 1 << 24:
            break
        n *= 4
    n = max(1, int(n * min_time_s / max(dt, 1e-9) / 4))
    rounds = []
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        rounds.append((time.perf_counter_ns() - t0) * 1e-9 / n)
    return statistics.median(rounds)


def print_table(title: str, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Print an aligned plain-text table."""
    cells = [[str(h) for h in header]] + [[_fmt(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    print(f"\n{title}")
    for k, r in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))
        if k == 0:
            print("  ".join("-" * w for w in widths))


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def write_results(name: str, results: dict[str, Any]) -> Path:
    """Write ``results`` with machine facts to ``benchmarks/results/<name>.json``."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    payload = {
        "benchmark": name,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "results": results,
    }
    path.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")
    print(f"\nwrote {path}")
    return path


def host_steal_s() -> float:
    """The machine's steal time so far [s], all CPUs: CPU time the hypervisor gave to other
    guests while this one wanted it (``/proc/stat``, in USER_HZ ticks; 0 where absent)."""
    import os

    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    except OSError:
        return 0.0
    return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0


def rss_mb(pid: int) -> float | None:
    """Resident memory (``VmRSS``) of process ``pid`` [MB], or None when it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def memory_figures(samples: list[tuple[float, float]], settle_s: float) -> dict[str, Any]:
    """A process's resident memory over the run: growth after ``settle_s`` (the target's
    figure), growth above the highest value before it (what a warm-up that first frees, then
    refills its heap does not show) and the slope over the run's second half [MB/min] (a
    leak is a steady slope)."""
    settled = [rss for ts, rss in samples if ts >= settle_s] or [rss for _, rss in samples]
    warmup = [rss for ts, rss in samples if ts < settle_s] or [samples[0][1]]
    half = [(ts, rss) for ts, rss in samples if ts >= samples[-1][0] / 2]
    slope = float("nan")
    if len(half) >= 3 and half[-1][0] > half[0][0]:
        ts, rss = zip(*half, strict=True)
        slope = 60.0 * float(np.polyfit(ts, rss, 1)[0])
    return {
        "first": samples[0][1],
        "settled": settled[0],
        "last": samples[-1][1],
        "growth_after_settle": samples[-1][1] - settled[0],
        "above_warmup_peak": samples[-1][1] - max(warmup),
        "slope_second_half_mb_per_min": slope,
        "samples": [(round(ts, 1), round(rss, 2)) for ts, rss in samples],
    }
