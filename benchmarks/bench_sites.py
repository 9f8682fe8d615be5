"""Loop timing of the whole system: a router and both sites together on this machine.

Runs ``telemap demo`` (pick-and-place, locally linear mapping, 20 ms each way, recording
on) and reads the sites' own timing figures from their summaries: tick work, period, the
jitter |period − 1 ms|, overruns and the longest run of consecutive overruns (a cascade).

Target (issue 5): p99 period jitter ≤ 0.5 ms and no overrun cascades.

    python -m benchmarks.bench_sites [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from benchmarks._common import print_table, write_results

JITTER_P99_TARGET_MS = 0.5


def run(duration_s: float, record: bool) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            "-m",
            "telemap",
            "demo",
            "--duration",
            f"{duration_s}s",
            "--latency",
            "20ms",
            "--runs-dir",
            tmp,
            "--name",
            "bench",
            "--quiet",
        ]
        if not record:
            cmd.append("--no-record")
        subprocess.run(cmd, check=True, capture_output=True)
        summary = json.loads((Path(tmp) / "bench" / "summary.json").read_text())
    out: dict[str, Any] = {}
    for site in ("local", "remote"):
        t = summary["sites"][site]["timing"]
        out[site] = {
            "work_p50_ms": t["work_ms"]["p50"],
            "work_p99_ms": t["work_ms"]["p99"],
            "period_p50_ms": t["period_ms"]["p50"],
            "period_p99_ms": t["period_ms"]["p99"],
            "jitter_p50_ms": t["jitter_ms"]["p50"],
            "jitter_p99_ms": t["jitter_ms"]["p99"],
            "overruns": t["overruns"],
            "ticks": t["period_ms"]["n"],
            "longest_overrun_streak": t["longest_overrun_streak"],
            "jitter_p99_after_warmup_ms": t["jitter_ms_after_warmup"]["p99"],
            "overruns_after_warmup": t["overruns_after_warmup"],
            "warmup_s": t["warmup_s"],
        }
    out["latency_ms"] = summary["latency_ms"]
    out["task_completed"] = summary["task"]["completed"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=20.0)
    args = parser.parse_args()
    results: dict[str, Any] = {}
    rows = []
    for record in (True, False):
        key = "recording" if record else "no_recording"
        r = run(args.duration, record)
        results[key] = r
        for site in ("local", "remote"):
            s = r[site]
            rows.append([
                key, site, s["work_p50_ms"], s["work_p99_ms"], s["jitter_p99_ms"],
                s["jitter_p99_after_warmup_ms"], f"{s['overruns']}/{s['ticks']}",
                s["overruns_after_warmup"], s["longest_overrun_streak"],
            ])  # fmt: skip
    print_table(
        f"router + both sites on this machine, {args.duration:.0f} s each "
        f"(target: p99 jitter <= {JITTER_P99_TARGET_MS} ms, no cascades)",
        ["mode", "site", "work p50 ms", "work p99 ms", "jitter p99 ms",
         "p99 after 3 s", "overruns", "after 3 s", "longest streak"],
        rows,
    )  # fmt: skip
    results["target_jitter_p99_ms"] = JITTER_P99_TARGET_MS
    results["duration_s"] = args.duration
    write_results("bench_sites", results)


if __name__ == "__main__":
    main()
