"""The Link: mailbox, commands, stats, liveliness and injection, in one process and in two.

Two-process tests spawn ``tests/protocol_peer.py`` over loopback with explicit endpoints
and multicast scouting off; every wait is bounded.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh
from protocol_peer import free_port

from telemap.protocol import (
    Command,
    CommandKind,
    EEState,
    InjectionConfig,
    Injector,
    Link,
    ObjectSet,
    ProtocolError,
    SessionConfig,
    encode,
    open_session,
    publish_command,
    state_key,
)
from telemap.protocol.inbox import MAX_PENDING_COMMANDS

PEER = Path(__file__).with_name("protocol_peer.py")
ROOT = Path(__file__).resolve().parents[1]


def _state(site: str, seq: int, **kw: Any) -> EEState:
    return EEState(
        site=site,  # type: ignore[arg-type]
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        position_m=(0.1 * seq, 0.0, 0.0),
        orientation_wxyz=(1.0, 0.0, 0.0, 0.0),
        **kw,
    )


def _until(cond: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def _delay_threads() -> set[str]:
    return {t.name for t in threading.enumerate() if t.name.startswith("telemap-delay")}


# ------------------------------------------------------------------ in one process


def test_states_reach_the_mailbox_and_the_round_trip_is_measured(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    a, b = sessions
    with Link(a, "t1", "local", "remote") as local, Link(b, "t1", "remote", "local") as remote:
        assert _delay_threads() == set()  # identity injection: no thread at all
        assert local.wait_for_peer(5.0)
        assert remote.wait_for_peer(5.0)
        assert local.latest_state() is None
        assert local.echo() == (0, 0)
        for k in range(50):
            local.publish_state(_state("local", k))
            stamp, age = remote.echo()
            remote.publish_state(_state("remote", k, echo_stamp_ns=stamp, echo_age_ns=age))
            time.sleep(0.002)
        assert _until(lambda: (s := remote.latest_state()) is not None and s[0].seq == 49)
        got = remote.latest_state()
        assert got is not None
        state, receive_ns = got
        assert state.site == "local"
        assert state.position_m == pytest.approx((4.9, 0.0, 0.0))
        assert receive_ns >= state.stamp_ns
        assert _until(lambda: local.stats.incoming.rtt.count > 0)
        snap = remote.snapshot()
        assert snap["local_to_remote"]["received"]["state"] >= 1
        assert snap["local_to_remote"]["age_ms"]["count"] >= 1
        assert snap["remote_to_local"]["sent"]["state"] == 50
        assert snap["peer_alive"] is True
        json.dumps(snap)


def test_commands_are_drained_in_order_and_tools_can_send_them(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    a, b = sessions
    with Link(a, "t2", "local", "remote") as local, Link(b, "t2", "remote", "local") as remote:
        assert remote.wait_for_peer(5.0)
        kinds = [CommandKind.ENGAGE, CommandKind.GRIPPER_CLOSE, CommandKind.CLUTCH]
        for seq, kind in enumerate(kinds):
            local.send_command(Command(kind=kind, site="local", seq=seq, stamp_ns=seq))
        publish_command(
            a, "t2", "remote", Command(kind=CommandKind.STOP, site="operator", seq=0, stamp_ns=9)
        )
        got: list[Command] = []
        assert _until(lambda: len(got.__iadd__(remote.drain_commands())) >= 4)
        local_cmds = [c.kind for c in got if c.site == "local"]
        assert local_cmds == kinds
        assert [c.kind for c in got if c.site == "operator"] == [CommandKind.STOP]
        assert remote.drain_commands() == []
        assert local.drain_commands() == []  # commands go to the addressed site only


def test_undrained_commands_keep_the_newest_and_count_the_overflow(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    a, b = sessions
    with Link(a, "t8", "local", "remote") as local, Link(b, "t8", "remote", "local") as remote:
        assert remote.wait_for_peer(5.0)
        n = MAX_PENDING_COMMANDS + 6
        for seq in range(n):
            local.send_command(Command(kind=CommandKind.ENGAGE, site="local", seq=seq, stamp_ns=0))
        assert _until(lambda: remote.stats.incoming.received["cmd"] == n)
        got = remote.drain_commands()
        assert [c.seq for c in got] == list(range(6, n))
        assert remote.snapshot()["local_to_remote"]["dropped"] == {"cmd_overflow": 6}


def test_bad_input_is_dropped_counted_and_the_last_valid_state_kept(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    a, b = sessions
    with Link(b, "t3", "remote", "local") as remote:
        raw = a.declare_publisher(state_key("t3", "local"))
        assert _until(lambda: raw.matching_status.matching)  # what is put before is lost
        try:
            raw.put(encode(_state("local", 5)))
            assert _until(lambda: remote.latest_state() is not None)
            nan_state = msgpack.unpackb(encode(_state("local", 6)))
            nan_state["position_m"][1] = float("nan")
            payloads = [
                b"\xc1garbage",  # malformed
                msgpack.packb(nan_state),  # non_finite
                encode(_state("remote", 7)),  # a state claiming to be from the wrong site
                encode(ObjectSet(site="local", seq=8, stamp_ns=0, ids=(), positions_m=())),
                encode(_state("local", 5)),  # duplicate
                encode(_state("local", 3)),  # out of order
            ]
            for p in payloads:
                raw.put(p)
            raw.put(encode(_state("local", 9)))
            assert _until(lambda: (s := remote.latest_state()) is not None and s[0].seq == 9)
        finally:
            raw.undeclare()
        dropped = remote.snapshot()["local_to_remote"]["dropped"]
        assert dropped == {
            "malformed": 1,
            "non_finite": 1,
            "wrong_site": 1,
            "wrong_type": 1,
            "duplicate": 1,
            "out_of_order": 1,
        }
        assert remote.snapshot()["local_to_remote"]["received"] == {"state": 2}


def test_peer_presence_follows_its_liveliness_token(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    a, b = sessions
    events: list[bool] = []
    with Link(b, "t4", "remote", "local", on_peer_change=events.append) as remote:
        assert not remote.peer_alive
        local = Link(a, "t4", "local", "remote")
        try:
            assert _until(lambda: remote.peer_alive)
            local.publish_state(_state("local", 100))
            assert _until(lambda: remote.latest_state() is not None)
        finally:
            local.close()
        assert _until(lambda: not remote.peer_alive)
        # a restarted peer counts from 0 again and is accepted
        with Link(a, "t4", "local", "remote") as again:
            assert _until(lambda: remote.peer_alive)
            again.publish_state(_state("local", 0))
            assert _until(lambda: (s := remote.latest_state()) is not None and s[0].seq == 0)
        assert _until(lambda: not remote.peer_alive)
        assert events == [True, False, True, False]
        snap = remote.snapshot()
        assert (snap["peer_appeared"], snap["peer_disappeared"]) == (2, 2)


def test_misuse_is_refused(sessions: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, _ = sessions
    with pytest.raises(ProtocolError, match="two sites"):
        Link(a, "t6", "local", "local")
    with pytest.raises(ProtocolError, match="session name"):
        Link(a, "t/6", "local", "remote")
    with pytest.raises(ProtocolError, match="InjectionConfig"):
        Link(a, "t6", "local", "remote", "20ms")  # type: ignore[arg-type]
    with pytest.raises(ProtocolError, match="Lockstep"):
        Link(a, "t6", "local", "remote", None, 0.001)  # type: ignore[arg-type]
    link = Link(a, "t6", "local", "remote")
    with pytest.raises(ProtocolError, match="site 'local'"):
        link.publish_state(_state("remote", 0))
    with pytest.raises(ProtocolError, match="Command"):
        link.send_command("stop")  # type: ignore[arg-type]
    link.close()
    link.close()  # idempotent
    with pytest.raises(ProtocolError, match="closed"):
        link.publish_state(_state("local", 0))


def test_a_link_on_a_closed_session_is_a_protocol_error() -> None:
    session = open_session(SessionConfig())
    session.close()
    with pytest.raises(ProtocolError, match="cannot declare"):
        Link(session, "t9", "local", "remote")


def test_real_time_injection_uses_one_thread_and_stops_it(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    a, _ = sessions
    with Link(a, "t7", "local", "remote", InjectionConfig(delay_s=5.0)) as link:
        assert _delay_threads() == {"telemap-delay-local"}
        link.publish_state(_state("local", 0))
        assert link.snapshot()["pending"] == 1
    assert _delay_threads() == set()
    assert link.snapshot()["local_to_remote"]["dropped"] == {"shutdown": 1}


# ----------------------------------------------------------------- two processes


def _spawn(*args: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, str(PEER), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


def _ready(proc: subprocess.Popen[str], timeout_s: float = 15.0) -> None:
    assert proc.stdout is not None
    line: list[str] = []
    t = threading.Thread(target=lambda: line.append(proc.stdout.readline()), daemon=True)  # type: ignore[union-attr]
    t.start()
    t.join(timeout_s)
    if line != ["READY\n"]:
        if proc.poll() is None:
            proc.kill()
        err = proc.communicate()[1]
        pytest.fail(f"peer not ready: {line!r}; its stderr: {err[-2000:]}")


def _result(proc: subprocess.Popen[str], timeout_s: float = 20.0) -> dict[str, Any]:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"peer did not exit: {err[-2000:]}")
    assert proc.returncode == 0, err[-2000:]
    return dict(json.loads(out.strip().splitlines()[-1]))


def _stop(*procs: subprocess.Popen[str]) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.communicate()


@pytest.mark.slow
def test_two_processes_at_1khz_measure_the_injected_delay_and_loss() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    common = ["--duration", "2", "--rate", "1000", "--wait-peer", "10", "--session", "two"]
    remote = _spawn(
        "--site", "remote", "--listen", endpoint, "--latency", "35ms", "--linger", "1.0", *common
    )
    local = None
    try:
        local = _spawn(
            "--site",
            "local",
            "--connect",
            endpoint,
            "--latency",
            "20ms",
            "--loss",
            "10%",
            "--injection-seed",
            "4",
            "--linger",
            "0.3",
            *common,
        )
        _ready(remote)
        _ready(local)
        at_local = _result(local)["snapshot"]
        at_remote = _result(remote)["snapshot"]
    finally:
        _stop(remote, *([local] if local else []))
    l2r_out = at_local["local_to_remote"]
    l2r_in = at_remote["local_to_remote"]
    r2l_in = at_local["remote_to_local"]
    # measured one-way delay = injected delay (+ sub-millisecond transport), both ways
    assert abs(l2r_in["age_ms"]["p50"] - 20.0) < 1.0
    assert abs(r2l_in["age_ms"]["p50"] - 35.0) < 1.0
    assert abs(r2l_in["rtt_ms"]["p50"] - 55.0) < 2.0
    # 10 % seeded loss: exactly the injector's decisions, and ~10 % missing at the receiver
    expected = Injector(InjectionConfig(loss=0.1, seed=4))
    drops = sum(expected.schedule(k) is None for k in range(2000))
    assert l2r_out["dropped"] == {"loss": drops}
    assert l2r_out["sent"]["state"] == 2000 - drops
    missing = 1.0 - l2r_in["received"]["state"] / 2000
    assert abs(missing - 0.1) < 0.03
    assert l2r_in["dropped"] == {}
    # no loss injected the other way: the sender dropped nothing, and the receiver got
    # clearly more than the lossy direction's 90 % (best effort at 1 kHz: beside a busy
    # process per core Zenoh's own queue once dropped 2.5 %, so not "all of them")
    r2l_out = at_remote["remote_to_local"]
    assert r2l_out["dropped"] == {}
    assert r2l_in["received"]["state"] >= 0.95 * r2l_out["sent"]["state"]
    assert r2l_in["mean_rate_hz"] > 500.0


@pytest.mark.slow
def test_duplicated_reordered_and_garbage_input_from_a_peer_is_dropped_and_counted() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        open_session(SessionConfig(listen=(endpoint,))) as session,
        Link(session, "dup", "remote", "local") as remote,
    ):
        peer = _spawn(
            "--site",
            "local",
            "--connect",
            endpoint,
            "--session",
            "dup",
            "--wait-peer",
            "10",
            "--rate",
            "200",
            "--garbage",
            "3",
            "--seqs",
            "0,1,1,3,2,4,4,5,0,6",
        )
        try:
            _ready(peer)
            _result(peer)
        finally:
            _stop(peer)
        assert _until(lambda: (s := remote.latest_state()) is not None and s[0].seq == 6)
        inc = remote.snapshot()["local_to_remote"]
    assert inc["received"] == {"state": 6}  # 0 1 3 4 5 6
    assert inc["dropped"] == {"duplicate": 2, "out_of_order": 2, "malformed": 3}


@pytest.mark.slow
def test_a_killed_peer_is_seen_through_liveliness() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        open_session(SessionConfig(listen=(endpoint,))) as session,
        Link(session, "kill", "local", "remote") as local,
    ):
        peer = _spawn(
            "--site",
            "remote",
            "--connect",
            endpoint,
            "--session",
            "kill",
            "--duration",
            "60",
            "--wait-peer",
            "10",
        )
        try:
            _ready(peer)
            assert _until(lambda: local.peer_alive, 10.0)
            assert _until(lambda: local.latest_state() is not None, 10.0)
            peer.send_signal(signal.SIGKILL)
            t_kill = time.monotonic()
            assert _until(lambda: not local.peer_alive, 10.0)
            detected_after_s = time.monotonic() - t_kill
        finally:
            _stop(peer)
        snap = local.snapshot()
    assert snap["peer_disappeared"] == 1
    assert snap["remote_to_local"]["received"]["state"] > 0
    print(f"killed peer detected after {detected_after_s * 1e3:.1f} ms")


@pytest.mark.slow
def test_a_peer_stops_cleanly_on_sigint_within_a_second() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        open_session(SessionConfig(listen=(endpoint,))) as session,
        Link(session, "sig", "local", "remote"),
    ):
        peer = _spawn(
            "--site",
            "remote",
            "--connect",
            endpoint,
            "--session",
            "sig",
            "--duration",
            "60",
            "--latency",
            "20ms",
            "--wait-peer",
            "10",
        )
        try:
            _ready(peer)
            time.sleep(0.3)
            peer.send_signal(signal.SIGINT)
            t0 = time.monotonic()
            out, err = peer.communicate(timeout=10)
            exit_s = time.monotonic() - t0
        finally:
            _stop(peer)
    assert peer.returncode == 0, err[-2000:]
    assert json.loads(out.strip().splitlines()[-1])["snapshot"]["remote_to_local"]["sent"]
    assert exit_s < 1.0, f"peer took {exit_s:.2f} s to exit after SIGINT"


def test_a_command_sent_before_the_peer_exists_is_delivered_once_it_matches(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    a, b = sessions
    with Link(a, "t9", "local", "remote") as local:
        local.send_command(Command(kind=CommandKind.STOP, site="local", seq=1, stamp_ns=0))
        assert local.unmatched_commands == 1  # nobody subscribes yet: kept, not lost
        with Link(b, "t9", "remote", "local") as remote:
            assert _until(lambda: remote.stats.incoming.received["cmd"] == 1)
            assert [c.kind for c in remote.drain_commands()] == [CommandKind.STOP]
        assert local.unmatched_commands == 0


def test_the_tracker_holds_a_far_jump_or_new_incarnation_until_the_stream_confirms_it() -> None:
    from telemap.protocol.tracker import SequenceTracker

    t = SequenceTracker()
    assert t.check(7, 0) is None  # unbound: the first message binds
    assert t.check(7, 1) is None
    assert t.check(7, 1_000_001) == "seq_jump"  # forged, far ahead: a candidate
    assert t.check(99, 2) == "incarnation"  # another incarnation: a candidate
    assert t.check(7, 2) is None  # the genuine stream goes on (and discards them)
    assert t.check(7, 1) == "out_of_order"
    # A genuine jump (a long outage) or a restart without liveliness: confirmed by 3.
    assert t.check(7, 5000) == "seq_jump"
    assert t.check(7, 5001) == "seq_jump"
    assert t.check(7, 5002) is None
    assert t.check(8, 0) == "incarnation"
    assert t.check(8, 1) == "incarnation"
    assert t.check(8, 2) is None
    assert t.incarnation == 8
    t.reset()  # the peer's liveliness went away: the next incarnation binds at once
    assert t.check(9, 0) is None
