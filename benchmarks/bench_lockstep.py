"""Speed of the lockstep clock: simulated seconds per wall second, recording off.

Runs ``telemap demo --clock lockstep`` (a router and both sites as processes on loopback,
pick-and-place with the locally linear mapping and the virtual operator) for ``--duration``
of simulated time at 0 ms and at 20 ms one-way delay, ``--repeat`` times each, and reports
the loop's speed (``timing.lockstep.speed_x_real_time``: simulated time over the loop's
wall time, the slower site's) and the whole run's (process start-up included), as the
range over the repetitions. Targets (issue 12): >= 5x real time at 20 ms, >= 3x at 0 ms.

python -m benchmarks.bench_lockstep [--repeat 3] [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import print_table, write_results

TARGETS = {"0ms": 3.0, "20ms": 5.0}


def _run(latency: str, duration_s: float, out: Path, name: str) -> dict[str, float]:
    cmd = [
        sys.executable, "-m", "telemap", "demo", "--clock", "lockstep", "--no-record",
        "--duration", f"{duration_s:g}s", "--latency", latency, "--runs-dir", str(out),
        "--name", name, "--quiet",
    ]  # fmt: skip
    t0 = time.monotonic()
    subprocess.run(cmd, check=True, capture_output=True, env=dict(os.environ))
    wall = time.monotonic() - t0
    summary = json.loads((out / name / "summary.json").read_text())
    speeds = [summary["sites"][s]["timing"]["lockstep"]["speed_x_real_time"]
              for s in ("local", "remote")]  # fmt: skip
    waits = [summary["sites"][s]["timing"]["lockstep"]["wait_ms"]["p50"]
             for s in ("local", "remote")]  # fmt: skip
    work = [summary["sites"][s]["timing"]["work_ms"]["p50"] for s in ("local", "remote")]
    return {
        "loop_speed_x": min(speeds),
        "run_speed_x": duration_s / wall,
        "work_p50_ms": max(work),
        "tick_wait_p50_ms": max(waits),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--duration", type=float, default=20.0)
    ns = parser.parse_args()
    results: dict[str, Any] = {
        "duration_s": ns.duration,
        "repeat": ns.repeat,
        "load_average_1min_before": os.getloadavg()[0],
        "targets_x": TARGETS,
    }
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for latency in TARGETS:
            runs = [
                _run(latency, ns.duration, Path(tmp), f"{latency}-{i}") for i in range(ns.repeat)
            ]
            entry = {k: [min(r[k] for r in runs), max(r[k] for r in runs)] for k in runs[0]}
            entry["meets_target"] = entry["loop_speed_x"][0] >= TARGETS[latency]
            results[latency] = entry
            rows.append([
                latency,
                "{:.2f}-{:.2f}".format(*entry["loop_speed_x"]),
                "{:.2f}-{:.2f}".format(*entry["run_speed_x"]),
                "{:.3f}-{:.3f}".format(*entry["work_p50_ms"]),
                "{:.3f}-{:.3f}".format(*entry["tick_wait_p50_ms"]),
                f">= {TARGETS[latency]:g}x: {'met' if entry['meets_target'] else 'NOT met'}",
            ])  # fmt: skip
    results["load_average_1min_after"] = os.getloadavg()[0]
    print_table(
        f"lockstep speed, pick-and-place, {ns.duration:g} s simulated, {ns.repeat} runs "
        "(min-max)",
        ["one-way", "loop x real time", "run x (start-up incl.)", "tick work p50 [ms]",
         "tick wait p50 [ms]", "target"],
        rows,
    )  # fmt: skip
    write_results("bench_lockstep", results)


if __name__ == "__main__":
    main()
