"""Multi-host figures without Docker: round trip through delayed links, recovery times.

The router and each site in its own network namespace (``tests/netlab.py``: veth pairs,
198.18.x addresses that exist only inside the namespaces), each site a Zenoh client
connecting to the router's address on its own link. Needs root, iproute2 and iptables.

1. Round trip: the sites' summaries (``round_trip_ms``, ``latency_from_peer_ms``) with
   each site connected directly, through a delay proxy adding nothing, 20 ms and
   20 ± 2 ms each way (``tests/delay_proxy.py``, seeded) on both links: a round trip
   crosses four delayed hops, a one-way trip two.
2. A cut of the local link (iptables DROP both ways, 0.3 s): from the restore to both
   sites coupling again (``-> engaging``) and engaged (the ramp done).
3. The router ``kill -9``-ed and started again 1.5 s later, three times: from the moment
   it accepts connections again (a probe in the router's namespace connecting every 2 ms)
   to each site seeing its peer again, coupling again and being engaged again. The moments
   are when the sites' event lines reached their log files (followed every 5 ms); each
   event's own stamp is simulated time, which falls behind the wall clock when a loop
   stalls on a loaded machine, so it cannot be set against the router's restart.

    python -m benchmarks.bench_netns [--duration 4]

Results in ``benchmarks/results/bench_netns.json``; figures vary with the load.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

from benchmarks._common import print_table, write_results
from tests import netlab  # the namespaces and processes (run from the checkout)

SITES = ("local", "remote")
PROBE = """
import socket, sys, time
while True:
    try:
        socket.create_connection(("127.0.0.1", int(sys.argv[1])), timeout=0.05).close()
    except OSError:
        time.sleep(0.002)
        continue
    print(time.monotonic(), flush=True)
    break
"""


def _session(tag: str) -> str:
    return f"{tag}{uuid.uuid4().hex[:6]}"


def round_trip(run_dir: Path, proxy: tuple[float, float] | None, duration_s: float) -> Any:
    """Both sites for ``duration_s``, through delay proxies ``(delay, jitter)`` [ms] or not."""
    with netlab.lab("b") as lab:
        rig = netlab.Rig(lab, run_dir, _session("br"))
        proxies = []
        try:
            rig.start_router()
            for k, site in enumerate(SITES):
                port = rig.port
                if proxy is not None:
                    port = 7500 + k
                    proxies.append(lab.delay_proxy(site, port, rig.port, *proxy))
                rig.start_site(site, "--duration", f"{duration_s}s", port=port)
            codes = [rig.wait_exit(site, timeout_s=300) for site in SITES]
            if codes != [0, 0]:
                raise RuntimeError(f"sites exited with {codes}; logs in {run_dir}")
        finally:
            for p in proxies:
                p.terminate()
                p.wait(timeout=10)
            rig.close()
    out = {}
    for site in SITES:
        s = rig.summary(site)
        rtt, age = s["round_trip_ms"], s["latency_from_peer_ms"]
        out[site] = {
            "round_trip_ms": {k: rtt[k] for k in ("p50", "p99", "min", "max", "count")},
            "one_way_ms": {k: age[k] for k in ("p50", "p99", "min", "max", "count")},
            "holds": s["holds"],
        }
    return out


def _stamp(log: netlab.Log, text: str, after: int, timeout_s: float = 120.0) -> tuple[int, float]:
    i = log.wait(text, after=after, timeout_s=timeout_s)
    return i, log.lines[i][0]


def _wait_engaged(rig: netlab.Rig, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        done = [netlab.phases(rig.logs[s].texts()) for s in SITES]
        if all(c and c[-1][2] == "engaged" for c in done):
            return
        if time.monotonic() > deadline:
            raise RuntimeError("the sites did not end engaged")
        time.sleep(0.05)


def faults(run_dir: Path, restarts: int) -> Any:
    """One pair of sites: a 0.3 s cut, then ``restarts`` router restarts; recovery times."""
    with netlab.lab("c") as lab:
        rig = netlab.Rig(lab, run_dir, _session("bf"))
        try:
            rig.start_router()
            for site in SITES:
                rig.start_site(site)
            for site in SITES:
                rig.logs[site].wait("-> engaged", timeout_s=180)
            time.sleep(1.0)
            _wait_engaged(rig)

            mark = {s: rig.logs[s].mark() for s in SITES}
            lab.cut("local")
            time.sleep(0.3)
            lab.restore("local")
            restored = time.monotonic()
            cut: dict[str, Any] = {}
            for site in SITES:
                log = rig.logs[site]
                hold, _ = _stamp(log, "-> holding", mark[site])
                engaging, t_engaging = _stamp(log, "-> engaging", hold)
                _, t_engaged = _stamp(log, "-> engaged", engaging)
                cut[site] = {"engaging_s": t_engaging - restored, "engaged_s": t_engaged - restored}

            rounds = []
            for _ in range(restarts):
                time.sleep(1.0)
                _wait_engaged(rig)
                mark = {s: rig.logs[s].mark() for s in SITES}
                rig.kill_router()
                probe = lab.popen(
                    "router", [sys.executable, "-c", PROBE, str(rig.port)], stdout=subprocess.PIPE
                )
                time.sleep(1.5)
                started = time.monotonic()
                printed = rig.start_router()
                assert probe.stdout is not None
                listening = float(probe.stdout.readline())
                probe.wait(timeout=10)
                one: dict[str, Any] = {
                    "router_start_to_listening_s": listening - started,
                    "listening_to_printed_s": printed - listening,
                }
                for site in SITES:
                    log = rig.logs[site]
                    gone, _ = _stamp(log, "is gone (liveliness)", mark[site])
                    appeared, t_appeared = _stamp(log, "appeared", gone)
                    engaging, t_engaging = _stamp(log, "-> engaging", appeared)
                    _, t_engaged = _stamp(log, "-> engaged", engaging)
                    one[site] = {
                        "peer_appeared_s": t_appeared - listening,
                        "engaging_s": t_engaging - listening,
                        "engaged_s": t_engaged - listening,
                    }
                one["both_engaging_s"] = max(one[s]["engaging_s"] for s in SITES)
                one["both_engaged_s"] = max(one[s]["engaged_s"] for s in SITES)
                rounds.append(one)
            time.sleep(0.5)
            for site in SITES:
                rig.stop(site)
        finally:
            rig.close()
    summaries = {s: rig.summary(s) for s in SITES}
    return {
        "cut": cut,
        "cut_both_engaging_s": max(cut[s]["engaging_s"] for s in SITES),
        "cut_both_engaged_s": max(cut[s]["engaged_s"] for s in SITES),
        "restarts": rounds,
        "dropped": {s: summaries[s]["dropped"] for s in SITES},
        "holds_by_reason": {s: summaries[s]["holds_by_reason"] for s in SITES},
        "reengagement": {s: summaries[s]["reengagement"] for s in SITES},
    }


def main() -> int:
    p = argparse.ArgumentParser(prog="bench_netns", description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=4.0, help="seconds per round-trip run")
    p.add_argument("--restarts", type=int, default=3)
    a = p.parse_args()
    why = netlab.unavailable()
    if why is not None:
        print(f"bench_netns: skipped: {why}")
        return 0
    load_before = os.getloadavg()
    results: dict[str, Any] = {"load_average_before": load_before, "round_trip": {}}
    with tempfile.TemporaryDirectory(prefix="bench_netns_") as tmp:
        cases: dict[str, tuple[float, float] | None] = {
            "direct": None, "proxy 0 ms": (0.0, 0.0), "proxy 20 ms": (20.0, 0.0),
            "proxy 20 ± 2 ms": (20.0, 2.0),
        }  # fmt: skip
        for k, (name, proxy) in enumerate(cases.items()):
            results["round_trip"][name] = round_trip(Path(tmp) / f"rt{k}", proxy, a.duration)
        results["faults"] = faults(Path(tmp) / "faults", a.restarts)
    results["load_average_after"] = os.getloadavg()

    rows = []
    for name, r in results["round_trip"].items():
        for site in SITES:
            rt, ow = r[site]["round_trip_ms"], r[site]["one_way_ms"]
            rows.append([name, site, rt["p50"], rt["p99"], rt["min"], ow["p50"], ow["min"]])
    print_table(
        "round trip and one way (ms), from the sites' summaries",
        ["link", "site", "rtt p50", "rtt p99", "rtt min", "one-way p50", "one-way min"],
        rows,
    )
    f = results["faults"]
    rows = [["cut 0.3 s (from restore)", f["cut_both_engaging_s"], f["cut_both_engaged_s"], ""]]
    for k, r in enumerate(f["restarts"]):
        appeared = max(r[s]["peer_appeared_s"] for s in SITES)
        rows.append([f"router restart {k + 1} (from listening)", r["both_engaging_s"],
                     r["both_engaged_s"], appeared])  # fmt: skip
    print_table(
        "recovery (s, wall clock): both sites coupling again / engaged (ramp done)",
        ["fault", "both engaging", "both engaged", "both saw the peer"],
        rows,
    )
    engaged = [r["both_engaged_s"] for r in f["restarts"]]
    engaging = [r["both_engaging_s"] for r in f["restarts"]]
    if engaged:
        f["restart_both_engaged_range_s"] = [min(engaged), max(engaged)]
        f["restart_both_engaging_range_s"] = [min(engaging), max(engaging)]
        print(f"\nrouter back -> both coupled again {min(engaging):.2f}–{max(engaging):.2f} s, "
              f"both engaged {min(engaged):.2f}–{max(engaged):.2f} s over {len(engaged)} "
              f"restarts (load average {load_before[0]:.1f} before)")  # fmt: skip
    print("dropped", f["dropped"], "holds", f["holds_by_reason"])
    write_results("bench_netns", results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
