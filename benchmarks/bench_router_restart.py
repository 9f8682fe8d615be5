"""Recovery from a router restart: how soon both sites are coupled again.

Starts a router and both sites (client mode, recording off) on loopback, waits until they
are engaged, kills the router (SIGKILL: its links just close), restarts it on the same
port after ``--down`` seconds, and measures on the wall clock, per site, the time from
the router listening again to the site's ``holding -> engaging`` event (the coupling
resumes; the 0.5 s engagement ramp follows), and the whole outage as the site saw it
(its events' loop times from ``engaged -> holding`` to ``holding -> engaging``).

Target (issue 11): coupled again ≤ 1 s after the router is back.

    python -m benchmarks.bench_router_restart [--rounds 3] [--down 3]
"""

from __future__ import annotations

import argparse
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import print_table, write_results
from telemap.cli.processes import free_port, stop_process

TARGET_S = 1.0
_T = re.compile(r"\[t=\s*([0-9.]+)s\] (.*)$")


def _telemap(*args: str) -> list[str]:
    return [sys.executable, "-m", "telemap", *args]


def _router(port: int) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        _telemap("router", "--listen", f"tcp/127.0.0.1:{port}"),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    while True:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return proc
        time.sleep(0.005)


def _events(log: Path, text: str) -> list[float]:
    out = []
    for line in log.read_text(errors="replace").splitlines():
        m = _T.search(line)
        if m and m.group(2).startswith(text):
            out.append(float(m.group(1)))
    return out


def _wait(log: Path, text: str, more_than: int, timeout_s: float = 60.0) -> float:
    deadline = time.monotonic() + timeout_s
    while len(_events(log, text)) <= more_than:
        if time.monotonic() > deadline:
            raise SystemExit(f"{text!r} not seen in {log}:\n{log.read_text()}")
        time.sleep(0.005)
    return time.monotonic()


def one_round(down_s: float, tmp: Path) -> dict[str, Any]:
    port = free_port()
    router = _router(port)
    endpoint = f"tcp/127.0.0.1:{port}"
    logs = {s: tmp / f"{s}-{port}.log" for s in ("remote", "local")}
    sites = {}
    for site, log in logs.items():
        with open(log, "wb") as err:
            sites[site] = subprocess.Popen(
                _telemap(site, "--connect", endpoint, "--session", f"b{port}", "--duration",
                         "120s", "--no-record"),
                stdout=subprocess.DEVNULL, stderr=err,
            )  # fmt: skip
    try:
        for log in logs.values():
            _wait(log, "engaging -> engaged", 0, timeout_s=120)
        time.sleep(2.0)
        before = {s: len(_events(log, "holding -> engaging")) for s, log in logs.items()}
        router.kill()
        router.wait()
        time.sleep(down_s)
        router = _router(port)
        back = time.monotonic()
        out: dict[str, Any] = {}
        for site, log in logs.items():
            seen = _wait(log, "holding -> engaging", before[site])
            hold = _events(log, "engaged -> holding")[-1]
            engage = _events(log, "holding -> engaging")[-1]
            out[site] = {"after_router_back_s": seen - back, "outage_loop_time_s": engage - hold}
        return out
    finally:
        for p in sites.values():
            stop_process(p)
        stop_process(router)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--down", type=float, default=3.0, help="router downtime [s]")
    args = parser.parse_args()
    rounds = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.rounds):
            rounds.append(one_round(args.down, Path(tmp)))
    rows = []
    for site in ("local", "remote"):
        back = [r[site]["after_router_back_s"] for r in rounds]
        outage = [r[site]["outage_loop_time_s"] for r in rounds]
        rows.append([site, statistics.median(back), max(back), statistics.median(outage)])
    print_table(
        f"router killed, restarted after {args.down:g} s, {args.rounds} rounds "
        f"(target: coupled again <= {TARGET_S:g} s after the router is back)",
        ["site", "after router back s (median)", "max", "hold, loop time s (median)"],
        rows,
    )
    write_results(
        "bench_router_restart",
        {"rounds": rounds, "down_s": args.down, "target_s": TARGET_S},
    )


if __name__ == "__main__":
    main()
