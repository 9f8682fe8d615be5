"""Helpers shared by the benchmarks: timing loops, a table printer and the JSON writer."""

from __future__ import annotations

import json
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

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
