"""msgpack codec of the protocol: ``encode(msg) -> bytes`` and ``decode(data) -> msg``.

The wire format is plain msgpack, readable by any msgpack client: each message is a map
from field name to value, with a ``"type"`` tag (``"ee_state"``, ``"object_set"``,
``"command"``) and a schema version ``"v"``; vectors are arrays of floats, a chart is the
array ``[n1, n2, c, d]``, a command kind is its string value. ``msgpack.unpackb(data)``
gives a ``dict``.

Why msgspec does the work: its typed decoder checks, in C and in one pass, the tag, every
field's type and every tuple's length, refuses unknown fields, and then runs the message's
own ``__post_init__`` (finite numbers, unit quaternions, ranges, schema version), the same
validation as the constructor. For :class:`EEState`, the 1 kHz message, the finiteness,
ranges and version are ``msgspec.Meta`` constraints checked in C during that pass and
``__post_init__`` is left with the quaternion (see :mod:`telemap.protocol.messages`); when a
constraint fails, :func:`decode` rebuilds the state through its constructor (error path
only) to report ``non_finite`` or ``range`` rather than ``schema``.

The state fast path: when ``protocol/_native.c`` is built (:mod:`telemap.protocol.native`),
:func:`decode` first hands the payload to its ``decode_state``, which parses the one layout
:func:`encode` writes for an :class:`EEState` (the tag, then every field in declaration
order, floats as float64), checks every value as the constraints above would and builds
the state through its constructor. Anything else (another writer's key order, float32,
omitted defaults, any invalid value, trailing bytes) makes it return None, and the general
decoder then accepts the payload or refuses it with its reason: the fast path decides
nothing on its own (``tests/test_protocol_native.py`` checks it against msgspec on valid,
mutated and foreign payloads). It halves the cost of the 1 kHz message, most of which is
building the Python objects.

A state message round-trips in a few microseconds, and
:func:`decode` has a single, closed set of outcomes: a valid message or a
:class:`~protocol.errors.ProtocolError` with a ``reason``:

- ``too_large``: more than :data:`MAX_MESSAGE_BYTES`;
- ``malformed``: not msgpack, truncated, trailing bytes, nesting too deep;
- ``version``: a schema version this build does not speak;
- ``schema``: wrong type, missing or unknown field, wrong array length, unknown tag;
- the reasons of the message validation (``non_finite``, ``quaternion``, ``range``, ...).
"""

from __future__ import annotations

from collections.abc import Callable
from threading import get_ident
from typing import Any

import msgspec

from telemap.protocol.errors import ProtocolError
from telemap.protocol.messages import (
    _DECODING,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Command,
    EEState,
    Message,
    ObjectSet,
)
from telemap.protocol.native import ext as _ext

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
_encode_checked = _ENCODER.encode
""":func:`encode` without its type check, for callers that have just checked the type."""
_DECODER: msgspec.msgpack.Decoder[Message] = msgspec.msgpack.Decoder(EEState | ObjectSet | Command)
_decode_state: Callable[[bytes | bytearray | memoryview], EEState | None] | None = (
    None if _ext is None else _ext.decode_state
)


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
    if _decode_state is not None:
        # The layout this package writes for an EEState, parsed and checked in C; None
        # for anything else, which the general decoder below accepts or refuses.
        try:
            msg = _decode_state(data)
        except Exception:  # only out of memory: the general decoder decides and reports
            msg = None
        if msg is not None:
            return msg
    flag = _DECODING
    flag[0] = get_ident()
    try:
        return _DECODER.decode(data)
    except msgspec.ValidationError as exc:
        flag[0] = 0
        cause = exc.__cause__
        if isinstance(cause, ProtocolError):
            raise ProtocolError(cause.reason, f"decode: {cause}") from None
        raw = _raw(data)
        version = raw.get("v") if isinstance(raw, dict) else None
        if version is not None and version != SCHEMA_VERSION:
            raise ProtocolError(
                "version",
                f"decode: unsupported schema version {version!r} "
                f"(this build speaks {SCHEMA_VERSION})",
            ) from None
        reason = _value_reason(raw)
        if reason is not None:
            raise ProtocolError(reason, f"decode: {exc}") from None
        raise ProtocolError("schema", f"decode: {exc}") from None
    except Exception as exc:  # DecodeError, RecursionError, OverflowError, MemoryError, ...
        raise ProtocolError("malformed", f"decode: {type(exc).__name__}: {exc}") from None
    finally:
        flag[0] = 0


def _raw(data: bytes | bytearray | memoryview) -> Any:
    """The payload decoded without a schema, or None (error path only)."""
    try:
        return msgspec.msgpack.decode(data)
    except Exception:
        return None


_VALUE_REASONS = ("non_finite", "range")


def _value_reason(raw: Any) -> str | None:
    """Error path only: ``"non_finite"`` or ``"range"`` when that is why a state failed.

    The typed decoder checks an :class:`EEState`'s finiteness and ranges in C (the
    constraints of its annotations) and reports them as plain validation errors; building
    the state from the raw map through its constructor names the value at fault. Any
    other outcome (a type error, or nothing found) leaves the reason at ``"schema"``.
    """
    if not isinstance(raw, dict) or raw.get("type") != "ee_state":
        return None
    try:
        EEState(**{k: v for k, v in raw.items() if k != "type"})
    except ProtocolError as exc:
        return exc.reason if exc.reason in _VALUE_REASONS else None
    except Exception:
        return None
    return None
