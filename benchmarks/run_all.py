"""Run every benchmark in turn; each prints its table and writes benchmarks/results/<name>.json.

    python -m benchmarks.run_all
"""

from __future__ import annotations

import runpy
import sys

BENCHMARKS = ("bench_mapping", "bench_protocol", "bench_robot", "bench_sites")


def main() -> None:
    for name in BENCHMARKS:
        print(f"\n=== benchmarks.{name}", flush=True)
        sys.argv = [name]
        runpy.run_module(f"benchmarks.{name}", run_name="__main__")


if __name__ == "__main__":
    main()
