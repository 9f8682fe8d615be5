"""Throughput of ``telemap experiment`` on this machine (the sweep's lockstep clock, recording off).

Runs N trials of the fig7 sweep's cell A (pick-and-place, locally linear, 0 ms) with the
local pool at 1 and 2 workers (and on a local Ray instance of 1 and 2 CPUs when Ray is
installed): wall time per trial and simulated seconds per wall second.

python -m benchmarks.bench_experiment [--trials 4] [--ray]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import print_table, write_results

ROOT = Path(__file__).resolve().parents[1]


def _measure(run: Any, trials: list[dict[str, Any]], out: Path) -> dict[str, float]:
    rows: list[dict[str, Any]] = []
    errors: list[str] = []
    t0 = time.monotonic()
    run(trials, out, rows.append, lambda c, why: errors.append(why))
    wall = time.monotonic() - t0
    sim = sum(r["sim_time_s"] for r in rows)
    return {
        "trials": len(rows),
        "errors": len(errors),
        "wall_s": wall,
        "wall_per_trial_s": wall / max(1, len(rows)),
        "sim_s": sim,
        "sim_per_wall": sim / wall,
        "success": sum(bool(r["success"]) for r in rows) / max(1, len(rows)),
    }


def main() -> None:
    from telemap.cli.experiment.executors import run_local, run_ray
    from telemap.cli.experiment.sweep import load_sweep

    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--ray", action="store_true", help="also on a local Ray instance")
    ns = parser.parse_args()
    sweep = load_sweep(ROOT / "experiments" / "fig7.toml", {"trials": ns.trials})
    cell = sweep.cells[0]
    trials = [t for t in sweep.trials if t["cell"] == cell]
    results: dict[str, Any] = {"cell": cell, "runs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            out = Path(tmp) / f"pool{workers}"
            results["runs"][f"pool-{workers}"] = _measure(
                lambda t, o, r, e, w=workers: run_local(t, o, False, w, r, e), trials, out
            )
        if ns.ray:
            import ray

            for cpus in (1, 2):
                ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
                try:
                    results["runs"][f"ray-{cpus}"] = _measure(
                        lambda t, o, r, e: run_ray(t, o, False, "local", r, e),
                        trials, Path(tmp) / f"ray{cpus}",
                    )  # fmt: skip
                finally:
                    ray.shutdown()
    rows = [
        [name, r["trials"], r["wall_s"], r["wall_per_trial_s"], r["sim_per_wall"], r["success"]]
        for name, r in results["runs"].items()
    ]
    print_table(
        f"telemap experiment throughput, {cell}",
        ["executor", "trials", "wall [s]", "wall/trial [s]", "sim s per wall s", "success"],
        rows,
    )
    write_results("bench_experiment", results)


if __name__ == "__main__":
    main()
