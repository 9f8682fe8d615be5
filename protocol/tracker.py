"""Which messages of one sender's stream are accepted: the incarnation and sequence rule.

One :class:`SequenceTracker` per stream and sender (the peer's states, its object sets,
each sender's commands), owned by :class:`telemap.protocol.Link`; nothing else keeps a
sequence number, so there is one rule and one place that forgets it.

The rule (no single message may put a receiver into a lasting state):

1. Sequence numbers are ordered **within** an incarnation (the sender process's random id,
   :func:`telemap.protocol.messages.new_incarnation`). In the current incarnation a
   message is accepted when ``last < seq <= last + max_jump``; ``seq == last`` is a
   ``duplicate`` and ``seq < last`` is ``out_of_order``.
2. A message that would move the stream somewhere new, a jump beyond ``max_jump`` or an
   incarnation other than the current one, is not accepted on its own word: it becomes
   the **candidate**, and is dropped (reason ``seq_jump`` or ``incarnation``). The
   candidate is adopted only when ``confirm`` messages in a row continue it (same
   incarnation, each within ``max_jump`` of the one before) with no accepted message of
   the current stream in between; any accepted message of the current stream discards
   it. So a forged state 10⁶ ahead is one counted drop and the genuine stream goes on,
   while a genuine jump (an outage longer than ``max_jump`` messages) or a restarted
   sender whose old incarnation fell silent is followed after ``confirm`` messages.
3. An unbound tracker (the first message ever, or after :meth:`SequenceTracker.reset`)
   adopts the first valid message at once. The link resets the peer's trackers when the
   peer's liveliness token disappears: an incarnation change with the peer's liveliness
   is immediate, one without it needs the confirmation of rule 2.
4. ``rebind_freely``: streams whose senders come and go without liveliness (commands from
   operator tools) adopt a new incarnation at once; rule 2's jump check still applies
   within an incarnation.
"""

from __future__ import annotations

MAX_SEQ_JUMP = 1000
"""Largest accepted step of a sequence number within an incarnation (1 s of states)."""
CONFIRMATIONS = 3
"""Messages in a row that adopt a candidate (the candidate itself counts)."""


class SequenceTracker:
    """The acceptance rule of one stream from one sender (see the module docstring).

    Args:
        max_jump: Largest step of ``seq`` accepted outright.
        confirm: Consecutive messages that adopt a candidate.
        rebind_freely: Adopt a new incarnation at once (senders without liveliness).
    """

    __slots__ = (
        "_cand_inc",
        "_cand_n",
        "_cand_seq",
        "adopted",
        "confirm",
        "incarnation",
        "last_seq",
        "max_jump",
        "rebind_freely",
    )

    def __init__(
        self,
        *,
        max_jump: int = MAX_SEQ_JUMP,
        confirm: int = CONFIRMATIONS,
        rebind_freely: bool = False,
    ) -> None:
        self.incarnation: int | None = None
        self.last_seq = -1
        self.max_jump = max_jump
        self.confirm = confirm
        self.rebind_freely = rebind_freely
        self.adopted = 0
        """Candidates adopted (genuine jumps and restarts seen without liveliness)."""
        self._cand_inc: int | None = None
        self._cand_seq = -1
        self._cand_n = 0

    def reset(self) -> None:
        """Forget the stream (the sender's liveliness went away): the next message binds."""
        self.incarnation = None
        self.last_seq = -1
        self._cand_inc = None

    def check(self, incarnation: int, seq: int) -> str | None:
        """None when the message is accepted; otherwise the reason it is dropped."""
        if incarnation == self.incarnation:
            last = self.last_seq
            if seq <= last:
                return "duplicate" if seq == last else "out_of_order"
            if seq - last <= self.max_jump:
                self.last_seq = seq
                self._cand_inc = None  # the current stream is alive: no candidate
                return None
            return self._candidate(incarnation, seq, "seq_jump")
        if self.incarnation is None or self.rebind_freely:
            self._bind(incarnation, seq)
            return None
        return self._candidate(incarnation, seq, "incarnation")

    def _candidate(self, incarnation: int, seq: int, reason: str) -> str | None:
        if incarnation == self._cand_inc and self._cand_seq < seq <= self._cand_seq + self.max_jump:
            self._cand_n += 1
        else:
            self._cand_inc, self._cand_n = incarnation, 1
        self._cand_seq = seq
        if self._cand_n >= self.confirm:
            self.adopted += 1
            self._bind(incarnation, seq)
            return None
        return reason

    def _bind(self, incarnation: int, seq: int) -> None:
        self.incarnation = incarnation
        self.last_seq = seq
        self._cand_inc = None
