"""Faults with real processes: a restarted peer, a forged packet, a stalled site, re-engaging.

Router and sites are real ``telemap`` processes on loopback; the forger is a third Zenoh
client in this process. Every test judges the sites by their summaries and events, never
by timing (issue 11, points 1, 2, 4 and 5).
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import time
import uuid
from pathlib import Path
from typing import Any

import pytest

from telemap.protocol import SessionConfig, decode_state, encode, open_session, state_key
from tests.site_procs import Router, start_site, stop, wait_for_line

pytestmark = pytest.mark.slow


def _summary(run: Path, site: str) -> Any:
    return json.loads((run / f"{site}.json").read_text())


def _sim_time(event: str) -> float:
    return float(re.match(r"\[t=\s*([0-9.]+)s\]", event).group(1))  # type: ignore[union-attr]


RATIO_MAX = 1.5
"""Issue 11.5: peak coupling force while re-engaging <= 1.5x the same run's fault-free peak.
Measured here (loaded 2-core machine): SIGSTOP 0.6 s: local 6.2 / 17.3 N, remote 6.3 /
16.1 N; 300 ms outages: local 8.0 / 14.4 N, remote 7.7 / 13.9 N; torque rate 79-368 N m/s
(limit 1000). A short run (about 1 s fault-free) measured 1.47 (local) and 1.58 (remote):
an operator who walks off at ~0.6 m/s during the hold outruns what the remote can follow
(the law's speed cut from 0.5 m/s), and the operator feels that lag."""


def _check_reengagement(summary: Any) -> None:
    """Re-engaging: peak coupling force within RATIO_MAX of the same run's fault-free peak
    (after its warm-up, see the summary's definition), torque rate below its limit."""
    re_ = summary["reengagement"]
    ff = re_["fault_free"]
    print(summary["site"], "re-engagement", re_)
    assert re_["count"] >= 1, re_
    assert ff["ticks"] > 0, re_  # a fault-free reference exists
    assert re_["peak_torque_rate_nm_per_s"] < re_["torque_rate_limit_nm_per_s"], re_
    assert re_["peak_coupling_force_n"] <= RATIO_MAX * ff["peak_coupling_force_n"], re_


def test_a_killed_and_restarted_remote_couples_again_on_both_sides(tmp_path: Path) -> None:
    """kill -9 the remote after it engaged; a new remote (new incarnation, seq from 0)."""
    router = Router()
    session = f"rs{uuid.uuid4().hex[:6]}"
    log = tmp_path / "local.log"
    procs: list[subprocess.Popen[bytes]] = []
    try:
        local = start_site("local", router, tmp_path, session, "--no-record", log=log)
        procs.append(local)
        first = start_site("remote", router, tmp_path / "first", session, "--no-record")
        procs.append(first)
        wait_for_line(log, "engaging -> engaged")
        time.sleep(3.0)  # the old bug held the new remote out as long as this one had run
        first.send_signal(signal.SIGKILL)
        first.wait()
        wait_for_line(log, "peer remote is gone (liveliness)")
        seen = len(log.read_text(errors="replace").splitlines())
        second_log = tmp_path / "second" / "remote.log"
        second = start_site("remote", router, tmp_path / "second", session, "--no-record",
                            log=second_log)  # fmt: skip
        procs.append(second)
        wait_for_line(second_log, "engaging -> engaged")
        # the local's ramp toward the new remote is sized by how far the operator went
        # meanwhile: wait for it to end, whatever the machine's load
        wait_for_line(log, "engaging -> engaged", after=seen)
        time.sleep(0.5)
        second.send_signal(signal.SIGINT)
        assert second.wait(timeout=30) == 0
        assert stop(local)[0] == 0
    finally:
        for proc in procs:
            stop(proc)
        router.stop()
    events = _summary(tmp_path, "local")["events"]
    back = max(i for i, e in enumerate(events) if "peer remote appeared" in e)
    after = events[back:]
    # The local couples with the new remote (two-sided: the new remote is engaged too,
    # see the wait above), and none of the new remote's states was refused as old.
    assert any("-> engaged" in e for e in after), after
    dropped = _summary(tmp_path, "local")["dropped"]
    assert dropped.get("out_of_order", 0) == 0, dropped
    assert dropped.get("incarnation", 0) == 0, dropped  # the liveliness reset bound it
    second_summary = _summary(tmp_path / "second", "remote")
    assert second_summary["holds_by_reason"]["peer_stale"] == 0


def test_a_forged_state_far_ahead_is_one_counted_drop(tmp_path: Path) -> None:
    """A third client publishes one well-formed local state 10⁶ ahead (and one of another
    incarnation): the remote drops each once and goes on with the genuine stream."""
    router = Router()
    session = f"fg{uuid.uuid4().hex[:6]}"
    log = tmp_path / "remote.log"
    procs: list[subprocess.Popen[bytes]] = []
    try:
        remote = start_site("remote", router, tmp_path, session, "--no-record", log=log)
        procs.append(remote)
        local = start_site("local", router, tmp_path, session, "--no-record")
        procs.append(local)
        wait_for_line(log, "engaging -> engaged")
        seen: list[bytes] = []
        with open_session(SessionConfig(connect=(router.endpoint,))) as zs:
            key = state_key(session, "local")
            sub = zs.declare_subscriber(key, lambda s: seen.append(s.payload.to_bytes()))
            deadline = time.monotonic() + 10
            while not seen and time.monotonic() < deadline:
                time.sleep(0.01)
            sub.undeclare()
            genuine = decode_state(seen[-1])
            pub = zs.declare_publisher(key)
            while not pub.matching_status.matching:
                time.sleep(0.01)
            pub.put(encode(genuine.replace(seq=genuine.seq + 1_000_000)))
            pub.put(encode(genuine.replace(seq=genuine.seq + 5, incarnation=12345)))
            time.sleep(2.0)
            pub.undeclare()
        assert stop(remote)[0] == 0
    finally:
        for proc in procs:
            stop(proc)
        router.stop()
    s = _summary(tmp_path, "remote")
    assert s["dropped"].get("seq_jump") == 1, s["dropped"]
    assert s["dropped"].get("incarnation") == 1, s["dropped"]
    assert s["dropped"].get("out_of_order", 0) == 0, s["dropped"]  # the genuine stream went on
    # No lasting hold: the last phase change of the remote is to engaged.
    phases = [e for e in s["events"] if " -> " in e]
    assert "-> engaged" in phases[-1], phases[-3:]


def test_a_stalled_remote_records_its_stall_and_both_reengage(tmp_path: Path) -> None:
    """SIGSTOP the remote for 0.6 s (past the watchdog, within the 1 s Zenoh lease) while
    the operator moves: the remote records its own stall (not a peer hold), the local holds
    (peer stale), both re-engage with the torque rate below its limit on both sides and
    the coupling force within RATIO_MAX of the fault-free peak."""
    router = Router()
    session = f"st{uuid.uuid4().hex[:6]}"
    log = tmp_path / "remote.log"
    procs: list[subprocess.Popen[bytes]] = []
    try:
        remote = start_site("remote", router, tmp_path, session, "--no-record", log=log)
        procs.append(remote)
        local_log = tmp_path / "local.log"
        local = start_site("local", router, tmp_path, session, "--no-record", log=local_log)
        procs.append(local)
        wait_for_line(local_log, "operator starts")
        time.sleep(3.0)  # a fault-free reference after the warm-up
        remote.send_signal(signal.SIGSTOP)
        time.sleep(0.6)
        remote.send_signal(signal.SIGCONT)
        n = log.read_text().count("-> engaged")
        deadline = time.monotonic() + 60
        while log.read_text().count("-> engaged") == n and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(3.0)
        assert stop(local)[0] == 0
        assert stop(remote)[0] == 0
    finally:
        for proc in procs:
            subprocess.run(["kill", "-CONT", str(proc.pid)], check=False)
            stop(proc)
        router.stop()
    r, loc = _summary(tmp_path, "remote"), _summary(tmp_path, "local")
    assert r["stalls"]["max_ms"] >= 550.0, r["stalls"]
    stall = next(e for e in r["events"] if "own stall" in e and float(
        re.search(r"did not run for ([0-9.]+) ms", e).group(1)) >= 550.0)  # type: ignore[union-attr]  # fmt: skip
    # The remote's hold after its stall is the local's (peer not ready), not peer silence.
    # A SIGSTOP that lands inside a tick, before its engagement update, lets that tick
    # finish after the resume and hold one tick before the next tick logs the stall.
    later = [
        e for e in r["events"]
        if _sim_time(e) >= _sim_time(stall) - 0.0015 and "-> holding" in e
    ]  # fmt: skip
    assert later, r["events"]
    assert "peer not ready" in later[0], later[0]
    assert loc["holds_by_reason"]["peer_stale"] >= 1, loc["events"]
    _check_reengagement(loc)
    _check_reengagement(r)


def test_a_300ms_outage_reengages_without_yanking_the_operator(tmp_path: Path) -> None:
    """Both directions black out for 300 ms every 4 s while the operator moves: both sites
    hold and re-engage through the ramp; issue 11.5's figures."""
    router = Router()
    session = f"ou{uuid.uuid4().hex[:6]}"
    procs: list[subprocess.Popen[bytes]] = []
    try:
        remote = start_site("remote", router, tmp_path, session, "--no-record",
                            "--outage", "300ms/4s")  # fmt: skip
        procs.append(remote)
        local_log = tmp_path / "local.log"
        local = start_site("local", router, tmp_path, session, "--no-record",
                           "--outage", "300ms/4s", log=local_log)  # fmt: skip
        procs.append(local)
        wait_for_line(local_log, "operator starts")
        time.sleep(10.0)
        assert stop(local)[0] == 0
        assert stop(remote)[0] == 0
    finally:
        for proc in procs:
            stop(proc)
        router.stop()
    r, loc = _summary(tmp_path, "remote"), _summary(tmp_path, "local")
    # Either side may see the first blackout first (each one's outages are on its sends).
    assert loc["holds"] >= 1, loc["events"]
    assert r["holds"] >= 1, r["events"]
    _check_reengagement(loc)
    _check_reengagement(r)
