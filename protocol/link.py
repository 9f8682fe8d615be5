"""A site's link to its peer over Zenoh: publish own streams, receive the peer's, stats.

One :class:`Link` per site process, built on three bases: the receiving half
:class:`~protocol.inbox.Inbox` (mailboxes, trackers, callbacks), the sending half
:class:`~protocol.outbox.Outbox` (checks and routes the own streams) and
:class:`~protocol.commands.CommandOutbox` (commands kept until the peer is matched). The
Link itself declares the publishers, subscribers and liveliness token they use once, at
construction, closes lockstep ticks, reports its statistics, and undeclares everything in
:meth:`close` (or at the end of a ``with`` block); the caller owns and closes the Zenoh
session afterwards::

    with open_session(cfg) as session, Link(session, "demo", "local", "remote", inj) as link:
        while running:
            peer = link.latest_state()            # (EEState, receive_ns) or None, no blocking
            for cmd in link.drain_commands(): ...
            echo_stamp_ns, echo_age_ns = link.echo()
            link.publish_state(EEState(..., echo_stamp_ns=echo_stamp_ns,
                                       echo_age_ns=echo_age_ns))

Injection happens on the **sending** side, for the direction this process sends, so each
process is configured with its own outgoing delay/jitter/loss; message age and round trip
are measured on the receiving side. With an identity injection config nothing is queued
and no thread exists: ``publish_state`` encodes and puts.

Threading model:
    - Zenoh runs the subscriber and liveliness callbacks on its own threads. A state or
      object callback decodes, checks the sender and the sequence number, and swaps a
      one-slot mailbox: an immutable ``(message, receive_ns)`` tuple assigned to an
      attribute, which is atomic in CPython, so :meth:`latest_state` never blocks and
      never sees a half-written value. Commands go to a ``collections.deque`` (append and
      popleft are thread-safe).
    - Statistics are recorded under ``stats.lock`` (a few hundred ns, never held across
      I/O), except those of valid states, which only the state callback writes (Zenoh
      calls one subscriber's callbacks one at a time): no lock on the 1 kHz path.
    - ``publish_state``/``publish_objects`` are meant to be called by one thread (the
      control loop); ``send_command`` may be called from any thread.
    - With injected delay, a :class:`~protocol.scheduler.DelayedSender` thread puts the
      payloads at their scheduled times. In lockstep (``lockstep`` a
      :class:`~protocol.lockstep.Lockstep`) there is no thread and no real time: the
      injection decides delivery ticks, everything a tick sends travels in that tick's one
      frame (:meth:`end_tick`), and :meth:`await_tick` delivers what is due (see
      :mod:`telemap.protocol.lockstep`). The peer's plain state and objects keys are not
      even subscribed to then: only its frames count.

Sequence numbers and incarnations: one :class:`~protocol.tracker.SequenceTracker` per
stream and sender decides what is accepted (its module docstring has the rule: ordered
within an incarnation; a far jump or a new incarnation is a candidate until the stream
confirms it, so no single message locks a stream). When the peer's liveliness token
disappears its trackers reset, so a restarted peer is accepted from its first message.
Every message this link sends carries its :attr:`Link.incarnation` (the sites build
their messages with it).

Commands are reliable from the start (:mod:`telemap.protocol.commands`).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from types import TracebackType
from typing import TYPE_CHECKING, Any

from telemap.protocol.commands import CommandOutbox
from telemap.protocol.errors import ProtocolError
from telemap.protocol.inbox import Inbox, PeerCallback
from telemap.protocol.injection import InjectionConfig
from telemap.protocol.keys import (
    COMMAND_QOS,
    OBJECTS_QOS,
    STATE_QOS,
    command_key,
    liveliness_key,
    objects_key,
    state_key,
    validate_session_name,
)
from telemap.protocol.lockstep import LOCKSTEP_QOS, Lockstep, lockstep_key
from telemap.protocol.messages import (
    SITES,
    Site,
    new_incarnation,
)
from telemap.protocol.outbox import Outbox
from telemap.protocol.scheduler import DelayedSender
from telemap.protocol.stats import LinkStats

LINGER_S = 2.0
"""Lockstep: how long a closing link waits for the peer's last frame [s]."""

if TYPE_CHECKING:
    import zenoh

_IDENTITY = InjectionConfig()
_monotonic_ns = time.monotonic_ns


class Link(Inbox, Outbox, CommandOutbox):
    """The link of ``own_site`` to ``peer_site`` in one telemap session.

    Args:
        session: An open Zenoh session (owned by the caller, closed after the link).
        session_name: Namespace of the keys (``telemap/<session_name>/...``).
        own_site: ``"local"`` or ``"remote"``: the site this process runs.
        peer_site: The other site.
        injection: What to inject on this process's **outgoing** messages (default: none).
        lockstep: None for real time; a :class:`~protocol.lockstep.Lockstep` (built with
            this link's injection) for the lockstep clock.
        on_peer_change: Called with True/False when the peer's liveliness token appears or
            disappears (on a Zenoh thread; keep it short).
        incarnation: This process's incarnation (default: drawn by
            :func:`~protocol.messages.new_incarnation`); read it as :attr:`incarnation`.

    Raises:
        ProtocolError: Bad site names or session name.
    """

    def __init__(
        self,
        session: zenoh.Session,
        session_name: str,
        own_site: str,
        peer_site: str,
        injection: InjectionConfig | None = None,
        lockstep: Lockstep | None = None,
        *,
        on_peer_change: PeerCallback | None = None,
        incarnation: int | None = None,
    ) -> None:
        validate_session_name(session_name)
        if injection is not None and not isinstance(injection, InjectionConfig):
            raise ProtocolError(
                "type", f"injection must be an InjectionConfig or None, got {injection!r}"
            )
        if lockstep is not None and not isinstance(lockstep, Lockstep):
            raise ProtocolError("type", f"lockstep must be a Lockstep or None, got {lockstep!r}")
        if own_site not in SITES or peer_site not in SITES or own_site == peer_site:
            raise ProtocolError(
                "value",
                f"a link joins the two sites {list(SITES)}, got own={own_site!r}, "
                f"peer={peer_site!r}",
            )
        self.session_name = session_name
        self.own_site = own_site
        self._own_literal: Site = "local" if own_site == "local" else "remote"
        self.peer_site = peer_site
        self.injection = injection if injection is not None else _IDENTITY
        self.lockstep = lockstep
        self.stats = LinkStats(own_site, peer_site)
        self._closed = False
        self._init_inbox(on_peer_change)
        self.incarnation = new_incarnation() if incarnation is None else int(incarnation)
        self._init_outbox()

        self._sender: DelayedSender | None = None
        if lockstep is None and not self.injection.is_identity:
            self._sender = DelayedSender(
                self.injection,
                lateness=self.stats.outgoing.lateness,
                lock=self.stats.lock,
                name=f"telemap-delay-{own_site}",
            )

        # Written by the one thread that puts (loop or delay thread), without the lock:
        # a Counter update and the snapshot's dict() copy are each atomic under the GIL.
        self._sent = self.stats.outgoing.sent
        self._direct = self._sender is None and lockstep is None
        self._declared: list[Any] = []
        try:
            self._state_pub = self._keep(
                session.declare_publisher(
                    state_key(session_name, own_site), **STATE_QOS.publisher_options()
                )
            )
            self._state_put = self._state_pub.put
            self._objects_pub = self._keep(
                session.declare_publisher(
                    objects_key(session_name, own_site), **OBJECTS_QOS.publisher_options()
                )
            )
            self._cmd_pub = self._keep(
                session.declare_publisher(
                    command_key(session_name, peer_site), **COMMAND_QOS.publisher_options()
                )
            )
            self._keep(self._cmd_pub.declare_matching_listener(self._on_matching))
            if self._cmd_pub.matching_status.matching:
                self._on_matching(self._cmd_pub.matching_status)
            if lockstep is None:
                self._keep(
                    session.declare_subscriber(state_key(session_name, peer_site), self._on_state)
                )
                self._keep(
                    session.declare_subscriber(
                        objects_key(session_name, peer_site), self._on_objects
                    )
                )
            else:
                self._frame_pub = self._keep(
                    session.declare_publisher(
                        lockstep_key(session_name, own_site), **LOCKSTEP_QOS.publisher_options()
                    )
                )
                self._keep(
                    session.declare_subscriber(
                        lockstep_key(session_name, peer_site), self._on_frame
                    )
                )
            self._keep(
                session.declare_subscriber(command_key(session_name, own_site), self._on_command)
            )
            liveliness = session.liveliness()
            self._keep(
                liveliness.declare_subscriber(
                    liveliness_key(session_name, peer_site), self._on_liveliness, history=True
                )
            )
            self._keep(liveliness.declare_token(liveliness_key(session_name, own_site)))
        except BaseException as exc:
            self.close()
            import zenoh

            if isinstance(exc, zenoh.ZError):
                raise ProtocolError(
                    "session", f"cannot declare the {own_site} link on this session: {exc}"
                ) from None
            raise

    def _keep(self, entity: Any) -> Any:
        self._declared.append(entity)
        return entity

    # ------------------------------------------------------------------ lockstep

    def wait_matched(self, timeout_s: float, stopped: Callable[[], bool] | None = None) -> bool:
        """Lockstep: block until the peer subscribes to this site's frames (start of tick 0).

        Both sites wait for their own publisher's match, so neither loses a frame and
        neither waits for the other to have started. Returns False on timeout or stop.
        """
        if self.lockstep is None:
            raise ProtocolError("value", "wait_matched: this link is not in lockstep")
        deadline = time.monotonic() + timeout_s
        while not self._frame_pub.matching_status.matching:
            if time.monotonic() > deadline or (stopped is not None and stopped()):
                return False
            time.sleep(0.001)
        with self.stats.lock:
            if not self.peer_alive:
                self.peer_alive = True
                self.stats.peer_appeared += 1
        self._peer_present.set()
        return True

    def end_tick(self, *, last: bool = False) -> None:
        """Lockstep: close this tick; publish the frame of the closed ticks when it is due."""
        ls = self.lockstep
        if ls is None:
            raise ProtocolError("value", "end_tick: this link is not in lockstep")
        if ls.close_tick() or last:
            self._frame_pub.put(ls.take_frame(self._own_literal, self.incarnation, last=last))

    def _flush_frame(self) -> None:
        ls = self.lockstep
        if ls is not None and ls.unsent:
            self._frame_pub.put(ls.take_frame(self._own_literal, self.incarnation))

    def await_tick(self, tick: int, stopped: Callable[[], bool] | None = None) -> bool:
        """Lockstep: wait until the peer's messages due by ``tick`` are known; deliver them.

        Returns False if ``stopped()`` became true first.

        Raises:
            ProtocolError: ``reason="lockstep_timeout"``: the peer's frame did not come.
        """
        ls = self.lockstep
        if ls is None:
            raise ProtocolError("value", "await_tick: this link is not in lockstep")
        return ls.await_tick(tick, self._deliver, stopped, self._flush_frame, self._resend_frames)

    def _resend_frames(self, frames: list[bytes]) -> None:
        for data in frames:
            self._frame_pub.put(data)

    # ---------------------------------------------------------------- lifecycle

    def snapshot(self) -> dict[str, Any]:
        """Statistics as plain data (see :meth:`LinkStats.snapshot`), plus the injection."""
        snap = self.stats.snapshot()
        snap["peer_alive"] = self.peer_alive
        snap["incarnation"] = self.incarnation
        snap["peer_incarnation"] = self._state_tracker.incarnation
        snap["unmatched_commands"] = len(self._unmatched)
        inj = self.injection
        snap["injection"] = {
            "delay_ms": inj.delay_s * 1e3,
            "jitter_ms": inj.jitter_s * 1e3,
            "jitter_dist": inj.jitter_dist,
            "loss": inj.loss,
            "outage_ms": inj.outage_s * 1e3,
            "outage_period_ms": inj.outage_period_s * 1e3,
            "seed": inj.seed,
        }
        if self._sender is not None:
            snap["pending"] = self._sender.pending()
        elif self.lockstep is not None:
            snap["lockstep"] = self.lockstep.snapshot()
        return snap

    def close(self) -> None:
        """Stop the delay thread, undeclare subscribers, publishers and the token.

        Idempotent. The session itself stays open (its owner closes it).
        """
        if self._closed:
            return
        if self.lockstep is not None and hasattr(self, "_frame_pub"):
            with contextlib.suppress(Exception):  # the session may be gone already
                self.end_tick(last=True)  # releases the peer; carries a farewell
                # keep the session open until the peer shows it has everything (its last
                # frame): closing at once lost the queued last frames, and the peer then
                # waited for them until its lockstep timeout
                self.lockstep.linger(LINGER_S, self._resend_frames)
        self._closed = True
        self._direct = False  # publish_* now goes through _send, which refuses
        if self._sender is not None:
            self._sender.close()
            with self.stats.lock:
                if self._sender.discarded:
                    self.stats.outgoing.dropped["shutdown"] += self._sender.discarded
        for entity in reversed(self._declared):
            with contextlib.suppress(Exception):  # already gone with a closed session
                entity.undeclare()
        self._declared.clear()

    def __enter__(self) -> Link:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
