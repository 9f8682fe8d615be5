"""The delay-stability boundary: the lockstep demo over one-way latencies, with and without
the passivity layer (issue 13).

For each scenario, latency and layer it runs ``telemap demo --clock lockstep`` (the paper's
gains kp = 300 N/m, kv = 10 N s/m) and keeps the ``stability`` object of its
``summary.json`` (:func:`telemap.core.summary.stability_object`): the oscillation index and
its envelope's growth per site, the rest window's last-second oscillation per site (when
the run has one), the channel's generated energy, ``unstable``, and the energy per port.
The scenarios: ``pick-and-place`` (the operator's hand drives the loop throughout) and
``free-space`` (one reach, then the hand lets go: the coupling alone moves the arms).
Then pick-and-place at ``--completion-latencies`` for ``--completion-duration``:
whether and when the task completes. Prints the rows and writes
``benchmarks/results/bench_stability.json``.

    python -m benchmarks.bench_stability [--latencies 0,200,400] [--duration 10s]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

LATENCIES_MS = (0, 10, 25, 40, 50, 60, 75, 100, 150, 200, 300, 400, 600, 1000)
OUT = Path(__file__).parent / "results" / "bench_stability.json"
ATTEMPTS = 3
"""Runs of one row until both sites ran to ``--duration`` (a site killed or timed out by
something else on the machine gives no row)."""


def run(scenario: str, latency_ms: int, layer: str, duration: str, runs: Path) -> dict[str, object]:
    name = f"{scenario}_l{latency_ms}_{layer}_{duration}"
    for _ in range(ATTEMPTS):  # lockstep: a run that ran to its end is the same every time
        subprocess.run(
            [sys.executable, "-m", "telemap", "demo", "--clock", "lockstep", "--duration",
             duration, "--scenario", scenario, "--latency", f"{latency_ms}ms", "--passivity",
             layer, "--no-record", "--runs-dir", str(runs), "--name", name, "--quiet"],
            check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        s = json.loads((runs / name / "summary.json").read_text())
        stopped = {k: v.get("timing", {}).get("stopped_by") for k, v in s["sites"].items()}
        if set(stopped.values()) == {"duration"}:
            break
    st = s["stability"]
    return {
        "scenario": scenario,
        "latency_ms": latency_ms,
        "layer": layer,
        "duration": duration,
        "index_local": st["oscillation_index"]["local"],
        "index_remote": st["oscillation_index"]["remote"],
        "growth_local": st["envelope_growth"]["local"],
        "growth_remote": st["envelope_growth"]["remote"],
        "channel_generated_j": st["channel_generated_j"],
        "unstable": st["unstable"],
        "verdict": st.get("verdict"),
        "rest": st.get("rest"),
        "energy": st["energy"],
        "tracking_error_rms_m": s["tracking_error_rms_m"],
        "task": s["task"],
        "stopped_by": stopped,
    }


def _mm(value: object) -> str:
    """A length [m] as mm, or n/a (a run that ended early has none)."""
    return f"{value * 1e3:6.1f} mm" if isinstance(value, (int, float)) else "   n/a"


def _rest(r: dict[str, Any]) -> str:
    """The rest window's last-second oscillation per site [mm/s], or the whole run's verdict."""
    rest = r.get("rest")
    if not rest:
        return "rest      n/a"
    return "rest " + "/".join(f"{rest[s]['last_m_s'] * 1e3:.1f}" for s in ("local", "remote"))


def _print(r: dict[str, Any]) -> None:
    task = r["task"]
    done = f"done at {task['duration_s']:.1f} s" if task.get("completed") else "not done"
    print(
        f"{r['scenario']:14s} {r['latency_ms']:5d} ms {r['layer']:5s} index "
        f"{r['index_local']:.3f}/{r['index_remote']:.3f} growth "
        f"{r['growth_local']:.2f}/{r['growth_remote']:.2f} {_rest(r)} mm/s channel "
        f"{r['channel_generated_j']:+7.2f} J unstable {r['unstable']!s:5s} rms "
        f"{_mm(r['tracking_error_rms_m'])} {done}"
        + ("" if set(r["stopped_by"].values()) == {"duration"} else f" stopped {r['stopped_by']}"),
        flush=True,
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--scenarios", default="pick-and-place,free-space")
    p.add_argument("--latencies", default=",".join(map(str, LATENCIES_MS)))
    p.add_argument("--layers", default="none,tdpa")
    p.add_argument("--duration", default="10s")
    p.add_argument("--completion-latencies", default="400,1000")
    p.add_argument("--completion-duration", default="30s")
    p.add_argument("--out", type=Path, default=OUT, help="where the rows go (JSON)")
    ns = p.parse_args()
    rows: list[dict[str, Any]] = []
    completion: list[dict[str, Any]] = []
    layers = ns.layers.split(",")
    ns.out.parent.mkdir(parents=True, exist_ok=True)

    def save() -> None:  # after every row: an interrupted sweep keeps what it measured
        doc = {"duration": ns.duration, "rows": rows, "completion": completion}
        ns.out.write_text(json.dumps(doc, indent=2) + "\n")

    with tempfile.TemporaryDirectory() as tmp:
        for scenario in ns.scenarios.split(","):
            for lat in (int(x) for x in ns.latencies.split(",")):
                for layer in layers:
                    rows.append(run(scenario, lat, layer, ns.duration, Path(tmp)))
                    _print(rows[-1])
                    save()
        for lat in (int(x) for x in ns.completion_latencies.split(",") if x):
            for layer in layers:
                completion.append(
                    run("pick-and-place", lat, layer, ns.completion_duration, Path(tmp))
                )
                _print(completion[-1])
                save()
    return 0


if __name__ == "__main__":
    sys.exit(main())
