"""Commands to the peer: reliable from the start, and a one-off sender for tools.

Commands are reliable from the start: a command sent while no subscriber of the peer's
command key is matched (the peer not up yet, or its declaration not yet propagated) is
kept, in order, and put as soon as Zenoh reports a match (the publisher's matching
listener); beyond :data:`MAX_UNMATCHED_COMMANDS` the oldest is dropped and counted
(``cmd_unmatched_overflow``).

:func:`publish_command` sends one command from a process that is not a site (the demo,
an operator tool).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from telemap.protocol.codec import encode
from telemap.protocol.errors import ProtocolError
from telemap.protocol.keys import COMMAND_QOS, command_key
from telemap.protocol.messages import Command

if TYPE_CHECKING:
    import zenoh

__all__ = ["MAX_UNMATCHED_COMMANDS", "CommandOutbox", "publish_command"]

MAX_UNMATCHED_COMMANDS = 4096
"""Commands kept for the peer while no subscriber of its command key is matched."""


class CommandOutbox:
    """The commands a Link keeps for its peer until Zenoh reports a matching subscriber."""

    _cmd_pub: Any
    _closed: bool
    _sent: Any
    _count_drop: Callable[[str], None]

    def _init_outbox(self) -> None:
        self._cmd_lock = threading.Lock()
        self._cmd_matched = False
        self._unmatched: deque[bytes] = deque()

    def _put_command(self, payload: bytes) -> None:
        with self._cmd_lock:
            if not self._cmd_matched or self._unmatched:
                if len(self._unmatched) >= MAX_UNMATCHED_COMMANDS:
                    self._unmatched.popleft()
                    self._count_drop("cmd_unmatched_overflow")
                self._unmatched.append(payload)
                return
            self._cmd_pub.put(payload)
            self._sent["cmd"] += 1

    def _on_matching(self, status: Any) -> None:
        """Zenoh's matching listener of the command publisher: put what waited for a match."""
        with self._cmd_lock:
            self._cmd_matched = bool(status.matching)
            while self._cmd_matched and self._unmatched and not self._closed:
                with contextlib.suppress(Exception):  # must not kill Zenoh's thread
                    self._cmd_pub.put(self._unmatched[0])
                    self._sent["cmd"] += 1
                self._unmatched.popleft()

    @property
    def unmatched_commands(self) -> int:
        """Commands waiting for a matching subscriber of the peer's command key."""
        return len(self._unmatched)


def publish_command(
    session: zenoh.Session,
    session_name: str,
    target_site: str,
    cmd: Command,
    *,
    match_timeout_s: float = 2.0,
) -> bool:
    """Send one command to ``target_site`` from a tool that is not a site (e.g. the demo).

    Uses the command QoS (reliable, blocking); declares and undeclares a publisher, so
    it is for occasional use, not for a loop. A fresh publisher has no matched subscriber
    yet, and what it puts before the match is lost: it waits up to ``match_timeout_s``
    [s] for one, then puts anyway. Returns whether a subscriber was matched.
    """
    if type(cmd) is not Command:
        raise ProtocolError("type", f"publish_command: expected a Command, got {cmd!r}")
    pub = session.declare_publisher(
        command_key(session_name, target_site), **COMMAND_QOS.publisher_options()
    )
    try:
        deadline = time.monotonic() + match_timeout_s
        # zenoh 1.10's stub types matching_status as bool; at run time it is a MatchingStatus
        while not (matched := pub.matching_status.matching) and time.monotonic() < deadline:  # type: ignore[attr-defined]
            time.sleep(0.005)
        pub.put(encode(cmd))
        return matched
    finally:
        pub.undeclare()
