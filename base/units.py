"""Parsing of human-friendly quantities given on the command line and in config files.

Every parser raises :class:`~telemap.errors.ConfigError` with a one-line message that names
the bad value and shows an accepted form.
"""

from __future__ import annotations

import math
import re

from telemap.errors import ConfigError

_DURATION = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(ns|us|µs|ms|s|min)?\s*$")
_SCALE_S = {"ns": 1e-9, "us": 1e-6, "µs": 1e-6, "ms": 1e-3, "s": 1.0, "min": 60.0}


def parse_duration_s(
    text: str | float, *, default_unit: str = "s", name: str = "duration"
) -> float:
    """Parse a duration such as ``20ms``, ``0.02s``, ``1.5`` (in ``default_unit``) into [s].

    Args:
        text: The value; a number is taken in ``default_unit``.
        default_unit: Unit of a bare number, one of ns, us, ms, s, min.
        name: What the value is, for the error message.

    Returns:
        The duration in [s], finite and non-negative.
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value, unit = float(text), default_unit
    else:
        m = _DURATION.match(str(text))
        if m is None and _DURATION.match(str(text).strip().removeprefix("-")):
            raise ConfigError(f"{name}: {text!r} is negative; durations cannot be negative")
        if m is None:
            raise ConfigError(
                f"{name}: cannot read {text!r} as a duration (examples: 20ms, 0.02s, 500us)"
            )
        value, unit = float(m.group(1)), m.group(2) or default_unit
    if unit not in _SCALE_S:
        raise ConfigError(f"{name}: unknown unit {unit!r} (use one of {', '.join(_SCALE_S)})")
    seconds = value * _SCALE_S[unit]
    if not math.isfinite(seconds) or seconds < 0:
        raise ConfigError(f"{name}: {text!r} must be a finite, non-negative duration")
    return seconds


def format_duration(seconds: float) -> str:
    """A duration [s] for a message, in the unit that shows it best: ``1 µs``, ``50 ms``."""
    if not math.isfinite(seconds):
        return str(seconds)
    size = abs(seconds)
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6)):
        if size >= scale:
            return f"{seconds / scale:.4g} {unit}"
    return f"{seconds / 1e-9:.4g} ns" if size else "0 s"


def parse_fraction(text: str | float, *, name: str = "fraction") -> float:
    """Parse a probability such as ``0.1``, ``10%`` into a float in [0, 1]."""
    raw = str(text).strip()
    try:
        value = float(raw[:-1]) / 100.0 if raw.endswith("%") else float(raw)
    except ValueError:
        raise ConfigError(
            f"{name}: cannot read {text!r} as a fraction (examples: 0.1, 10%)"
        ) from None
    if not (0.0 <= value <= 1.0):
        raise ConfigError(f"{name}: {text!r} is outside [0, 1] (examples: 0.1, 10%)")
    return value


_LENGTH_SCALE_M = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}


def parse_length_m(text: str, *, name: str = "length") -> float:
    """Parse a length such as ``5cm``, ``50mm``, ``0.05`` (a bare number is in metres) into [m].

    Args:
        text: The value.
        name: What the value is, for the error message.

    Returns:
        The length in [m], finite.
    """
    raw = text.strip()
    for unit in ("mm", "cm", "m"):
        if raw.endswith(unit):
            number, scale = raw[: -len(unit)], _LENGTH_SCALE_M[unit]
            break
    else:
        number, scale = raw, 1.0
    try:
        value = float(number) * scale
    except ValueError:
        raise ConfigError(f"{name}: cannot read {text!r} as a length (e.g. 5cm, 0.05)") from None
    if not math.isfinite(value):
        raise ConfigError(f"{name}: {text!r} is not finite")
    return value
