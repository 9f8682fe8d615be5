"""Profile one site's control tick: both real sites in this process, ticked in turn.

Builds ``LocalSite`` and ``RemoteSite`` as ``telemap local``/``remote`` build them (real
MuJoCo arms, real Zenoh sessions on loopback, recording off), runs them until coupled,
then measures ``tick()`` of each for ``--ticks`` ticks and prints the per-site median and
p90 tick time, and (``--profile``) the functions that cost the most under cProfile.

    python tools/profile_tick.py --ticks 3000 [--profile] [--scenario pick-and-place] [--record DIR]

Not a benchmark of the loop (no pacing, no second process); a tool to see where a tick's
time goes.
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import pstats
import sys
import time
from pathlib import Path

from telemap.cli.processes import free_port
from telemap.cli.runner import site_in_process


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ticks", type=int, default=3000)
    p.add_argument("--profile", action="store_true")
    p.add_argument("--scenario", default="pick-and-place")
    p.add_argument("--top", type=int, default=35)
    p.add_argument("--record", metavar="DIR", help="record both sites into DIR (default: off)")
    args = p.parse_args(argv)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    extra = ["--scenario", args.scenario]
    if args.record:
        Path(args.record).mkdir(parents=True, exist_ok=True)
    common = ["--mode", "peer", "--session", "profile", *extra]

    def recording(site: str) -> list[str]:
        return (
            ["--record", str(Path(args.record) / f"{site}.rrd")] if args.record else ["--no-record"]
        )

    with (
        site_in_process(["remote", "--listen", endpoint, *common, *recording("remote")]) as remote,
        site_in_process(["local", "--connect", endpoint, *common, *recording("local")]) as local,
    ):
        sites = (local, remote)
        for _ in range(20000):  # until both are coupled (about 1 s of ticks)
            for s in sites:
                s.tick(time.monotonic_ns())
            time.sleep(2e-4)
            if all(s.engagement.coupled for s in sites) and local.ticks > 1500:
                break
        else:
            print("the sites did not couple", file=sys.stderr)
            return 1
        times: dict[str, list[int]] = {"local": [], "remote": []}
        collections: dict[int, list[int]] = {0: [], 1: [], 2: []}
        started: list[int] = [0]

        def on_gc(phase: str, info: dict[str, int]) -> None:
            if phase == "start":
                started[0] = time.perf_counter_ns()
            else:
                collections[info["generation"]].append(time.perf_counter_ns() - started[0])

        gc.callbacks.append(on_gc)
        prof = cProfile.Profile() if args.profile else None
        for _ in range(args.ticks):
            for s in sites:
                t0 = time.perf_counter_ns()
                if prof is not None:
                    prof.enable()
                s.tick(time.monotonic_ns())
                if prof is not None:
                    prof.disable()
                times[s.site].append(time.perf_counter_ns() - t0)
            time.sleep(2e-4)
        for site, ts in times.items():
            ts.sort()
            print(
                f"{site}: tick median {ts[len(ts) // 2] / 1e3:.1f} µs, "
                f"p90 {ts[int(len(ts) * 0.9)] / 1e3:.1f} µs ({len(ts)} ticks)"
            )
        gc.callbacks.remove(on_gc)
        for gen, ds in collections.items():
            if ds:
                print(
                    f"gc gen {gen}: {len(ds)} collections, max {max(ds) / 1e3:.0f} µs, "
                    f"total {sum(ds) / 1e3:.0f} µs"
                )
        if prof is not None:
            stats = pstats.Stats(prof)
            stats.sort_stats("tottime").print_stats(args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
