"""The checks of one field's value, shared by the messages' validation (its slow paths).

Each returns the value converted to its stored type (a tuple of Python floats, an int, a
bool) or raises :class:`ProtocolError` whose ``reason`` says what is wrong (``"type"``,
``"shape"``, ``"non_finite"``, ``"range"``, ``"value"``) and whose message names the field
(``owner.name``) and the value. The messages' own fast branches, for well-formed values,
live in :mod:`telemap.protocol.messages`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from telemap.protocol.errors import ProtocolError

MAX_INT = 2**63 - 1
"""Largest sequence number or stamp (int64 on the wire)."""


def fail(reason: str, message: str) -> ProtocolError:
    """The :class:`ProtocolError` to raise, with its ``reason`` and message."""
    return ProtocolError(reason, message)


def as_vector(owner: str, name: str, value: Any, n: int) -> tuple[float, ...]:
    """Return ``value`` as a tuple of ``n`` finite Python floats, or raise ProtocolError."""
    if type(value) is not tuple or len(value) != n or not all(type(v) is float for v in value):
        if isinstance(value, np.ndarray):
            if value.shape != (n,) or value.dtype.kind not in "fiu":
                raise fail(
                    "shape",
                    f"{owner}.{name} must be {n} numbers, got an array of shape "
                    f"{value.shape} and dtype {value.dtype}",
                )
            value = tuple(float(v) for v in value.tolist())
        elif isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            raise fail("type", f"{owner}.{name} must be {n} numbers, got {value!r}")
        elif len(value) != n:
            raise fail("shape", f"{owner}.{name} must be {n} numbers, got {len(value)}: {value!r}")
        else:
            value = tuple(as_real(owner, name, v) for v in value)
    if not all(map(math.isfinite, value)):
        raise fail("non_finite", f"{owner}.{name} must be finite, got {value!r}")
    return value


def as_real(owner: str, name: str, value: Any) -> float:
    """``value`` (a real number, not a bool) as a Python float; finiteness unchecked."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise fail("type", f"{owner}.{name} must hold numbers, got {value!r}")
    return float(value)


def as_scalar(owner: str, name: str, value: Any, *, minimum: float | None = None) -> float:
    """``value`` as a finite Python float, at least ``minimum`` when given."""
    if type(value) is not float:
        value = as_real(owner, name, value)
    if not math.isfinite(value):
        raise fail("non_finite", f"{owner}.{name} must be finite, got {value!r}")
    if minimum is not None and value < minimum:
        raise fail("range", f"{owner}.{name} must be >= {minimum}, got {value!r}")
    return value


def as_integer(owner: str, name: str, value: Any, *, minimum: int = 0) -> int:
    """``value`` (an integer, not a bool) as a Python int in [``minimum``, 2**63-1]."""
    if type(value) is not int:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise fail("type", f"{owner}.{name} must be an integer, got {value!r}")
        value = int(value)
    if not (minimum <= value <= MAX_INT):
        raise fail("range", f"{owner}.{name} must be in [{minimum}, 2**63-1], got {value!r}")
    return value


def as_flag(owner: str, name: str, value: Any) -> bool:
    """``value`` (a bool or numpy bool) as a Python bool."""
    if type(value) is bool:
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    raise fail("type", f"{owner}.{name} must be a bool, got {value!r}")


def check_choice(owner: str, name: str, value: Any, allowed: Sequence[str]) -> None:
    """Refuse ``value`` unless it is one of the strings ``allowed`` (reason ``"value"``)."""
    if value not in allowed or type(value) is not str:
        raise fail("value", f"{owner}.{name} must be one of {list(allowed)}, got {value!r}")


def as_rows(owner: str, name: str, value: Any, n: int, width: int) -> tuple[tuple[float, ...], ...]:
    """``value`` (an (n, width) array or n sequences) as n tuples of ``width`` finite floats."""
    if isinstance(value, np.ndarray):
        if value.shape != (n, width):
            raise fail(
                "shape",
                f"{owner}.{name} must have shape ({n}, {width}), got {value.shape}",
            )
        value = list(value)
    elif isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise fail("type", f"{owner}.{name} must be {n} rows of {width} numbers, got {value!r}")
    if len(value) != n:
        raise fail("shape", f"{owner}.{name} must have {n} rows (one per id), got {len(value)}")
    return tuple(as_vector(owner, f"{name}[{k}]", row, width) for k, row in enumerate(value))
