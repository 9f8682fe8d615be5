"""msgpack codec of the protocol: ``encode(msg) -> bytes`` and ``decode(data) -> msg``.

The wire format is plain msgpack, readable by any msgpack client: each message is a map
from field name to value, with a ``"type"`` tag (``"ee_state"``, ``"object_set"``,
``"command"``) and a schema version ``"v"``; vectors are arrays of floats, a chart is the
array ``[n1, n2, c, d]``, a command kind is its string value. ``msgpack.unpackb(data)``
gives a ``dict``.

Why msgspec does the work: its typed decoder checks, in C and in one pass, the tag, every
field's type and every tuple's length, refuses unknown fields, and then runs the message's
own ``__post_init__`` (finite numbers, unit quaternions, ranges, schema version), the same
validation as the constructor. A state message round-trips in a few microseconds, and
:func:`decode` has a single, closed set of outcomes: a valid message or a
:class:`~protocol.errors.ProtocolError` with a ``reason``:

- ``too_large``: more than :data:`MAX_MESSAGE_BYTES`;
- ``malformed``: not msgpack, truncated, trailing bytes, nesting too deep;
- ``version``: a schema version this build does not speak;
- ``schema``: wrong type, missing or unknown field, wrong array length, unknown tag;
- the reasons of the message validation (``non_finite``, ``quaternion``, ``range``, ...).
"""

from __future__ import annotations

from typing import Any

import msgspec

from protocol.errors import ProtocolError
from protocol.messages import (
    _DECODING,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Command,
    EEState,
    Message,
    ObjectSet,
)

MAX_MESSAGE_BYTES = 64 * 1024
"""Largest accepted payload [bytes]: a full :class:`ObjectSet` is ~25 KiB, a state ~400 B."""

DECODE_REASONS: tuple[str, ...] = (
    "too_large",
    "malformed",
    "version",
    "schema",
    "non_finite",
    "quaternion",
    "range",
    "shape",
    "type",
    "value",
)
"""Every ``reason`` a :class:`ProtocolError` from :func:`decode` can carry."""

_ENCODER = msgspec.msgpack.Encoder()
_DECODER: msgspec.msgpack.Decoder[Message] = msgspec.msgpack.Decoder(EEState | ObjectSet | Command)


def encode(msg: Message) -> bytes:
    """Serialise a message to msgpack bytes.

    Args:
        msg: An :class:`EEState`, :class:`ObjectSet` or :class:`Command` (already valid,
            since messages validate themselves on construction).

    Returns:
        The msgpack payload, at most :data:`MAX_MESSAGE_BYTES` long.

    Raises:
        ProtocolError: ``msg`` is not a protocol message (reason ``"type"``).
    """
    if type(msg) not in MESSAGE_TYPES:
        raise ProtocolError(
            "type", f"encode: expected EEState, ObjectSet or Command, got {type(msg).__name__}"
        )
    return _ENCODER.encode(msg)


def decode(data: bytes | bytearray | memoryview) -> Message:
    """Parse and validate msgpack bytes into a message.

    Args:
        data: The received payload.

    Returns:
        A valid :class:`EEState`, :class:`ObjectSet` or :class:`Command`; every float in
        it is finite and every quaternion unit.

    Raises:
        ProtocolError: Whatever else the bytes are; ``reason`` says why (see the module
            docstring). No other exception escapes.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError("type", f"decode: expected bytes, got {type(data).__name__}")
    size = len(data)
    if size > MAX_MESSAGE_BYTES:
        raise ProtocolError(
            "too_large", f"decode: payload of {size} bytes exceeds {MAX_MESSAGE_BYTES} bytes"
        )
    flag = _DECODING
    flag.active = True
    try:
        return _DECODER.decode(data)
    except msgspec.ValidationError as exc:
        cause = exc.__cause__
        if isinstance(cause, ProtocolError):
            raise ProtocolError(cause.reason, f"decode: {cause}") from None
        version = _version_of(data)
        if version is not None and version != SCHEMA_VERSION:
            raise ProtocolError(
                "version",
                f"decode: unsupported schema version {version!r} "
                f"(this build speaks {SCHEMA_VERSION})",
            ) from None
        raise ProtocolError("schema", f"decode: {exc}") from None
    except Exception as exc:  # DecodeError, RecursionError, OverflowError, MemoryError, ...
        raise ProtocolError("malformed", f"decode: {type(exc).__name__}: {exc}") from None
    finally:
        flag.active = False


def _version_of(data: bytes | bytearray | memoryview) -> Any:
    """The ``v`` field of a payload that failed typed decoding, or None (error path only)."""
    try:
        raw = msgspec.msgpack.decode(data)
    except Exception:
        return None
    return raw.get("v") if isinstance(raw, dict) else None
