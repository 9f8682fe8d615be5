"""The protocol's exception: every bad message, key, endpoint or injection setting raises it.

A :class:`ProtocolError` carries a short machine-readable ``reason`` (``"non_finite"``,
``"quaternion"``, ``"version"``, ``"too_large"``, ...) so receivers can count dropped
messages by reason, and a human-readable message that names the field and the value.
"""

from __future__ import annotations

from telemap.errors import TelemapError


class ProtocolError(TelemapError, ValueError):
    """A message, key expression, session or injection setting is invalid.

    Attributes:
        reason: Short snake_case category of the problem, used as a counter key by
            :class:`telemap.protocol.stats.LinkStats` (e.g. ``"non_finite"``, ``"schema"``).
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason
