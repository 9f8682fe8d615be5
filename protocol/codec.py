"""msgpack codec of the protocol: ``encode(msg) -> bytes`` and ``decode(data) -> msg``.

The wire format is plain msgpack, readable by any msgpack client: each message is a map
from field name to value, with a ``"type"`` tag (``"ee_state"``, ``"object_set"``,
``"command"``) and a schema version ``"v"``; vectors are arrays of floats, a chart is the
array ``[n1, n2, c, d]``, a command kind is its string value. ``msgpack.unpackb(data)``
gives a ``dict``.

Why msgspec does the work: its typed decoder checks, in C and in one pass, the tag, every
field's type and every tuple's length, refuses unknown fields, and then runs the message's
own ``__post_init__`` (finite numbers, unit quaternions, ranges, schema version): the one
validation of that message, the same that every constructor runs (see
:mod:`telemap.protocol.messages`).

One typed decoder per stream: :func:`decode_state`, :func:`decode_objects` and
:func:`decode_command` each accept their own message only (a valid message of another
type is refused with reason ``wrong_type``), so the 1 kHz state callback pays for one
type; :func:`decode` accepts any of the three (for tools and tests). On a refusal they all
give the same reason, decided in one place (:func:`_refusal`, error path only).

A state message round-trips in a few microseconds, and
:func:`decode` has a single, closed set of outcomes: a valid message or a
:class:`~protocol.errors.ProtocolError` with a ``reason``:

- ``too_large``: more than :data:`MAX_MESSAGE_BYTES`;
- ``malformed``: not msgpack, truncated, trailing bytes, nesting too deep;
- ``version``: a schema version this build does not speak;
- ``schema``: wrong type, missing or unknown field, wrong array length, unknown tag;
- the reasons of the message validation (``non_finite``, ``quaternion``, ``range``, ...);
- ``wrong_type`` (the per-stream decoders only): a valid message of another type.
"""

from __future__ import annotations

from typing import Any

import msgspec

from telemap.protocol.errors import ProtocolError
from telemap.protocol.messages import (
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
    "wrong_type",
)
"""Every ``reason`` a :class:`ProtocolError` from the decoders can carry."""

_ENCODER = msgspec.msgpack.Encoder()
_encode_checked = _ENCODER.encode
""":func:`encode` without its type check, for callers that have just checked the type."""
_DECODER: msgspec.msgpack.Decoder[Message] = msgspec.msgpack.Decoder(EEState | ObjectSet | Command)
_STATE_DECODER = msgspec.msgpack.Decoder(EEState)
_OBJECTS_DECODER = msgspec.msgpack.Decoder(ObjectSet)
_COMMAND_DECODER = msgspec.msgpack.Decoder(Command)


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
    """Parse and validate msgpack bytes into a message of any type.

    Args:
        data: The received payload.

    Returns:
        A valid :class:`EEState`, :class:`ObjectSet` or :class:`Command`; every float in
        it is finite and every quaternion unit.

    Raises:
        ProtocolError: Whatever else the bytes are; ``reason`` says why (see the module
            docstring). No other exception escapes.
    """
    return _decode_with(_DECODER, data)


def decode_state(data: bytes | bytearray | memoryview) -> EEState:
    """Parse and validate a payload of the state stream: an :class:`EEState` only.

    Raises:
        ProtocolError: As :func:`decode`, or ``"wrong_type"`` for a valid message of
            another type.
    """
    return _decode_with(_STATE_DECODER, data)


def decode_objects(data: bytes | bytearray | memoryview) -> ObjectSet:
    """Parse and validate a payload of the objects stream: an :class:`ObjectSet` only.

    Raises:
        ProtocolError: As :func:`decode_state`.
    """
    return _decode_with(_OBJECTS_DECODER, data)


def decode_command(data: bytes | bytearray | memoryview) -> Command:
    """Parse and validate a payload of the command stream: a :class:`Command` only.

    Raises:
        ProtocolError: As :func:`decode_state`.
    """
    return _decode_with(_COMMAND_DECODER, data)


def _decode_with(
    decoder: msgspec.msgpack.Decoder[Any], data: bytes | bytearray | memoryview
) -> Any:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError("type", f"decode: expected bytes, got {type(data).__name__}")
    size = len(data)
    if size > MAX_MESSAGE_BYTES:
        raise ProtocolError(
            "too_large", f"decode: payload of {size} bytes exceeds {MAX_MESSAGE_BYTES} bytes"
        )
    try:
        return decoder.decode(data)
    except Exception as exc:
        raise _refusal(decoder, data, exc) from None


def _refusal(
    decoder: msgspec.msgpack.Decoder[Any], data: bytes | bytearray | memoryview, exc: Exception
) -> ProtocolError:
    """Error path only: the :class:`ProtocolError` that says why ``decoder`` refused ``data``."""
    if not isinstance(exc, msgspec.ValidationError):
        # DecodeError, RecursionError, OverflowError, MemoryError, ...
        return ProtocolError("malformed", f"decode: {type(exc).__name__}: {exc}")
    cause = exc.__cause__
    if isinstance(cause, ProtocolError):  # raised by the message's __post_init__
        return ProtocolError(cause.reason, f"decode: {cause}")
    raw = _raw(data)
    version = raw.get("v") if isinstance(raw, dict) else None
    if type(version) is int and version != SCHEMA_VERSION:  # a bool "v" is a schema error
        return ProtocolError(
            "version",
            f"decode: unsupported schema version {version!r} (this build speaks {SCHEMA_VERSION})",
        )
    if decoder is not _DECODER:
        # A per-stream decoder: a valid message of another type is "wrong_type"; any
        # other payload gets the reason the general decoder gives it.
        try:
            other = _DECODER.decode(data)
        except Exception as general:
            return _refusal(_DECODER, data, general)
        return ProtocolError(
            "wrong_type", f"decode: a {type(other).__name__} on the wrong stream: {exc}"
        )
    return ProtocolError("schema", f"decode: {exc}")


def _raw(data: bytes | bytearray | memoryview) -> Any:
    """The payload decoded without a schema, or None (error path only)."""
    try:
        return msgspec.msgpack.decode(data)
    except Exception:
        return None
