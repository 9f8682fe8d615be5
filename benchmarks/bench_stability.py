"""The delay-stability boundary: the lockstep demo over one-way latencies, with and without
the passivity layer (issue 13).

For each latency and layer it runs ``telemap demo --clock lockstep`` (pick-and-place, the
paper's gains kp = 300 N/m, kv = 10 N s/m) and keeps the ``stability`` object of its
``summary.json`` (:func:`telemap.core.summary.stability_object`): the oscillation index per
site, the channel's generated energy, ``unstable``, and the energy per port. Prints a
table and writes ``benchmarks/results/bench_stability.json``.

    python benchmarks/bench_stability.py [--latencies 0,200,400] [--duration 10s]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

LATENCIES_MS = (0, 10, 25, 40, 50, 60, 75, 100, 150, 200, 300, 400, 600, 1000)
OUT = Path(__file__).parent / "results" / "bench_stability.json"


def run(latency_ms: int, layer: str, duration: str, runs: Path) -> dict[str, object]:
    name = f"l{latency_ms}_{layer}"
    subprocess.run(
        [sys.executable, "-m", "telemap", "demo", "--clock", "lockstep", "--duration", duration,
         "--latency", f"{latency_ms}ms", "--passivity", layer, "--no-record",
         "--runs-dir", str(runs), "--name", name, "--quiet"],
        check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    s = json.loads((runs / name / "summary.json").read_text())
    st = s["stability"]
    return {
        "latency_ms": latency_ms,
        "layer": layer,
        "index_local": st["oscillation_index"]["local"],
        "index_remote": st["oscillation_index"]["remote"],
        "channel_generated_j": st["channel_generated_j"],
        "unstable": st["unstable"],
        "energy": st["energy"],
        "tracking_error_rms_m": s["tracking_error_rms_m"],
        "task_progress": s["task"].get("progress"),
    }


def _mm(value: object) -> str:
    """A length [m] as mm, or n/a (a run that ended early has none)."""
    return f"{value * 1e3:6.1f} mm" if isinstance(value, (int, float)) else "   n/a"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--latencies", default=",".join(map(str, LATENCIES_MS)))
    p.add_argument("--layers", default="none,tdpa")
    p.add_argument("--duration", default="10s")
    ns = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for lat in (int(x) for x in ns.latencies.split(",")):
            for layer in ns.layers.split(","):
                r = run(lat, layer, ns.duration, Path(tmp))
                rows.append(r)
                print(
                    f"{lat:5d} ms {layer:5s} index local {r['index_local']:.3f} remote "
                    f"{r['index_remote']:.3f} channel {r['channel_generated_j']:+7.2f} J "
                    f"unstable {r['unstable']!s:5s} rms {_mm(r['tracking_error_rms_m'])}",
                    flush=True,
                )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"duration": ns.duration, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
