"""The receiving half of a :class:`telemap.protocol.Link`: mailboxes, trackers, callbacks.

:class:`Inbox` holds what the peer sent and this process accepted, and the Zenoh callbacks
that fill it (see :mod:`telemap.protocol.link` for the threading model): a one-slot
mailbox for the newest state and the newest object set (an immutable
``(message, receive_ns)`` tuple swapped atomically), a bounded queue of commands, one
:class:`~protocol.tracker.SequenceTracker` per stream and sender, and the peer's
liveliness. The real-time callbacks and the lockstep delivery
(:meth:`Inbox._deliver`, by tick) share one receive path per stream, so both count and
refuse the same way.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

from telemap.protocol.codec import decode_command, decode_objects, decode_state
from telemap.protocol.errors import ProtocolError
from telemap.protocol.lockstep import Lockstep, decode_frame
from telemap.protocol.messages import Command, EEState, ObjectSet
from telemap.protocol.stats import LinkStats
from telemap.protocol.tracker import SequenceTracker

if TYPE_CHECKING:
    import zenoh

PeerCallback = Callable[[bool], object]
MAX_PENDING_COMMANDS = 1024
"""Commands kept until :meth:`Inbox.drain_commands`; beyond, the oldest is dropped and counted."""
_monotonic_ns = time.monotonic_ns


class Inbox:
    """The peer's accepted messages and the callbacks that accept them (a Link's base)."""

    stats: LinkStats
    peer_site: str
    lockstep: Lockstep | None

    def _init_inbox(self, on_peer_change: PeerCallback | None) -> None:
        """Empty mailboxes, fresh trackers, the peer not seen (``stats`` set before)."""
        self._incoming = self.stats.incoming  # shortcut for the hot callback
        self._on_peer_change = on_peer_change
        self._state_slot: tuple[EEState, int] | None = None
        self._objects_slot: tuple[ObjectSet, int] | None = None
        self._commands: deque[Command] = deque(maxlen=MAX_PENDING_COMMANDS)
        self._state_tracker = SequenceTracker()  # only the state callback checks it
        self._objects_tracker = SequenceTracker()
        self._cmd_trackers = {  # per sender; operator tools come and go without liveliness
            "local": SequenceTracker(),
            "remote": SequenceTracker(),
            "operator": SequenceTracker(rebind_freely=True),
        }
        self._peer_present = threading.Event()
        self.peer_alive = False

    def latest_state(self) -> tuple[EEState, int] | None:
        """The newest valid peer state and its receive time (monotonic [ns]), or None."""
        return self._state_slot

    def latest_objects(self) -> tuple[ObjectSet, int] | None:
        """The newest valid peer object set and its receive time (monotonic [ns]), or None."""
        return self._objects_slot

    def drain_commands(self) -> list[Command]:
        """Every command received since the last call, oldest first."""
        out: list[Command] = []
        q = self._commands
        while q:
            out.append(q.popleft())
        return out

    def wait_for_peer(self, timeout_s: float) -> bool:
        """Block until the peer's liveliness token is seen (or ``timeout_s`` [s] passes)."""
        return self._peer_present.wait(timeout_s)

    def reset_peer(self) -> None:
        """Forget the peer's incarnation and sequence numbers (its next message binds)."""
        with self.stats.lock:
            self._state_tracker.reset()
            self._objects_tracker.reset()
            self._cmd_trackers[self.peer_site].reset()

    def _deliver(self, stream: str, payload: bytes, receive_ns: int) -> None:
        if stream == "state":
            self._receive_state(payload, receive_ns)
        elif stream == "objects":
            self._receive_objects(payload, receive_ns)
        else:
            self._receive_command(payload)

    def _on_frame(self, sample: zenoh.Sample) -> None:
        try:
            frame = decode_frame(sample.payload.to_bytes())
        except ProtocolError as exc:
            self._count_incoming_drop(exc.reason)
            return
        if frame.site != self.peer_site:
            self._count_incoming_drop("wrong_site")
            return
        assert self.lockstep is not None
        reason = self.lockstep.on_frame(frame)
        if reason is not None:
            self._count_incoming_drop(reason)

    def _accept(self, stream: str, tracker: SequenceTracker, incarnation: int, seq: int) -> bool:
        """The tracker's rule under ``stats.lock``: count what it refuses, and why."""
        reason = tracker.check(incarnation, seq)
        if reason is not None:
            self.stats.incoming.dropped[reason] += 1
            return False
        self.stats.incoming.received[stream] += 1
        return True

    def _on_state(self, sample: zenoh.Sample) -> None:
        """The hot callback (1 kHz): decode, check, swap the mailbox, then the statistics."""
        self._receive_state(sample.payload.to_bytes(), _monotonic_ns())

    def _receive_state(self, payload: bytes, now: int) -> None:
        try:
            msg = decode_state(payload)
        except ProtocolError as exc:  # malformed, invalid, or not a state: counted
            self._count_incoming_drop(exc.reason)
            return
        if msg.site != self.peer_site:
            self._count_incoming_drop("wrong_site")
            return
        # No lock from here on: this callback is the only writer of the state sequence,
        # the mailbox and the state statistics (Zenoh runs one subscriber's callbacks one
        # at a time, on that subscriber's own thread), and each of its stores is atomic
        # under the GIL. Drops share a Counter with the other callbacks: under the lock.
        reason = self._state_tracker.check(msg.incarnation, msg.seq)
        if reason is not None:
            self._count_incoming_drop(reason)
            return
        self._state_slot = (msg, now)
        self._incoming.record_state(now, msg.stamp_ns, msg.echo_stamp_ns, msg.echo_age_ns)

    def _count_incoming_drop(self, reason: str) -> None:
        with self.stats.lock:
            self.stats.incoming.dropped[reason] += 1

    def _on_objects(self, sample: zenoh.Sample) -> None:
        self._receive_objects(sample.payload.to_bytes(), time.monotonic_ns())

    def _receive_objects(self, payload: bytes, now: int) -> None:
        try:
            msg = decode_objects(payload)
        except ProtocolError as exc:
            self._count_incoming_drop(exc.reason)
            return
        with self.stats.lock:
            if msg.site != self.peer_site:
                self.stats.incoming.dropped["wrong_site"] += 1
                return
            if not self._accept("objects", self._objects_tracker, msg.incarnation, msg.seq):
                return
            self._objects_slot = (msg, now)

    def _on_command(self, sample: zenoh.Sample) -> None:
        self._receive_command(sample.payload.to_bytes())

    def _receive_command(self, payload: bytes) -> None:
        try:
            msg = decode_command(payload)
        except ProtocolError as exc:
            self._count_incoming_drop(exc.reason)
            return
        with self.stats.lock:
            tracker = self._cmd_trackers[msg.site]
            if not self._accept("cmd", tracker, msg.incarnation, msg.seq):
                return
            if len(self._commands) == self._commands.maxlen:  # nobody drains: oldest goes
                self.stats.incoming.dropped["cmd_overflow"] += 1
        self._commands.append(msg)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        import zenoh

        alive = sample.kind == zenoh.SampleKind.PUT
        if self.lockstep is not None:
            return  # the lockstep decides (wait_matched, frames, its timeout): not timing
        with self.stats.lock:
            if alive == self.peer_alive:
                return
            self.peer_alive = alive
            if alive:
                self.stats.peer_appeared += 1
            else:
                self.stats.peer_disappeared += 1
                self._state_tracker.reset()
                self._objects_tracker.reset()
                self._cmd_trackers[self.peer_site].reset()
        if alive:
            self._peer_present.set()
        else:
            self._peer_present.clear()
        callback = self._on_peer_change
        if callback is not None:
            with contextlib.suppress(Exception):  # must not kill Zenoh's thread
                callback(alive)
