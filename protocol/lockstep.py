"""The lockstep clock's wire: two sites in control ticks, conservative synchronisation.

In lockstep (``--clock lockstep``) time is counted in control ticks and the result no longer
depends on network timing or machine load. The two sites stay two processes talking over
real Zenoh; what changes is who decides when a message arrives:

- **The sender decides, in ticks.** At its tick ``s`` a site offers each outgoing message
  (state, objects, command) to its seeded :class:`~protocol.injection.Injector`, which
  counts in ticks: delivered at tick ``d >= s + 1``, or dropped (loss, outage). What is kept
  goes into the site's one :class:`Frame` of tick ``s`` as ``(d, stream, payload)``, the
  payload being the stream's ordinary message bytes.
- **Every tick is closed by a frame.** A frame closes the ticks ``first..tick`` and
  carries what they sent, even nothing: an empty frame is the heartbeat that announces
  "these ticks are done, nothing more was sent in them", so a dropped message is
  announced too and no wait is unbounded. With a lookahead ``L >= 2`` a frame closes up
  to ``min(L // 2, MAX_BATCH)`` ticks (fewer puts; the peer is that far behind anyway), or
  fewer once its payloads reach :data:`FRAME_FILL_BYTES` (Zenoh's low-latency transport,
  which the experiment's trials use, does not fragment: :data:`LOW_LATENCY_FRAME_BYTES`),
  and a site about to wait for its peer first sends what it has, so two sites never wait
  on each other's unsent frames. Frames go on one key per site (:func:`lockstep_key`),
  reliable and blocking (:data:`LOCKSTEP_QOS`), in order.
- **A lost frame is sent again (go-back-N).** Reliable Zenoh does not resend what a link
  reset or a router lost, and the peer cannot compute without it. Every frame carries
  ``ack``, the newest of the peer's ticks the sender has (its peer tick); each site keeps
  its frames the peer has not acknowledged (at most about both lookaheads' worth), and a
  site that has waited :data:`RESEND_S` for the peer, or lingers at its end, sends them
  all again, in order (and again after twice as long, up to :data:`RESEND_MAX_S`). The
  receiver takes the frame that continues its peer's ticks,
  ignores one it already has (a resend: counted in the wall-clock figures, not as a
  drop), and keeps one that skips ticks until the missing ones come, if the peer could
  have sent it (no further than this site's tick plus its lookahead: the peer needs this
  site's frames to go on); one further ahead is refused (``lockstep_order``). What is
  resent are the same bytes, so the ticks and the results do not change.
- **The receiver waits only as long as it must.** Every frame carries the sender's
  *lookahead* ``L`` (:func:`min_delay_ticks`: the smallest delay its injector can draw, at
  least one tick). Anything delivered at or before tick ``k`` was sent at or before
  ``k - L``, so a site computes tick ``k`` once it has the peer's frame of tick ``k - L``
  (or the peer's last frame). With 20 ms of delay at 1 kHz the sites run up to 20 ticks
  apart without waiting; with 0 ms they alternate tick by tick (a message is seen the
  tick after it is sent: in lockstep the smallest delay is one tick).
- **Delivery by tick.** At tick ``k`` the receiver takes every pending item with
  ``d <= k``, in the order ``(d, send tick, position in the frame)``, and hands each to
  the ordinary receive path of its stream (the same decoding, sequence tracking and
  statistics as in real time), with the receive time ``k × period``.

Same configuration and seed, same ticks: every decision is made in ticks by seeded code,
so two runs give byte-identical results whatever the machine does meanwhile.

Start and end: a site starts ticking once its frame publisher has matched the peer's
subscriber (:meth:`telemap.protocol.Link.wait_matched`), so no frame is lost before the
peer listens; the last frame (``last=True``, sent when the link closes) releases the peer,
which delivers what is still pending and then stops too (:meth:`Lockstep.peer_finished`).
A peer that dies is a clear error after a wall-clock timeout (``reason="lockstep_timeout"``),
not a hang.

Frames are validated like every message (:class:`Frame.__post_init__`): a frame that is
not the bound incarnation's next tick is dropped and counted (``lockstep_order``,
``lockstep_incarnation``); the lockstep does not survive a restarted peer (a real-time
concern, see :mod:`telemap.core.safety`).
"""

from __future__ import annotations

import heapq
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Literal

import msgspec

from telemap.protocol.errors import ProtocolError
from telemap.protocol.fields import MAX_INT, fail
from telemap.protocol.injection import InjectionConfig, Injector
from telemap.protocol.keys import QoS, validate_session_name
from telemap.protocol.messages import SCHEMA_VERSION, SITES, Site

__all__ = [
    "LOCKSTEP_QOS",
    "Frame",
    "Lockstep",
    "decode_frame",
    "encode_frame",
    "lockstep_key",
    "min_delay_ticks",
]

Stream = Literal["state", "objects", "cmd"]
STREAMS: tuple[Stream, ...] = ("state", "objects", "cmd")
MAX_BATCH = 32
"""Most ticks one frame closes."""
MAX_ITEMS = 4 * MAX_BATCH
"""Most items one frame may carry (a tick sends a state, maybe objects, a few commands)."""
MAX_FRAME_BYTES = 256 * 1024
"""Largest accepted frame [bytes] (a few messages of at most 64 KiB each)."""
FRAME_FILL_BYTES = 4 * 1024
"""A frame is closed once its payloads reach this many bytes, whatever its tick count (a
state is about 0.3 KiB: ten ticks at 20 ms one way, three frames a batch at 1 s), so that
with one more tick's messages in it (the largest object set is 33 KiB) it stays within
:data:`LOW_LATENCY_FRAME_BYTES`. Frame bounds do not change what is delivered when."""
LOW_LATENCY_FRAME_BYTES = 44_000
"""Largest frame [bytes] sent over Zenoh's low-latency transport. It has no fragmentation
(one 64 KiB batch), and here (zenoh-python 1.10, TCP on loopback) it lost the first message
of 48–50 KB that followed small ones, while up to 47.5 KB came through; a larger frame is an
error where it is made (the run stops with the reason), not a frame the peer never sees."""
MAX_LOOKAHEAD = 1_000_000
MAX_AHEAD = 4096
"""Most of the peer's frames kept while the frames before them are missing."""
MAX_UNACKED = 8192
"""Most of this site's frames kept for a resend. The peer's acknowledgements keep far
fewer (both lookaheads' worth: 3 frames at 0 ms, about 65 at 1 s one way); the bound is
for a peer that never acknowledges (the oldest frame is let go: losing it would then stop
the run on the lockstep timeout, as without a resend)."""
RESEND_S = 0.25
"""Wall-clock time [s] a site waits for its peer before it resends its unacknowledged
frames: far above a frame's trip (0.1 ms here), far below the lockstep timeout (10 s).
While the wait goes on the interval doubles, up to :data:`RESEND_MAX_S` (a stopped peer
is not flooded: five resends in a 10 s timeout)."""
RESEND_MAX_S = 2.0


class _ResendClock:
    """When to resend while one wait goes on: after RESEND_S, then twice as long each time
    (up to RESEND_MAX_S). Wall-clock seconds (``time.monotonic``)."""

    def __init__(self, start: float) -> None:
        self._interval = RESEND_S
        self._at = start + RESEND_S

    def due(self, now: float) -> bool:
        if now < self._at:
            return False
        self._interval = min(2 * self._interval, RESEND_MAX_S)
        self._at = now + self._interval
        return True


LOCKSTEP_QOS = QoS(
    express=False, priority="REAL_TIME", reliability="RELIABLE", congestion_control="BLOCK"
)
"""Frames: every one counts (the peer waits for it), in order, sent at once."""


def lockstep_key(session: str, site: str) -> str:
    """Key of ``site``'s lockstep frames (written by ``site``)."""
    if site not in SITES:
        raise ProtocolError("value", f"site {site!r} must be one of {list(SITES)}")
    return f"telemap/{validate_session_name(session)}/{site}/tick"


def min_delay_ticks(config: InjectionConfig, period_ns: int) -> int:
    """The smallest delay [ticks] the injector of ``config`` can give a message (>= 1).

    Uniform jitter ``J`` around a delay ``D`` gives at least ``round(D - J)`` ticks; normal
    jitter is unbounded below, so only the one-tick floor of the lockstep holds.
    """
    if config.jitter_s > 0 and config.jitter_dist == "normal":
        return 1
    scale = 1e9 / period_ns
    return max(1, round((config.delay_s - config.jitter_s) * scale))


class Frame(msgspec.Struct, tag="tick_frame", frozen=True, kw_only=True,
            forbid_unknown_fields=True, tag_field="type"):  # fmt: skip
    """What one site sent during some ticks, and that those ticks are done.

    Attributes:
        site: The sender.
        incarnation: The sending process's random id (see :mod:`protocol.messages`).
        first: The first tick this frame closes (the previous frame's ``tick`` + 1).
        tick: The last tick this frame closes (>= ``first``).
        lookahead: The sender's smallest delay [ticks] (:func:`min_delay_ticks`), >= 1.
        items: ``(delivery tick, stream, payload)`` in the order sent; each delivery tick
            >= ``first + lookahead``.
        last: The sender stops after this tick (its link closed).
        ack: The receiver's newest tick the sender had when it sent this frame (-1: none);
            the receiver no longer keeps its frames up to that tick for a resend.
        v: Schema version.
    """

    site: Site
    incarnation: int
    first: int
    tick: int
    lookahead: int
    items: tuple[tuple[int, Stream, bytes], ...] = ()
    last: bool = False
    ack: int = -1
    v: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        o = "Frame"
        if type(self.v) is not int or self.v != SCHEMA_VERSION:
            raise fail("version", f"{o}: unsupported schema version {self.v!r}")
        if self.site not in SITES:
            raise fail("value", f"{o}.site {self.site!r} must be one of {list(SITES)}")
        for name in ("incarnation", "first", "tick"):
            value = getattr(self, name)
            if type(value) is not int or not 0 <= value <= MAX_INT:
                raise fail("range", f"{o}.{name} must be an integer in [0, 2**63), got {value!r}")
        if self.tick < self.first or self.tick - self.first >= MAX_BATCH:
            raise fail("range", f"{o}: ticks {self.first}..{self.tick}: at most {MAX_BATCH}")
        la = self.lookahead
        if type(la) is not int or not 1 <= la <= MAX_LOOKAHEAD:
            raise fail("range", f"{o}.lookahead must be in [1, {MAX_LOOKAHEAD}], got {la!r}")
        if type(self.ack) is not int or not -1 <= self.ack <= MAX_INT:
            raise fail("range", f"{o}.ack must be an integer in [-1, 2**63), got {self.ack!r}")
        if type(self.last) is not bool:
            raise fail("type", f"{o}.last must be a bool, got {self.last!r}")
        if len(self.items) > MAX_ITEMS:
            raise fail("range", f"{o}: {len(self.items)} items, at most {MAX_ITEMS}")
        for due, stream, payload in self.items:
            if type(due) is not int or not self.first + la <= due <= MAX_INT:
                raise fail(
                    "range",
                    f"{o}: delivery tick {due!r} before tick {self.first} + lookahead {la}",
                )
            if stream not in STREAMS:
                raise fail("value", f"{o}: unknown stream {stream!r}")
            if type(payload) is not bytes:
                raise fail("type", f"{o}: a payload must be bytes, got {type(payload).__name__}")


_ENCODER = msgspec.msgpack.Encoder()
_DECODER = msgspec.msgpack.Decoder(Frame)


def encode_frame(frame: Frame) -> bytes:
    """Serialise a frame to msgpack bytes."""
    if type(frame) is not Frame:
        raise ProtocolError("type", f"encode_frame: expected a Frame, got {type(frame).__name__}")
    return _ENCODER.encode(frame)


def decode_frame(data: bytes | bytearray | memoryview) -> Frame:
    """Parse and validate a frame; :class:`ProtocolError` with a ``reason`` otherwise."""
    if len(data) > MAX_FRAME_BYTES:
        raise ProtocolError(
            "too_large", f"decode_frame: {len(data)} bytes exceeds {MAX_FRAME_BYTES} bytes"
        )
    try:
        return _DECODER.decode(data)
    except msgspec.ValidationError as exc:
        cause = exc.__cause__
        if isinstance(cause, ProtocolError):
            raise ProtocolError(cause.reason, f"decode_frame: {cause}") from None
        raise ProtocolError("schema", f"decode_frame: {exc}") from None
    except Exception as exc:
        raise ProtocolError("malformed", f"decode_frame: {type(exc).__name__}: {exc}") from None


Deliver = Callable[[Stream, bytes, int], None]
"""``deliver(stream, payload, receive_ns)``: the link's ordinary receive path."""
Resend = Callable[[list[bytes]], None]
"""``resend(frames)``: the link puts these encoded frames again, in order."""


class Lockstep:
    """One site's end of the lockstep: its outgoing frame, the peer's pending items.

    The control loop calls :meth:`offer` (through the link's ``publish_*``), then
    :meth:`end_tick` and :meth:`await_tick` once per tick (through
    :class:`telemap.core.clock.LockstepClock`); Zenoh's thread calls :meth:`on_frame`.

    Args:
        injection: This site's outgoing injection (decided here, in ticks).
        period_ns: Duration of one tick [ns].
        timeout_s: Wall-clock time [s] a tick may wait for the peer before it is an error.
        max_frame_bytes: Largest frame this site may send (:data:`MAX_FRAME_BYTES`;
            :data:`LOW_LATENCY_FRAME_BYTES` over Zenoh's low-latency transport).
    """

    def __init__(
        self,
        injection: InjectionConfig,
        period_ns: int,
        *,
        timeout_s: float = 10.0,
        max_frame_bytes: int = MAX_FRAME_BYTES,
    ):
        if isinstance(period_ns, bool) or not isinstance(period_ns, int) or period_ns < 1:
            raise ProtocolError("value", f"lockstep period must be >= 1 ns, got {period_ns!r}")
        if not (isinstance(timeout_s, (int, float)) and math.isfinite(timeout_s) and timeout_s > 0):
            raise ProtocolError("value", f"lockstep timeout must be > 0 s, got {timeout_s!r}")
        self.injection = injection
        self.period_ns = period_ns
        self.timeout_s = float(timeout_s)
        if not (type(max_frame_bytes) is int and 1024 <= max_frame_bytes <= MAX_FRAME_BYTES):
            raise ProtocolError(
                "value",
                f"lockstep max_frame_bytes must be in [1024, {MAX_FRAME_BYTES}], "
                f"got {max_frame_bytes!r}",
            )
        self.max_frame_bytes = max_frame_bytes
        self.lookahead = min_delay_ticks(injection, period_ns)
        self.batch = max(1, min(self.lookahead // 2, MAX_BATCH))
        self._first = 0  # the first tick not yet sent in a frame
        self.injector = Injector(injection, unit_ns=period_ns)
        self.tick = 0
        self._items: list[tuple[int, Stream, bytes]] = []
        self._item_bytes = 0  # the payloads' bytes in _items
        self._cond = threading.Condition()
        self._pending: list[tuple[int, int, int, Stream, bytes]] = []
        self._peer_tick = -1
        self._peer_lookahead = 1  # until the peer's first frame: the smallest possible
        self._peer_last = False
        self._peer_incarnation: int | None = None
        self._peer_ack = -1  # the newest of this site's ticks the peer has
        self._unacked: deque[tuple[int, bytes]] = deque()  # (last tick, encoded frame)
        self._ahead: dict[int, Frame] = {}  # the peer's frames after a gap, by first tick
        self.waits = 0  # wall-clock figures (not results): read by the loop's clock
        self.wait_ns = 0
        self.resent = 0  # frames sent again (see RESEND_S)
        self.duplicates = 0  # the peer's frames received again (its resends), ignored

    # -- sending (the loop's thread) ------------------------------------------------------
    def offer(self, stream: Stream, payload: bytes, *, reliable: bool) -> int | None:
        """Decide the fate of a message sent now: its delivery tick, or None (dropped)."""
        due = self.injector.schedule(self.tick, reliable=reliable)
        if due is None:
            return None
        due = max(due, self.tick + 1)  # a message is seen the tick after it is sent
        self._items.append((due, stream, payload))
        self._item_bytes += len(payload)
        return due

    def close_tick(self) -> bool:
        """This tick is done; the next begins. True when a frame is due (:meth:`take_frame`)."""
        self.tick += 1
        return (
            self.tick - self._first >= self.batch
            or len(self._items) >= MAX_ITEMS - 8
            or self._item_bytes >= FRAME_FILL_BYTES
        )

    @property
    def unsent(self) -> bool:
        """Closed ticks not yet sent in a frame."""
        return self.tick > self._first

    def take_frame(self, site: Site, incarnation: int, *, last: bool = False) -> bytes:
        """The encoded frame of the closed ticks not yet sent (at least one).

        Raises:
            ProtocolError: ``reason="too_large"``: the frame exceeds :attr:`max_frame_bytes`
                (the ticks sent more than the transport carries; nothing is sent).
        """
        if not self.unsent:
            raise ProtocolError("value", "take_frame: no closed tick to send")
        frame = Frame(
            site=site, incarnation=incarnation, first=self._first, tick=self.tick - 1,
            lookahead=self.lookahead, items=tuple(self._items), last=last, ack=self._peer_tick,
        )  # fmt: skip
        data = encode_frame(frame)
        if len(data) > self.max_frame_bytes:
            raise ProtocolError(
                "too_large",
                f"lockstep: the frame of ticks {frame.first}..{frame.tick} is {len(data)} "
                f"bytes ({len(frame.items)} messages), more than the {self.max_frame_bytes} "
                "this transport carries (Zenoh's low-latency transport does not fragment)",
            )
        self._items.clear()
        self._item_bytes = 0
        self._first = self.tick
        unacked = self._unacked
        while unacked and (unacked[0][0] <= self._peer_ack or len(unacked) >= MAX_UNACKED):
            unacked.popleft()
        unacked.append((frame.tick, data))
        return data

    def unacknowledged(self) -> list[bytes]:
        """This site's sent frames the peer has not acknowledged, oldest first."""
        with self._cond:
            return self._unacknowledged()

    def _unacknowledged(self) -> list[bytes]:
        return [data for tick, data in self._unacked if tick > self._peer_ack]

    # -- receiving (Zenoh's thread) -------------------------------------------------------
    def on_frame(self, frame: Frame) -> str | None:
        """Take the peer's frame; the reason it is refused, or None."""
        with self._cond:
            if self._peer_incarnation is None:
                self._peer_incarnation = frame.incarnation
            elif frame.incarnation != self._peer_incarnation:
                return "lockstep_incarnation"
            if frame.tick <= self._peer_tick:
                self.duplicates += 1  # a resend of a frame already taken
                return None
            if self._peer_last:
                return "lockstep_order"
            if frame.first != self._peer_tick + 1:
                # it skips ticks: the frames between were lost (they will be sent again),
                # or it is forged. Keep it for its turn if the peer could have sent it: the
                # peer computes tick t only once it has this site's frame of t - lookahead
                if (
                    frame.first <= self._peer_tick
                    or frame.tick > self.tick + self.lookahead + 2 * MAX_BATCH
                    or len(self._ahead) >= MAX_AHEAD
                ):
                    return "lockstep_order"
                self._ahead.setdefault(frame.first, frame)
                return None
            self._take(frame)
            ahead = self._ahead
            while ahead and not self._peer_last:
                nxt = ahead.pop(self._peer_tick + 1, None)
                if nxt is None:
                    break
                self._take(nxt)
            if ahead:
                for first in [f for f, held in ahead.items() if held.tick <= self._peer_tick]:
                    del ahead[first]  # overtaken by what was taken (other frame bounds)
                    self.duplicates += 1
            self._cond.notify_all()
        return None

    def _take(self, frame: Frame) -> None:
        """The frame that continues the peer's ticks (the lock held)."""
        self._peer_ack = max(self._peer_ack, frame.ack)
        for i, (due, stream, payload) in enumerate(frame.items):
            heapq.heappush(self._pending, (due, frame.tick, i, stream, payload))
        self._peer_tick = frame.tick
        self._peer_lookahead = frame.lookahead
        self._peer_last = frame.last

    def linger(self, timeout_s: float, resend: Resend | None = None) -> bool:
        """Wait (at most ``timeout_s``) until the peer's last frame came; True if it did.

        Meanwhile, after :data:`RESEND_S` and then twice as long each time, ``resend`` gets
        the frames the peer has not acknowledged (it may be waiting for one that was lost).
        """
        start = time.monotonic()
        deadline = start + timeout_s
        resends = _ResendClock(start)
        with self._cond:
            while not self._peer_last:
                now = time.monotonic()
                if now >= deadline:
                    return False
                if resend is not None and resends.due(now):
                    self._resend(resend)
                self._cond.wait(min(deadline - now, 0.05))
        return True

    def _resend(self, resend: Resend) -> None:
        """Hand the unacknowledged frames to ``resend``, outside the lock (held on entry)."""
        frames = self._unacknowledged()
        if not frames:
            return
        self.resent += len(frames)
        self._cond.release()
        try:
            resend(frames)
        finally:
            self._cond.acquire()

    @property
    def peer_tick(self) -> int:
        """The peer's newest completed tick (-1 before its first frame)."""
        return self._peer_tick

    @property
    def peer_done(self) -> bool:
        """The peer sent its last frame."""
        return self._peer_last

    def peer_finished(self, tick: int) -> bool:
        """The peer stopped before ``tick`` and everything it sent has been delivered.

        Decided in ticks (its last frame, and no pending item), so the same in every run:
        a lockstep site stops there too (there is no time without the peer).
        """
        with self._cond:
            return self._peer_last and tick > self._peer_tick and not self._pending

    # -- the tick boundary (the loop's thread) -------------------------------------------
    def await_tick(
        self,
        tick: int,
        deliver: Deliver,
        stopped: Callable[[], bool] | None = None,
        flush: Callable[[], None] | None = None,
        resend: Resend | None = None,
    ) -> bool:
        """Block until every peer message due at or before ``tick`` is known; deliver them.

        ``flush()`` is called before blocking (the caller sends its unsent ticks, which the
        peer may be waiting for); after :data:`RESEND_S` of waiting (then twice as long
        each time), ``resend`` gets the frames the peer has not acknowledged. Returns False
        if ``stopped()`` became true while waiting (nothing delivered).

        Raises:
            ProtocolError: ``reason="lockstep_timeout"`` when the peer's frame did not come
                within :attr:`timeout_s` of wall-clock time.
        """
        if flush is not None and not self._known(tick) and self.unsent:
            flush()
        with self._cond:
            if not self._known(tick):
                t0 = time.monotonic_ns()
                deadline = t0 + round(self.timeout_s * 1e9)
                resends = _ResendClock(t0 * 1e-9)
                self.waits += 1
                while not self._known(tick):
                    if stopped is not None and stopped():
                        return False
                    now_ns = time.monotonic_ns()
                    if resend is not None and resends.due(now_ns * 1e-9):
                        self._resend(resend)
                        continue
                    left = deadline - now_ns
                    if left <= 0:
                        raise ProtocolError(
                            "lockstep_timeout",
                            f"lockstep: tick {tick} waited {self.timeout_s:g} s for the "
                            f"peer's frame of tick {tick - self._peer_lookahead}; its last "
                            f"was tick {self._peer_tick} (is the peer running?)",
                        )
                    self._cond.wait(min(left * 1e-9, 0.05))
                self.wait_ns += time.monotonic_ns() - t0
            due: list[tuple[int, int, int, Stream, bytes]] = []
            pending = self._pending
            while pending and pending[0][0] <= tick:
                due.append(heapq.heappop(pending))
        now = tick * self.period_ns
        for _, _, _, stream, payload in due:
            deliver(stream, payload, now)
        return True

    def _known(self, tick: int) -> bool:
        return self._peer_last or self._peer_tick >= tick - self._peer_lookahead

    def snapshot(self) -> dict[str, Any]:
        """Figures for the link's snapshot (in ticks: the same in every run)."""
        return {"tick": self.tick, "lookahead_ticks": self.lookahead}

    def progress(self) -> dict[str, Any]:
        """Where the peer is now (depends on when it is asked: a wall-clock figure)."""
        with self._cond:
            return {
                "peer_tick": self._peer_tick,
                "peer_lookahead_ticks": self._peer_lookahead,
                "peer_done": self._peer_last,
                "pending": len(self._pending),
                "held_ahead": len(self._ahead),
                "unacknowledged": len(self._unacked),
                "resent_frames": self.resent,
                "duplicate_frames": self.duplicates,
            }
