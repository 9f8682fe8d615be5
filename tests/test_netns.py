"""Multi-host tests without Docker: the router and each site in its own network namespace.

``tests/netlab.py`` joins a router namespace to one namespace per site by veth pairs
(198.18.x addresses that exist only inside them); the router listens on both of its link
addresses and each site is a Zenoh client (``--mode client``) connecting to the router's
address on its own link, as in production. On the links: a seeded userspace TCP delay
proxy (``tests/delay_proxy.py``, netem is missing here), random loss and a cut with
iptables, and the router killed and restarted. Every test judges the sites by their
summaries and events (and iptables' counters), never by timing; the figures (round trip,
recovery time) are printed here and measured by ``benchmarks/bench_netns.py``.

Skipped, with the reason, where namespaces or iptables are unavailable (not root, no
iproute2/iptables, or a kernel that refuses them).
"""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from telemap.cli.processes import free_port
from telemap.robot.gains import SafetyLimits
from tests import netlab

_WHY = netlab.unavailable()
needs_netns = pytest.mark.skipif(_WHY is not None, reason=f"netns: {_WHY}")

SITES = ("local", "remote")
WATCHDOG_MS = 50.0  # the sites' default --watchdog
FORCE_MAX_N = SafetyLimits().force_max_n  # the law's bound on the coupling force (50 N)
EE_SPEED_MAX_M_S = SafetyLimits().ee_speed_max_mps  # the TCP speed limit (1 m/s)


def _session(tag: str) -> str:
    return f"{tag}{uuid.uuid4().hex[:6]}"


def test_netns_delay_proxy_keeps_order_and_bytes() -> None:
    """The proxy alone (loopback, 5 ms ± 4 ms): 300 numbered messages sent 1 ms apart come
    back through it (both directions, an echo server behind it) complete and in order,
    although the jitter draws would reorder them (a TCP stream must not)."""
    server = socket.create_server(("127.0.0.1", 0))
    target = server.getsockname()[1]

    def echo() -> None:
        conn, _ = server.accept()
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)

    threading.Thread(target=echo, daemon=True).start()
    port = free_port()
    proxy = subprocess.Popen(
        [sys.executable, str(Path(netlab.__file__).with_name("delay_proxy.py")),
         "--listen", f"127.0.0.1:{port}", "--target", f"127.0.0.1:{target}",
         "--delay-ms", "5", "--jitter-ms", "4", "--seed", "7"],
        stdout=subprocess.PIPE,
    )  # fmt: skip
    try:
        assert proxy.stdout is not None
        assert b"READY" in proxy.stdout.readline()
        sent = b"".join(f"<{i:05d}>".encode() for i in range(300))
        with socket.create_connection(("127.0.0.1", port), timeout=10) as c:
            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            for i in range(300):
                c.sendall(sent[7 * i : 7 * i + 7])
                time.sleep(0.001)
            got = b""
            while len(got) < len(sent):
                chunk = c.recv(65536)
                assert chunk, f"closed after {len(got)} of {len(sent)} bytes"
                got += chunk
        assert got == sent
    finally:
        proxy.terminate()
        proxy.wait(timeout=10)
        server.close()


@needs_netns
@pytest.mark.slow
def test_netns_round_trip_reflects_the_proxy_delay(tmp_path: Path) -> None:
    """20 ms each way on both links (a delay proxy in front of the router on each link):
    every sample crosses four delayed hops per round trip and two per one-way trip.

    Tolerance: no sample is faster than the configured delay (the proxy never releases a
    byte early): round trip min ≥ 80 ms, one way min ≥ 40 ms. The fastest sample shows
    the delay plus the path's own cost (a round trip of 0.8–1.7 ms at best here with
    proxies adding nothing or none): round trip min ≤ 80 + 5 ms, one way min ≤ 40 + 5 ms.
    The p50 adds the load's queueing in the proxies' and sites' threads (4–10 ms on two
    cores loaded 10–20 deep): below 80 + 20 ms and 40 + 10 ms, less than one more hop.
    """
    delay_ms = 20.0
    with netlab.lab("d") as lab:
        rig = netlab.Rig(lab, tmp_path, _session("nd"))
        try:
            rig.start_router()
            for k, site in enumerate(SITES):
                rig.procs[f"proxy-{site}"] = lab.delay_proxy(site, 7500 + k, rig.port, delay_ms)
                rig.start_site(site, "--duration", "4s", port=7500 + k)
            assert [rig.wait_exit(site) for site in SITES] == [0, 0]
            for site in SITES:  # coupled or not (the load's holds): the round trip counts
                assert rig.logs[site].find("appeared") is not None, rig.logs[site].texts()
        finally:
            for site in SITES:
                proxy = rig.procs.pop(f"proxy-{site}", None)
                if proxy is not None:
                    proxy.terminate()
                    proxy.wait(timeout=10)
            rig.close()
    for site in SITES:
        s = rig.summary(site)
        rtt, one_way = s["round_trip_ms"], s["latency_from_peer_ms"]
        print(f"{site}: round trip p50 {rtt['p50']:.2f} ms (min {rtt['min']:.2f}, p99 "
              f"{rtt['p99']:.2f}, n {rtt['count']}), one way p50 {one_way['p50']:.2f} ms "
              f"(min {one_way['min']:.2f})")  # fmt: skip
        assert rtt["count"] > 1000, rtt
        assert 4 * delay_ms - 0.1 <= rtt["min"] <= 4 * delay_ms + 5.0, rtt
        assert rtt["p50"] < 4 * delay_ms + 20.0, rtt
        assert 2 * delay_ms - 0.1 <= one_way["min"] <= 2 * delay_ms + 5.0, one_way
        assert one_way["p50"] < 2 * delay_ms + 10.0, one_way


def _gap_ms(cause_line: str) -> float:
    """The peer silence a hold event reports ("last new peer sample X ms ago")."""
    return float(cause_line.split("last new peer sample ")[1].split(" ms")[0])


def _engaged(rig: netlab.Rig, site: str) -> bool:
    changes = netlab.phases(rig.logs[site].texts())
    return bool(changes) and changes[-1][2] == "engaged"


def _wait_engaged(rig: netlab.Rig, timeout_s: float = 60.0) -> None:
    """Wait until both sites' latest phase change is to engaged."""
    deadline = time.monotonic() + timeout_s
    while not all(_engaged(rig, site) for site in SITES):
        assert time.monotonic() < deadline, {s: rig.logs[s].texts()[-20:] for s in SITES}
        time.sleep(0.05)


def _ramped(changes: list[tuple[float, str, str, str]]) -> bool:
    """Every return to engaged came from engaging (the minimum-jerk ramp), none direct."""
    return all(before == "engaging" for _, before, after, _ in changes if after == "engaged")


@needs_netns
@pytest.mark.slow
def test_netns_cut_loss_and_router_restart_hold_and_couple_again(tmp_path: Path) -> None:
    """One pair of coupled sites through three faults, in order:

    1. The local site's link cut for 0.3 s (iptables DROP both ways; shorter than the 1 s
       lease): both sites hold by their watchdog (peer stale, after at least 50 ms of
       silence), then re-engage through the ramp and are engaged again.
    2. 5 % random loss on both links for 2 s (iptables ``-m statistic``): packets are
       dropped (the counters say so), TCP retransmits, and the sites end engaged with no
       sample dropped as duplicate or out of order.
    3. The router ``kill -9``-ed and started again on the same port 1.5 s later: both
       sites see their peer go (liveliness), reconnect by themselves, see it appear and
       couple again.

    "Without a jump": every return to engaged goes through engaging (the minimum-jerk
    ramp from the current pose; never holding -> engaged), and over all re-engagements
    the limits hold: torque rate within its limit, coupling force within the 50 N bound,
    TCP speed under 1 m/s. The summary has no figure of the target's step or of one
    re-engagement alone (its peaks cover every re-engagement, the load's own holds too),
    so the force is printed next to the fault-free peak, not judged against it.
    """
    with netlab.lab("f") as lab:
        rig = netlab.Rig(lab, tmp_path, _session("nf"))
        try:
            rig.start_router()
            for site in SITES:
                rig.start_site(site)
            for site in SITES:
                rig.logs[site].wait("-> engaged", timeout_s=120)
            rig.logs["local"].wait("operator starts", timeout_s=30)
            time.sleep(1.0)  # fault-free engaged ticks, for the summary's comparison

            # 1. the cut
            mark = {s: rig.logs[s].mark() for s in SITES}
            lab.cut("local")
            time.sleep(0.3)
            cut_drops = lab.dropped_packets("local")
            lab.restore("local")
            for site in SITES:
                rig.logs[site].wait("-> engaged", after=mark[site], timeout_s=60)
            cut_lines = {s: rig.logs[s].texts(mark[s]) for s in SITES}

            # 2. random loss
            _wait_engaged(rig)
            mark = {s: rig.logs[s].mark() for s in SITES}
            for site in SITES:
                lab.loss(site, 0.05)
            time.sleep(2.0)
            loss_drops = {s: lab.dropped_packets(s) for s in SITES}
            for site in SITES:
                lab.restore(site)
            _wait_engaged(rig)
            loss = {s: netlab.phases(rig.logs[s].texts(mark[s])) for s in SITES}

            # 3. the router killed and restarted
            mark = {s: rig.logs[s].mark() for s in SITES}
            rig.kill_router()
            time.sleep(1.5)
            restarted = time.monotonic()
            rig.start_router()
            recovered = 0.0
            for site in SITES:
                log = rig.logs[site]
                gone = log.wait("is gone (liveliness)", after=mark[site], timeout_s=30)
                appeared = log.wait("appeared", after=gone, timeout_s=60)
                engaged = log.wait("-> engaged", after=appeared, timeout_s=60)
                recovered = max(recovered, log.lines[engaged][0])
            restart = {s: netlab.phases(rig.logs[s].texts(mark[s])) for s in SITES}
            time.sleep(0.5)
            assert [rig.stop(site) for site in SITES] == [0, 0]
        finally:
            rig.close()

    print(f"cut: {cut_drops} packets dropped; loss: {loss_drops} packets dropped; router "
          f"restarted -> both engaged {recovered - restarted:.2f} s (wall clock, with the "
          "router's start-up; benchmarks/bench_netns.py measures it)")  # fmt: skip
    # 1. both held by the watchdog, at least a watchdog gap of silence, and came back
    assert cut_drops > 0
    for site in SITES:
        first = next(line for line in cut_lines[site] if "-> holding" in line)
        print(f"{site}: {first}")
        assert "-> holding (peer stale" in first, first
        assert _gap_ms(first) >= WATCHDOG_MS, first
        cut = netlab.phases(cut_lines[site])
        assert _ramped(cut), cut
        assert cut[-1][2] == "engaged", cut
    # 2. the loss was real, and the sites came through it coupled
    assert all(n > 0 for n in loss_drops.values()), loss_drops
    for site in SITES:
        assert _ramped(loss[site]), loss[site]
    # 3. the restart: held, reconnected by themselves, coupled again through the ramp
    for site in SITES:
        assert any(c[2] == "holding" for c in restart[site]), restart[site]
        assert _ramped(restart[site]), restart[site]
        assert restart[site][-1][2] == "engaged", restart[site]
    for site in SITES:
        s = rig.summary(site)
        print(site, "holds", s["holds_by_reason"], "dropped", s["dropped"])
        print(site, "re-engagement", s["reengagement"])
        assert s["holds_by_reason"]["peer_stale"] >= 2, s["holds_by_reason"]  # cut, restart
        assert s["dropped"].get("duplicate", 0) == 0, s["dropped"]
        assert s["dropped"].get("out_of_order", 0) == 0, s["dropped"]
        re = s["reengagement"]
        assert re["count"] >= 2, re
        assert re["peak_torque_rate_nm_per_s"] <= re["torque_rate_limit_nm_per_s"] * (1 + 1e-9)
        assert re["peak_coupling_force_n"] <= FORCE_MAX_N * (1 + 1e-9), re
        assert re["peak_ee_speed_m_per_s"] < EE_SPEED_MAX_M_S, re
