"""Speed of the lockstep clock: simulated seconds per wall second, recording off.

Pick-and-place with the locally linear mapping and the virtual operator, at 0 ms and at
20 ms one-way delay, in the two topologies telemap runs lockstep in:

- ``trial``: an experiment trial (:func:`telemap.cli.experiment.trial.run_trial`), the two
  sites as Zenoh peers on loopback over Zenoh's low-latency transport, no router; it ends
  ``settle`` after the task is done.
- ``demo``: ``telemap demo --clock lockstep`` (a router and both sites, the sites its
  clients) for ``--duration`` of simulated time.

The two alternate run by run (the VM's speed drifts by tens of percent within minutes:
back-to-back blocks would compare the drift). Reported, as the range over ``--repeat``
runs: the loop's speed (``timing.lockstep.speed_x_real_time``: simulated time over the
loop's wall time, the slower site's) and the whole run's (process start-up included);
then, for the trial, each site's ticks per second and where its ticks' wall time goes
(``timing.phases_ms``: the tick's parts, the wait for the peer's frame, the rest).
Targets (issue 12): a pick-and-place trial >= 5x real time at 20 ms, >= 3x at 0 ms.

python -m benchmarks.bench_lockstep [--repeat 3] [--duration 10]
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
from telemap.core.site_base import TICK_PHASES

TARGETS = {"0ms": 3.0, "20ms": 5.0}
TOPOLOGIES = ("trial", "demo")
SITES = ("local", "remote")


def _figures(summary: dict[str, Any], sim_s: float, wall: float) -> dict[str, float]:
    sites = [summary["sites"][s] for s in SITES]
    out = {
        "loop_speed_x": min(s["timing"]["lockstep"]["speed_x_real_time"] for s in sites),
        "run_speed_x": sim_s / wall,
        "work_p50_ms": max(s["timing"]["work_ms"]["p50"] for s in sites),
        "tick_wait_p50_ms": max(s["timing"]["lockstep"]["wait_ms"]["p50"] for s in sites),
    }
    for name, s in zip(SITES, sites, strict=True):
        lockstep = s["timing"]["lockstep"]
        out[f"{name}_ticks_per_s"] = lockstep["ticks"] / lockstep["wall_s"]
        # where a tick's wall time goes, mean per tick (core.loop: the tick's parts, the
        # wait for the peer's frame, the rest of the loop)
        for phase, ms in s["timing"]["phases_ms"].items():
            out[f"{name}_{phase}_ms"] = ms
    return out


def _demo(latency: str, duration_s: float, out: Path, name: str) -> dict[str, float]:
    cmd = [
        sys.executable, "-m", "telemap", "demo", "--clock", "lockstep", "--no-record",
        "--duration", f"{duration_s:g}s", "--latency", latency, "--runs-dir", str(out),
        "--name", name, "--quiet",
    ]  # fmt: skip
    t0 = time.monotonic()
    subprocess.run(cmd, check=True, capture_output=True, env=dict(os.environ))
    wall = time.monotonic() - t0
    return _figures(json.loads((out / name / "summary.json").read_text()), duration_s, wall)


def _trial(latency: str, duration_s: float, out: Path, name: str) -> dict[str, float]:
    from telemap.cli.experiment.sweep import build_sweep
    from telemap.cli.experiment.trial import run_trial, trial_dir

    sweep = build_sweep(
        {"name": name, "latency": [latency], "time_limit": {"pick-and-place": f"{duration_s:g}s"}}
    )
    config = sweep.trials[0]
    t0 = time.monotonic()
    row = run_trial(config, out / name)
    wall = time.monotonic() - t0
    summary = json.loads((trial_dir(out / name, config, False) / "summary.json").read_text())
    return _figures(summary, float(row["sim_time_s"]), wall)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--duration", type=float, default=10.0)
    ns = parser.parse_args()
    results: dict[str, Any] = {
        "duration_s": ns.duration,
        "repeat": ns.repeat,
        "load_average_1min_before": os.getloadavg()[0],
        "targets_x": TARGETS,
    }
    rows = []
    runs: dict[tuple[str, str], list[dict[str, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(ns.repeat):
            for latency in TARGETS:
                for topo in TOPOLOGIES:
                    run = _trial if topo == "trial" else _demo
                    name = f"{topo}-{latency}-{i}"
                    runs.setdefault((topo, latency), []).append(
                        run(latency, ns.duration, Path(tmp), name)
                    )
    for topo in TOPOLOGIES:
        for latency in TARGETS:
            got = runs[(topo, latency)]
            entry: dict[str, Any] = {
                k: [min(r[k] for r in got), max(r[k] for r in got)] for k in got[0]
            }
            entry["meets_target"] = entry["loop_speed_x"][0] >= TARGETS[latency]
            results.setdefault(topo, {})[latency] = entry
            verdict = "met" if entry["meets_target"] else "NOT met"
            rows.append([
                topo, latency,
                "{:.2f}-{:.2f}".format(*entry["loop_speed_x"]),
                "{:.2f}-{:.2f}".format(*entry["run_speed_x"]),
                "{:.3f}-{:.3f}".format(*entry["work_p50_ms"]),
                "{:.3f}-{:.3f}".format(*entry["tick_wait_p50_ms"]),
                f">= {TARGETS[latency]:g}x: {verdict}" if topo == "trial" else "",
            ])  # fmt: skip
    results["load_average_1min_after"] = os.getloadavg()[0]
    columns = [(latency, site) for latency in TARGETS for site in SITES]
    where = [["ticks/s"] + [
        "{:.0f}-{:.0f}".format(*results["trial"][lat][f"{site}_ticks_per_s"])
        for lat, site in columns
    ]]  # fmt: skip
    for phase in (*TICK_PHASES, "deliver", "wait", "rest", "loop"):
        where.append([phase] + [
            "{:.3f}-{:.3f}".format(*results["trial"][lat][f"{site}_{phase}_ms"])
            for lat, site in columns
        ])  # fmt: skip
    print_table(
        f"lockstep speed, pick-and-place, {ns.duration:g} s simulated, {ns.repeat} runs "
        "(min-max)",
        ["topology", "one-way", "loop x real time", "run x (start-up incl.)", "tick work p50 [ms]",
         "tick wait p50 [ms]", "target"],
        rows,
    )  # fmt: skip
    print_table(
        "where a trial's tick goes: ticks/s per site, then mean wall time per tick [ms] "
        "(min-max over the runs; deliver = the peer's messages due, wait = blocked for its frame)",
        ["", *(f"{site} {lat}" for lat, site in columns)],
        where,
    )  # fmt: skip
    write_results("bench_lockstep", results)


if __name__ == "__main__":
    main()
