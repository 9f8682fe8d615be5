"""The lockstep wire: delivery decided in ticks by the sender, conservative waits, frames.

Two real Zenoh sessions on loopback, each link ticked by its own thread (as two site
processes would tick them); one thread is slowed down at random, and the ticks at which
each state is seen are the same as an independent injector predicts, run after run.
"""

from __future__ import annotations

import random
import threading
import time

import msgspec
import pytest
import zenoh

from telemap.protocol import (
    EEState,
    InjectionConfig,
    Injector,
    Link,
    ProtocolError,
)
from telemap.protocol.lockstep import (
    Frame,
    Lockstep,
    decode_frame,
    encode_frame,
    lockstep_key,
    min_delay_ticks,
)

PERIOD_NS = 1_000_000


def _state(site: str, seq: int, tick: int) -> EEState:
    return EEState(
        site=site,  # type: ignore[arg-type]
        seq=seq,
        stamp_ns=tick * PERIOD_NS,
        position_m=(0.001 * seq, 0.0, 0.0),
        orientation_wxyz=(1.0, 0.0, 0.0, 0.0),
    )


def _ticker(link: Link, ticks: int, seen: list[int], *, slow: random.Random | None = None) -> None:
    """One site's loop: wait for tick k's knowledge, look, publish, close the tick."""
    assert link.wait_matched(10.0)
    for k in range(ticks):
        assert link.await_tick(k)
        got = link.latest_state()
        seen.append(-1 if got is None else got[0].seq)
        link.publish_state(_state(link.own_site, k, k))
        if slow is not None and slow.random() < 0.05:
            time.sleep(slow.random() * 0.004)  # a loaded machine
        link.end_tick()


def _expected_seen(cfg: InjectionConfig, ticks: int) -> list[int]:
    """At each tick, the newest seq delivered by then, from an independent injector."""
    inj = Injector(cfg, unit_ns=PERIOD_NS)
    due = {}
    for s in range(ticks):
        d = inj.schedule(s)
        if d is not None:
            due[s] = max(d, s + 1)
    out, newest = [], -1
    for k in range(ticks):
        newest = max([newest, *(s for s, d in due.items() if d == k)])
        out.append(newest)
    return out


def _run_pair(
    a: zenoh.Session, b: zenoh.Session, name: str, l2r: InjectionConfig, r2l: InjectionConfig,
    ticks: int, slow_seed: int | None,
) -> tuple[list[int], list[int], Link, Link]:  # fmt: skip
    local = Link(a, name, "local", "remote", l2r, Lockstep(l2r, PERIOD_NS))
    remote = Link(b, name, "remote", "local", r2l, Lockstep(r2l, PERIOD_NS))
    seen_l: list[int] = []
    seen_r: list[int] = []
    slow = None if slow_seed is None else random.Random(slow_seed)
    threads = [
        threading.Thread(target=_ticker, args=(local, ticks, seen_l), kwargs={"slow": slow}),
        threading.Thread(target=_ticker, args=(remote, ticks, seen_r)),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60.0)
    assert not any(t.is_alive() for t in threads)
    return seen_l, seen_r, local, remote


def test_lockstep_delivers_at_the_ticks_the_sender_decided_whatever_the_timing(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    a, b = sessions
    l2r = InjectionConfig(delay_s=0.02, jitter_s=0.005, loss=0.25, seed=11)
    r2l = InjectionConfig()  # 0 ms: seen one tick later
    ticks = 300
    runs = []
    for i, slow_seed in enumerate((None, 3)):
        seen_l, seen_r, local, remote = _run_pair(a, b, f"ls{i}", l2r, r2l, ticks, slow_seed)
        try:
            assert seen_r == _expected_seen(l2r, ticks)
            assert seen_l == [k - 1 for k in range(ticks)]  # 0 ms: the previous tick's
            snap = local.snapshot()
            inj = Injector(l2r, unit_ns=PERIOD_NS)
            losses = sum(inj.schedule(k) is None for k in range(ticks))
            assert snap["local_to_remote"]["dropped"] == {"loss": losses}
            assert snap["lockstep"]["lookahead_ticks"] == min_delay_ticks(l2r, PERIOD_NS) == 15
            # measured in ticks: the age of the states the remote took is their delay
            age = remote.snapshot()["local_to_remote"]["age_ms"]
            assert age["min"] >= 15.0
            assert age["max"] <= 25.0
            runs.append((seen_l, seen_r, remote.snapshot()["local_to_remote"]))
        finally:
            local.close()
            remote.close()
    assert runs[0] == runs[1]  # same ticks, same figures, slowed down or not


def test_a_site_never_runs_ahead_of_what_it_may_know(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    """With 20 ms one way the remote may run 20 ticks ahead of a silent local, no more.

    The local's frames close 10 ticks each (20 // 2): its first frame is sent when it
    closes its tick 9, and then it stalls.
    """
    a, b = sessions
    cfg = InjectionConfig(delay_s=0.02)
    local = Link(a, "ahead", "local", "remote", cfg, Lockstep(cfg, PERIOD_NS))
    remote = Link(b, "ahead", "remote", "local", None, Lockstep(InjectionConfig(), PERIOD_NS,
                                                                 timeout_s=0.3))  # fmt: skip
    try:
        assert local.wait_matched(10.0)
        assert remote.wait_matched(10.0)
        assert local.lockstep is not None
        assert local.lockstep.batch == 10
        for _ in range(10):
            local.end_tick()  # ticks 0..9: one frame
        reached = -1
        error: ProtocolError | None = None
        for k in range(100):
            try:
                remote.await_tick(k)
            except ProtocolError as exc:
                error = exc
                break
            reached = k
            remote.end_tick()
        assert error is not None
        assert error.reason == "lockstep_timeout"
        assert "lockstep: tick 30 waited 0.3 s" in str(error)
        assert reached == 29  # ticks 0..29 need at most the local's tick 9
    finally:
        local.close()
        remote.close()


def test_the_last_frame_releases_the_peer(sessions: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = sessions
    local = Link(a, "last", "local", "remote", None, Lockstep(InjectionConfig(), PERIOD_NS))
    remote = Link(b, "last", "remote", "local", None, Lockstep(InjectionConfig(), PERIOD_NS,
                                                               timeout_s=5.0))  # fmt: skip
    try:
        assert local.wait_matched(10.0)
        assert remote.wait_matched(10.0)
        local.publish_state(_state("local", 0, 0))
        local.close()  # its last frame: tick 0, last
        for k in range(1000):  # goes on alone, no wait
            assert remote.await_tick(k)
            remote.end_tick()
        assert remote.lockstep is not None
        assert remote.lockstep.progress()["peer_done"] is True
        assert remote.latest_state() is not None
    finally:
        remote.close()


def test_garbage_and_forged_frames_are_dropped_and_counted(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    a, b = sessions
    remote = Link(b, "forge", "remote", "local", None, Lockstep(InjectionConfig(), PERIOD_NS))
    local = Link(a, "forge", "local", "remote", None, Lockstep(InjectionConfig(), PERIOD_NS))
    third = a.declare_publisher(lockstep_key("forge", "local"))
    try:
        assert local.wait_matched(10.0)
        assert remote.wait_matched(10.0)
        local.end_tick()  # binds the local's incarnation at the remote
        assert remote.await_tick(1)
        inc = local.incarnation
        forged_tick = encode_frame(
            Frame(site="local", incarnation=inc, first=10**6, tick=10**6, lookahead=1)
        )
        other = encode_frame(Frame(site="local", incarnation=inc + 1, first=1, tick=1, lookahead=1))
        for payload in (b"\xc1", b"junk", forged_tick, other):
            third.put(payload)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            if sum(remote.snapshot()["local_to_remote"]["dropped"].values()) == 4:
                break
            time.sleep(0.01)
        dropped = remote.snapshot()["local_to_remote"]["dropped"]
        assert dropped == {
            "malformed": 1, "schema": 1, "lockstep_order": 1, "lockstep_incarnation": 1
        }  # fmt: skip
        local.end_tick()  # the genuine tick 1 still counts
        assert remote.await_tick(2)
        assert remote.lockstep is not None
        assert remote.lockstep.progress()["peer_tick"] == 1
        # the plain state key is not listened to in lockstep: a forged state changes nothing
        a.put("telemap/forge/local/state", b"\xc1")
        assert remote.latest_state() is None
    finally:
        third.undeclare()
        local.close()
        remote.close()


def test_frames_are_validated_like_every_message() -> None:
    ok = Frame(
        site="local", incarnation=1, first=5, tick=6, lookahead=2, items=((7, "state", b"x"),)
    )
    assert decode_frame(encode_frame(ok)) == ok
    bad = [
        ({"lookahead": 0}, "lookahead"),
        ({"items": ((6, "state", b"x"),)}, "before tick 5"),
        ({"items": ((7, "video", b"x"),)}, "video"),
        ({"tick": -1}, "tick"),
        ({"tick": 4}, "ticks 5..4"),
        ({"tick": 5 + 32}, "at most 32"),
    ]
    base = msgspec.structs.asdict(ok)
    for change, needle in bad:
        raw = msgspec.msgpack.encode({"type": "tick_frame", **base, **change})
        with pytest.raises(ProtocolError, match=needle):
            decode_frame(raw)
    with pytest.raises(ProtocolError, match=r"exceeds"):
        decode_frame(b"\x00" * (300 * 1024))


def test_the_lookahead_is_the_smallest_delay_the_injector_can_draw() -> None:
    assert min_delay_ticks(InjectionConfig(), PERIOD_NS) == 1
    assert min_delay_ticks(InjectionConfig(delay_s=0.02), PERIOD_NS) == 20
    assert min_delay_ticks(InjectionConfig(delay_s=0.02, jitter_s=0.005), PERIOD_NS) == 15
    normal = InjectionConfig(delay_s=0.02, jitter_s=0.005, jitter_dist="normal")
    assert min_delay_ticks(normal, PERIOD_NS) == 1
    # every draw of the injector respects it
    cfg = InjectionConfig(delay_s=0.02, jitter_s=0.005, seed=4)
    inj = Injector(cfg, unit_ns=PERIOD_NS)
    assert min(d - s for s in range(5000) if (d := inj.schedule(s)) is not None) >= 15


def test_a_closing_link_lingers_only_until_the_peer_s_last_frame() -> None:
    """Lockstep.linger: True as soon as the peer's last frame is in; False after the timeout."""
    ls = Lockstep(InjectionConfig(), PERIOD_NS)
    assert ls.linger(0.05) is False  # no last frame: waits out the timeout
    last = Frame(site="remote", incarnation=7, first=0, tick=0, lookahead=1, items=(), last=True)
    threading.Timer(0.05, ls.on_frame, (last,)).start()
    assert ls.linger(5.0) is True  # the timeout would have given False
