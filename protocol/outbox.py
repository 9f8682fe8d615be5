"""The sending half of a :class:`telemap.protocol.Link`: own state, objects, commands, echo.

:class:`Outbox` checks what the site hands it (a state or object set of this site, a
command) and routes each payload one of three ways, chosen when the link is built: with
no injection in real time it puts at once; with injected delay, jitter or loss it submits
to the link's :class:`~protocol.scheduler.DelayedSender` thread; in lockstep it offers the
payload to the tick's frame (:class:`~protocol.lockstep.Lockstep`, put by
:meth:`Link.end_tick <telemap.protocol.link.Link.end_tick>`). A payload the injection
drops is counted in the outgoing statistics with its reason. Commands go on through
:class:`~protocol.commands.CommandOutbox`, which keeps them until the peer is matched.
The publishers themselves are declared by the link (:mod:`telemap.protocol.link`, with
the threading model); :meth:`Outbox.echo` reads the newest accepted peer state from the
receiving half (:mod:`telemap.protocol.inbox`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from telemap.protocol.codec import _encode_checked, encode
from telemap.protocol.errors import ProtocolError
from telemap.protocol.lockstep import Lockstep
from telemap.protocol.messages import Command, EEState, ObjectSet
from telemap.protocol.scheduler import DelayedSender
from telemap.protocol.stats import LinkStats


class Outbox:
    """What a Link sends to its peer, and how (a Link's base; the Link declares the rest)."""

    own_site: str
    peer_site: str
    stats: LinkStats
    lockstep: Lockstep | None
    _closed: bool
    _direct: bool
    _sender: DelayedSender | None
    _sent: Any
    _state_pub: Any
    _state_put: Callable[[bytes], None]
    _objects_pub: Any
    _state_slot: tuple[EEState, int] | None
    _put_command: Callable[[bytes], None]

    def publish_state(self, msg: EEState) -> None:
        """Publish this site's state (latest-value QoS; injection applies).

        Raises:
            ProtocolError: ``msg`` is not an EEState of this site.
        """
        if type(msg) is not EEState or msg.site != self.own_site:
            raise ProtocolError(
                "wrong_site",
                f"publish_state: expected an EEState of site {self.own_site!r}, got {msg!r}",
            )
        if self._direct:  # identity injection: encode and put, nothing else
            self._state_put(_encode_checked(msg))  # msg is an EEState: checked above
            self._sent["state"] += 1
            return
        self._send(self._put_state, _encode_checked(msg), "state", reliable=False)

    def publish_objects(self, msg: ObjectSet) -> None:
        """Publish this site's object set (republish it periodically; injection applies).

        Raises:
            ProtocolError: ``msg`` is not an ObjectSet of this site.
        """
        if type(msg) is not ObjectSet or msg.site != self.own_site:
            raise ProtocolError(
                "wrong_site",
                f"publish_objects: expected an ObjectSet of site {self.own_site!r}, got {msg!r}",
            )
        self._send(self._put_objects, encode(msg), "objects", reliable=False)

    def send_command(self, cmd: Command) -> None:
        """Send a command to the peer (reliable, blocking; delayed but never lost).

        Raises:
            ProtocolError: ``cmd`` is not a Command.
        """
        if type(cmd) is not Command:
            raise ProtocolError("type", f"send_command: expected a Command, got {cmd!r}")
        self._send(self._put_command, encode(cmd), "cmd", reliable=True)

    def echo(self, now_ns: int | None = None) -> tuple[int, int]:
        """``(echo_stamp_ns, echo_age_ns)`` to put in the next outgoing :class:`EEState`.

        The stamp of the newest accepted peer state and how long ago it arrived [ns];
        ``(0, 0)`` before the first one.
        """
        slot = self._state_slot
        if slot is None:
            return 0, 0
        now = time.monotonic_ns() if now_ns is None else now_ns
        return slot[0].stamp_ns, max(0, now - slot[1])

    def _send(
        self, put: Callable[[bytes], None], payload: bytes, stream: str, *, reliable: bool
    ) -> None:
        if self._closed:
            raise ProtocolError("closed", f"link {self.own_site}->{self.peer_site} is closed")
        if self._sender is not None:
            due = self._sender.submit(put, payload, reliable=reliable)
            if due is None:
                self._count_drop(self._sender.last_drop_reason or "shutdown")
        elif self.lockstep is not None:
            ls = self.lockstep
            if ls.offer(stream, payload, reliable=reliable) is None:  # type: ignore[arg-type]
                self._count_drop(ls.injector.last_drop_reason or "shutdown")
            else:
                self._sent[stream] += 1
        else:
            put(payload)

    def _count_drop(self, reason: str) -> None:
        with self.stats.lock:
            self.stats.outgoing.dropped[reason] += 1

    def _put_state(self, payload: bytes) -> None:
        self._state_pub.put(payload)
        self._sent["state"] += 1

    def _put_objects(self, payload: bytes) -> None:
        self._objects_pub.put(payload)
        self._sent["objects"] += 1
