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
        try:
            runpy.run_module(f"benchmarks.{name}", run_name="__main__")
        except SystemExit as exc:  # a benchmark's main() may end with sys.exit
            if exc.code not in (None, 0):
                raise


if __name__ == "__main__":
    main()
