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
    Command,
    CommandKind,
    EEState,
    InjectionConfig,
    Injector,
    Link,
    ObjectSet,
    ProtocolError,
    encode,
    lockstep,
)
from telemap.protocol.fields import MAX_INT
from telemap.protocol.lockstep import (
    Frame,
    Lockstep,
    decode_frame,
    encode_frame,
    lockstep_key,
    min_delay_ticks,
)
from telemap.protocol.schema import MAX_OBJECTS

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
        ({"ack": -2}, "ack"),
        ({"ack": 1.5}, "ack"),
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


class _LosingPublisher:
    """A link's frame publisher that loses, once each, the frames closing a tick in
    ``lose`` (-1: the last frame).

    What a link reset or a router restart does to frames in flight: reliable Zenoh does not
    send them again.
    """

    def __init__(self, pub: zenoh.Publisher, lose: set[int]) -> None:
        self._pub = pub
        self._lose = set(lose)
        self.lost: list[Frame] = []

    @property
    def matching_status(self) -> zenoh.MatchingStatus:
        return self._pub.matching_status

    def put(self, data: bytes) -> None:
        frame = decode_frame(data)
        hit = {t for t in self._lose if frame.first <= t <= frame.tick or (t < 0 and frame.last)}
        if hit:
            self._lose -= hit
            self.lost.append(frame)
            return
        self._pub.put(data)


def _lose_frames(link: Link, lose: set[int]) -> _LosingPublisher:
    pub = _LosingPublisher(link._frame_pub, lose)
    link._frame_pub = pub  # type: ignore[assignment]
    return pub


def test_lost_frames_are_sent_again_and_the_ticks_do_not_change(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    """Both sites lose frames at the same time (each then waits for the other), and the
    local, which stops first, loses its last frame too: the resends (go-back-N) carry the
    run to its end with the ticks of a run that lost nothing."""
    a, b = sessions
    l2r = InjectionConfig(delay_s=0.004, loss=0.1, seed=5)  # lookahead 4: frames of 2 ticks
    r2l = InjectionConfig()  # 0 ms: a frame per tick
    ticks = 200
    local = Link(a, "resend", "local", "remote", l2r, Lockstep(l2r, PERIOD_NS))
    remote = Link(b, "resend", "remote", "local", r2l, Lockstep(r2l, PERIOD_NS, timeout_s=8.0))
    lost_l = _lose_frames(local, {60, 62, -1})  # two frames in a row, and the last
    lost_r = _lose_frames(remote, {60})
    seen_l: list[int] = []
    seen_r: list[int] = []

    def local_then_close() -> None:
        _ticker(local, ticks, seen_l)
        local.close()  # its last frame is lost: sent again while it lingers

    threads = [
        threading.Thread(target=local_then_close),
        # the remote goes on past the local's end only once it has the local's last frame
        threading.Thread(target=_ticker, args=(remote, ticks + 50, seen_r)),
    ]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(30.0)
        assert not any(t.is_alive() for t in threads)
        # frame boundaries depend on when a site flushed before waiting: look at the ticks
        assert lost_l.lost[-1].last
        assert lost_l.lost[-1].tick == ticks
        for t in (60, 62):
            assert any(f.first <= t <= f.tick for f in lost_l.lost[:-1])
        assert [f.first for f in lost_r.lost] == [60]
        assert seen_r[:ticks] == _expected_seen(l2r, ticks)  # as if nothing had been lost
        assert seen_l == [k - 1 for k in range(ticks)]
        assert local.lockstep is not None
        assert remote.lockstep is not None
        assert local.lockstep.resent >= 3
        assert remote.lockstep.resent >= 1
        assert remote.lockstep.peer_done
        # the lost frames' successors, which came first, were kept for their turn, and a
        # resent frame already taken was ignored: nothing refused, nothing counted as a drop
        assert remote.snapshot()["local_to_remote"]["dropped"] == {}
        assert local.snapshot()["remote_to_local"]["dropped"] == {}
        assert remote.lockstep.duplicates >= 1
    finally:
        local.close()
        remote.close()


def test_acknowledged_frames_are_not_kept_and_a_resend_is_ignored() -> None:
    ls = Lockstep(InjectionConfig(), PERIOD_NS)
    sent = []
    for _ in range(5):
        ls.close_tick()
        sent.append(ls.take_frame("local", 1))
    assert ls.unacknowledged() == sent  # the peer acknowledged nothing yet
    peer = Frame(site="remote", incarnation=9, first=0, tick=0, lookahead=1, ack=2)
    assert ls.on_frame(peer) is None
    assert ls.unacknowledged() == sent[3:]  # ticks 0..2 are the peer's
    ls.close_tick()
    sent.append(ls.take_frame("local", 1))
    assert ls.progress()["unacknowledged"] == 3  # the acknowledged were let go on sending
    assert decode_frame(sent[-1]).ack == 0  # this site's newest tick of the peer
    assert ls.on_frame(peer) is None  # the same frame again: ignored...
    assert ls.duplicates == 1  # ...and counted as a resend, not refused
    assert ls.peer_tick == 0
    resent: list[list[bytes]] = []
    assert ls.await_tick(1, lambda *_: None, resend=resent.append)  # known: no wait
    assert resent == []
    t0 = time.monotonic()
    nxt = Frame(site="remote", incarnation=9, first=1, tick=1, lookahead=1, ack=5)
    threading.Timer(0.9, ls.on_frame, (nxt,)).start()
    assert ls.await_tick(2, lambda *_: None, resend=resent.append)  # waits 0.9 s
    assert time.monotonic() - t0 >= 0.8
    assert len(resent) >= 2  # after 0.25 s of waiting, then after 0.5 s more...
    assert all(r == sent[3:] for r in resent)  # ...all the unacknowledged, in order
    assert ls.unacknowledged() == []  # the peer now has them all


def test_a_peer_that_never_acknowledges_does_not_grow_the_resend_buffer(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(lockstep, "MAX_UNACKED", 50)
    ls = Lockstep(InjectionConfig(), PERIOD_NS)
    for _ in range(500):
        ls.close_tick()
        ls.take_frame("local", 1)
    kept = ls.unacknowledged()
    assert len(kept) == 50
    assert decode_frame(kept[0]).first == 450  # the newest are kept, in order


def test_a_frame_after_a_gap_waits_for_its_turn_and_one_too_far_ahead_is_refused() -> None:
    ls = Lockstep(InjectionConfig(delay_s=0.004), PERIOD_NS)  # lookahead 4

    def frame(first: int, tick: int, **kw: object) -> Frame:
        return Frame(site="remote", incarnation=3, first=first, tick=tick, lookahead=1, **kw)  # type: ignore[arg-type]

    assert ls.on_frame(frame(0, 0)) is None
    assert ls.on_frame(frame(3, 4, items=((5, "state", b"s"),))) is None  # ticks 1, 2 lost
    assert ls.peer_tick == 0  # kept, not taken
    assert ls.progress()["held_ahead"] == 1
    # the peer cannot be further ahead than this site's tick + its lookahead (+ a batch)
    assert ls.on_frame(frame(200, 200)) == "lockstep_order"
    assert ls.on_frame(frame(1, 2)) is None  # the missing ticks, resent
    assert ls.peer_tick == 4  # and the kept frame after them
    assert ls.progress()["held_ahead"] == 0
    got: list[tuple[str, bytes, int]] = []
    for k in range(6):  # tick 5 needs the peer's tick 4
        ls.tick = k
        assert ls.await_tick(k, lambda *a: got.append(a))
    assert got == [("state", b"s", 5 * PERIOD_NS)]
    assert ls.on_frame(frame(3, 4)) is None  # its resend: ignored
    assert ls.duplicates == 1


def test_a_frame_closes_once_its_payloads_fill_it_and_one_too_large_is_refused() -> None:
    """Frames stay small enough for the low-latency transport (no fragmentation), whatever
    the lookahead; a frame larger than the transport carries is an error, nothing sent."""
    from telemap.protocol.lockstep import FRAME_FILL_BYTES, LOW_LATENCY_FRAME_BYTES

    far = InjectionConfig(delay_s=1.0)  # lookahead 1000 ticks: 32 ticks a frame by count
    ls = Lockstep(far, PERIOD_NS, max_frame_bytes=LOW_LATENCY_FRAME_BYTES)
    assert ls.batch == 32
    frames = []
    for _ in range(9):
        ls.offer("state", b"x" * 1500, reliable=False)
        if ls.close_tick():
            frames.append(decode_frame(ls.take_frame("local", 7)))
    assert [(f.first, f.tick) for f in frames] == [(0, 2), (3, 5), (6, 8)]  # 4.5 KB each
    assert 3 * 1500 >= FRAME_FILL_BYTES > 2 * 1500

    # the largest tick there can be (256 objects with 64-character ids, a state, commands
    # with 200-character reasons) after a frame filled just below its bound still fits
    objects = ObjectSet(
        site="local", seq=MAX_INT, stamp_ns=MAX_INT, incarnation=MAX_INT,
        ids=tuple(f"{i:064d}" for i in range(MAX_OBJECTS)),
        positions_m=((-1.2345678901234567e300, 2.2e-308, 3.3),) * MAX_OBJECTS,
        orientations_wxyz=((0.5, -0.5, 0.5, -0.5),) * MAX_OBJECTS,
    )  # fmt: skip
    command = Command(
        kind=CommandKind.STOP, site="local", seq=MAX_INT, stamp_ns=MAX_INT, reason="é" * 200
    )
    ls = Lockstep(far, PERIOD_NS, max_frame_bytes=LOW_LATENCY_FRAME_BYTES)
    ls.offer("state", b"s" * (FRAME_FILL_BYTES - 1), reliable=False)
    assert not ls.close_tick()  # just below the bound: the frame goes on
    ls.offer("state", encode(_state("local", MAX_INT, 1)), reliable=False)
    ls.offer("objects", encode(objects), reliable=True)
    for _ in range(8):
        ls.offer("cmd", encode(command), reliable=True)
    assert ls.close_tick()
    assert len(ls.take_frame("local", MAX_INT)) <= LOW_LATENCY_FRAME_BYTES

    small = Lockstep(InjectionConfig(), PERIOD_NS, max_frame_bytes=2048)
    small.offer("objects", b"o" * 3000, reliable=True)
    small.close_tick()
    with pytest.raises(ProtocolError, match=r"3[0-9]{3} bytes .*more than the 2048") as err:
        small.take_frame("local", 7)
    assert err.value.reason == "too_large"
    assert small.unsent  # nothing was taken: the tick is still to send
    with pytest.raises(ProtocolError, match="max_frame_bytes"):
        Lockstep(InjectionConfig(), PERIOD_NS, max_frame_bytes=10**9)


def test_lockstep_over_the_low_latency_transport_delivers_the_same_ticks() -> None:
    """Both peers on Zenoh's low-latency transport, as an experiment trial runs them: the
    ticks at which each state is seen are the ones the sender's injector decided."""
    from protocol_peer import free_port

    from telemap.protocol import SessionConfig, open_session

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    l2r = InjectionConfig(delay_s=0.02, jitter_s=0.005, loss=0.25, seed=11)
    r2l = InjectionConfig()
    ticks = 300
    with (
        open_session(SessionConfig(listen=(endpoint,), low_latency=True)) as a,
        open_session(SessionConfig(connect=(endpoint,), low_latency=True)) as b,
    ):
        seen_l, seen_r, local, remote = _run_pair(a, b, "ll", l2r, r2l, ticks, 5)
        try:
            assert seen_r == _expected_seen(l2r, ticks)
            assert seen_l == [k - 1 for k in range(ticks)]
            assert local.snapshot()["remote_to_local"]["dropped"] == {}
        finally:
            local.close()
            remote.close()


def test_a_frame_too_large_for_the_transport_stops_the_loop_with_the_reason() -> None:
    """run_loop around a stand-in site whose fourth tick sends more than its lockstep's
    transport carries: the loop ends (``lockstep_frame_too_large``) with the reason as an
    event, instead of a traceback or a frame the peer would never see."""
    from types import SimpleNamespace

    from own_thread import in_own_thread

    from telemap.core.loop import run_loop
    from telemap.signals import StopFlag

    ls = Lockstep(InjectionConfig(), PERIOD_NS, max_frame_bytes=2048)
    sent: list[bytes] = []

    def end_tick(*, last: bool = False) -> None:
        ls.close_tick()
        sent.append(ls.take_frame("local", 7, last=last))

    link = SimpleNamespace(
        lockstep=ls,
        wait_matched=lambda timeout_s, stopped=None: True,
        await_tick=lambda tick, stopped=None: True,
        end_tick=end_tick,
    )
    events: list[str] = []
    core = SimpleNamespace(
        opts=SimpleNamespace(
            rate_hz=1000.0, duration_s=1.0, realtime=False, cpu=None, site="local",
            clock="lockstep", lockstep_timeout_s=1.0,
        ),
        link=link, robot=SimpleNamespace(), ticks=0, slack_ms=0.0, peer="remote",
        phase_means_ms=dict,
        event=lambda text, level="INFO": events.append(f"{level} {text}"),
    )  # fmt: skip

    def tick(now_ns: int) -> None:
        big = core.ticks == 3
        ls.offer("objects" if big else "state", b"o" * (3000 if big else 300), reliable=True)
        link.end_tick()
        core.ticks += 1

    core.tick = tick
    # in a thread of its own: the loop tightens its thread's timer slack for good
    timing = in_own_thread(lambda: run_loop(core, StopFlag()))  # type: ignore[arg-type]
    assert timing["stopped_by"] == "lockstep_frame_too_large"
    assert core.ticks == 3
    assert len(sent) == 3
    assert events[-1].startswith("ERROR lockstep: the frame of ticks 3..3 is 30")
