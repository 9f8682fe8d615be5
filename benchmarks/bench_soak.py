"""Soak: a router and both sites for ten minutes, with and without ``--realtime``.

Runs ``telemap demo`` (pick-and-place, locally linear mapping, 20 ms each way, recording
on) and, while it runs, samples the resident memory (``VmRSS`` of ``/proc/PID/status``) of
every process of the demo: the router, both sites and each site's recording writer. At the
end it reads the sites' timing figures from their summaries.

Targets (issue 11): p99 period jitter ≤ 0.5 ms, overruns ≤ 0.1 % of ticks, longest overrun
streak ≤ 5, no hold (with ``--realtime``), and < 5 MB RSS growth per process after the
first minute.

``--mode lockstep`` runs the same demo on the lockstep clock (``--clock lockstep``: as
fast as the two sites go, about 2-3x real time here) to see the memory over a long
session in less wall time, e.g. ``--duration 7200`` for two simulated hours. Everything
a process keeps grows with the ticks and messages it handled, not with the wall clock, so
the samples are put on the simulated time axis (the loop's speed, from the sites'
summaries); its timing figures are not the realtime ones and are not reported.

    python -m benchmarks.bench_soak [--duration 600] [--mode both|realtime|plain|lockstep]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import (
    host_steal_s,
    memory_figures,
    print_table,
    rss_mb,
    write_results,
)

JITTER_P99_TARGET_MS = 0.5
OVERRUN_FRACTION_TARGET = 0.001
STREAK_TARGET = 5
GROWTH_TARGET_MB = 5.0
SAMPLE_EVERY_S = 5.0
SETTLE_S = 60.0
"""Growth is measured from this far into the run [s] (imports, buffers, caches settle)."""


def _children() -> dict[int, list[int]]:
    tree: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rpartition(")")[2].split()[1])
        tree.setdefault(ppid, []).append(int(entry))
    return tree


def _descendants(pid: int) -> list[int]:
    tree, out, todo = _children(), [], [pid]
    while todo:
        p = todo.pop()
        for c in tree.get(p, []):
            out.append(c)
            todo.append(c)
    return out


def _label(pid: int, labels: dict[int, str]) -> str | None:
    """``router``, ``local``, ``remote``, ``local-writer``, ``remote-writer`` or None."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        ppid = int(Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[1])
    except OSError:
        return None
    words = [a.decode(errors="replace") for a in argv]
    for name in ("router", "local", "remote"):
        if len(words) > 3 and words[1:4] == ["-m", "telemap", name]:
            return name
    if ppid in labels and labels[ppid] in ("local", "remote"):
        return f"{labels[ppid]}-writer"
    return None


def _on_sim_time(
    series: dict[str, list[tuple[float, float]]], wall_s: float, summary: dict[str, Any]
) -> dict[str, list[tuple[float, float]]]:
    """Lockstep: sample times [s of wall clock from the start] → simulated seconds.

    The loop ran for ``wall_s`` of the sites' lockstep (the slower site's) at the end of
    the run; before it came start-up (sampled at simulated time 0)."""
    timing = [summary["sites"][s]["timing"] for s in ("local", "remote")]
    loop_wall = max(float(t["lockstep"]["wall_s"]) for t in timing)
    sim = max(int(t["lockstep"]["ticks"]) / float(t["rate_hz"]) for t in timing)
    start = max(wall_s - loop_wall, 0.0)
    speed = sim / loop_wall if loop_wall > 0 else 1.0
    return {
        name: [(max(t - start, 0.0) * speed, rss) for t, rss in samples]
        for name, samples in series.items()
    }


def run(
    duration_s: float, realtime: bool, keep: Path | None = None, lockstep: bool = False
) -> dict[str, Any]:
    """One soak; returns the timing figures of both sites and the RSS of every process.

    ``keep``: run the demo under this directory and leave its run there (summary, events,
    recordings) to see what happened; by default a temporary directory, removed after.
    """
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
    where = contextlib.nullcontext(str(keep)) if keep is not None else tempfile.TemporaryDirectory()
    with where as tmp:
        cmd = [
            sys.executable, "-m", "telemap", "demo", "--duration", f"{duration_s}s",
            "--latency", "20ms", "--runs-dir", tmp, "--name", "soak" + ("-rt" if realtime else ""),
            "--quiet",
        ]  # fmt: skip
        if realtime:
            cmd.append("--realtime")
        if lockstep:
            cmd += ["--clock", "lockstep"]
        steal0 = host_steal_s()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        t0 = time.monotonic()
        labels: dict[int, str] = {}
        series: dict[str, list[tuple[float, float]]] = {}
        while proc.poll() is None:
            for pid in _descendants(proc.pid):
                if pid not in labels:
                    name = _label(pid, labels)
                    if name is None:
                        continue
                    labels[pid] = name
                rss = rss_mb(pid)
                if rss is not None:
                    series.setdefault(labels[pid], []).append((time.monotonic() - t0, rss))
            time.sleep(SAMPLE_EVERY_S)
        steal_s = host_steal_s() - steal0
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        path = Path(tmp) / ("soak" + ("-rt" if realtime else "")) / "summary.json"
        if not path.exists():
            raise SystemExit(f"the demo exited with {proc.returncode}:\n{err}")
        summary = json.loads(path.read_text())
        wall_s = time.monotonic() - t0
    if lockstep:
        series = _on_sim_time(series, wall_s, summary)
    out: dict[str, Any] = {"realtime": realtime, "holds": summary["holds"], "rss_mb": {}}
    out["clock"] = "lockstep" if lockstep else "real time"
    out["wall_s"] = wall_s
    out["demo_exit_code"] = proc.returncode  # 1 when a site overran its duration
    # CPU time the hypervisor gave to others while the VM wanted it, both CPUs [s]
    out["host_steal_s"] = steal_s
    out["realtime_warnings"] = [line for line in err.splitlines() if "realtime" in line]
    for site in ("local", "remote") if not lockstep else ():
        t = summary["sites"][site]["timing"]
        ticks = t["period_ms"]["n"]
        out[site] = {
            "ticks": ticks,
            "jitter_p99_ms": t["jitter_ms"]["p99"],
            "jitter_p99_after_warmup_ms": t["jitter_ms_after_warmup"]["p99"],
            "overruns": t["overruns"],
            "overruns_after_warmup": t["overruns_after_warmup"],
            "overrun_fraction_after_warmup": t["overruns_after_warmup"] / max(ticks, 1),
            "longest_overrun_streak": t["longest_overrun_streak"],
            "overrun_causes_after_warmup": t.get("overrun_causes_after_warmup"),
            "late_bursts_after_warmup": t.get("late_bursts_after_warmup"),
            "late_bursts_dropped": t.get("late_bursts_dropped"),
            "realtime": t.get("realtime"),
        }
    for name, samples in sorted(series.items()):
        out["rss_mb"][name] = memory_figures(samples, min(SETTLE_S, duration_s / 2))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=600.0, help="seconds per soak")
    parser.add_argument("--mode", choices=("both", "realtime", "plain", "lockstep"), default="both")
    parser.add_argument("--keep", type=Path, help="leave the demo runs (summaries, events) here")
    args = parser.parse_args()
    modes = {
        "both": ("realtime", "plain"),
        "realtime": ("realtime",),
        "plain": ("plain",),
        "lockstep": ("lockstep",),
    }[args.mode]
    results: dict[str, Any] = {"duration_s": args.duration}
    timing_rows, rss_rows = [], []
    for key in modes:
        r = run(args.duration, key == "realtime", args.keep, lockstep=key == "lockstep")
        results[key] = r
        for site in ("local", "remote") if key != "lockstep" else ():
            s = r[site]
            timing_rows.append([
                key, site, s["jitter_p99_ms"], s["jitter_p99_after_warmup_ms"],
                f"{s['overruns_after_warmup']}/{s['ticks']}",
                f"{100 * s['overrun_fraction_after_warmup']:.3f} %",
                s["longest_overrun_streak"], r["holds"][site],
                " ".join(f"{k} {v}" for k, v in (s["overrun_causes_after_warmup"] or {}).items()
                         if v),
            ])  # fmt: skip
        for name, m in r["rss_mb"].items():
            rss_rows.append([key, name, m["first"], m["settled"], m["last"],
                             m["growth_after_settle"], m["above_warmup_peak"],
                             m["slope_second_half_mb_per_min"]])  # fmt: skip
        print(f"[{key}] host steal during the run: {r['host_steal_s']:.2f} s of CPU")
        for site in ("local", "remote") if key != "lockstep" else ():
            bursts = sorted(r[site]["late_bursts_after_warmup"] or [], key=lambda b: -b["ticks"])
            if bursts:
                top = ", ".join(
                    f"{b['ticks']} at {b['start_s']:.1f}-{b['end_s']:.1f} s "
                    f"({' '.join(f'{c} {n}' for c, n in b['causes'].items())})"
                    for b in bursts[:5]
                )
                print(f"[{key}] {site}: largest bursts of late ticks: {top}")
        if key == "lockstep":
            print(f"[{key}] {args.duration:.0f} s simulated in {r['wall_s']:.0f} s of wall clock; "
                  f"memory on the simulated time axis; holds {r['holds']}")  # fmt: skip
        for line in r["realtime_warnings"]:
            print(f"[{key}] {line}")
    if timing_rows:
        print_table(
            f"soak: router + both sites, {args.duration:.0f} s, recording on (targets: p99 "
            f"jitter <= {JITTER_P99_TARGET_MS} ms, overruns <= {100 * OVERRUN_FRACTION_TARGET} "
            f"%, streak <= {STREAK_TARGET}, no hold)",
            ["mode", "site", "jitter p99 ms", "p99 after 3 s", "overruns after 3 s", "fraction",
             "longest streak", "holds", "late ticks by cause (core.late_ticks)"],
            timing_rows,
        )  # fmt: skip
    print_table(
        f"resident memory [MB] (target: growth < {GROWTH_TARGET_MB} MB after {SETTLE_S:.0f} s)",
        [
            "mode",
            "process",
            "first",
            f"at {SETTLE_S:.0f} s",
            "last",
            "growth",
            f"above the peak before {SETTLE_S:.0f} s",
            "MB/min, 2nd half",
        ],
        rss_rows,
    )
    results["targets"] = {
        "jitter_p99_ms": JITTER_P99_TARGET_MS,
        "overrun_fraction": OVERRUN_FRACTION_TARGET,
        "longest_streak": STREAK_TARGET,
        "rss_growth_mb": GROWTH_TARGET_MB,
    }
    name = "bench_soak" if args.duration >= 600 else "bench_soak_short"
    if args.mode == "lockstep":
        name += "_lockstep"
    write_results(name, results)


if __name__ == "__main__":
    main()
