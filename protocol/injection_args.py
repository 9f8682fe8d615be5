"""The command-line options of latency injection, and the strings they take.

``--latency --jitter --jitter-dist --loss --outage --injection-seed --reorder`` (with an
optional prefix, ``--l2r-latency``, for a launcher that sets both directions), read into
a validated :class:`~telemap.protocol.injection.InjectionConfig`. Durations take units
(``20ms``, ``0.02s``; bare numbers are seconds), fractions a percent sign (``10%``).
:meth:`InjectionConfig.to_cli_args` writes a config back as these options.
"""

from __future__ import annotations

import argparse
import re

from telemap.protocol.errors import ProtocolError
from telemap.protocol.injection import JITTER_DISTS, InjectionConfig


def injection_config_from_strings(
    *,
    latency: str = "0",
    jitter: str = "0",
    jitter_dist: str = "uniform",
    loss: str = "0",
    outage: str = "none",
    seed: int = 0,
    keep_order: bool = True,
) -> InjectionConfig:
    """An :class:`InjectionConfig` from command-line strings.

    E.g. ``latency="20ms", loss="10%", outage="200ms/5s"``; bare numbers are seconds.

    Raises:
        ProtocolError: A string cannot be read; the message names it and an example.
    """
    from telemap.errors import ConfigError
    from telemap.units import parse_duration_s, parse_fraction

    try:
        delay_s = parse_duration_s(latency, name="--latency")
        jitter_s = parse_duration_s(jitter, name="--jitter")
        loss_p = parse_fraction(loss, name="--loss")
    except ConfigError as exc:
        raise ProtocolError("value", str(exc)) from None
    outage_s, period_s = parse_outage(outage)
    return InjectionConfig(
        delay_s=delay_s,
        jitter_s=jitter_s,
        jitter_dist=jitter_dist,  # type: ignore[arg-type]  # validated in __post_init__
        loss=loss_p,
        outage_s=outage_s,
        outage_period_s=period_s,
        seed=seed,
        keep_order=keep_order,
    )


_OUTAGE = re.compile(r"^\s*(\S+?)\s*(?:/|\s+every\s+)\s*(\S+)\s*$")


def parse_outage(text: str) -> tuple[float, float]:
    """Parse ``"200ms/5s"`` or ``"200ms every 5s"`` into (duration [s], period [s]).

    ``"none"``, ``"off"``, ``"0"`` and ``""`` mean no outage: (0, 0).

    Raises:
        ProtocolError: The text cannot be read, or the period is not longer than the outage.
    """
    from telemap.errors import ConfigError
    from telemap.units import parse_duration_s

    raw = str(text).strip()
    if raw.lower() in ("", "none", "off", "0"):
        return 0.0, 0.0
    m = _OUTAGE.match(raw)
    if m is None:
        raise ProtocolError(
            "value",
            f"--outage {text!r}: expected DURATION/PERIOD "
            "(examples: 200ms/5s, '200ms every 5s', none)",
        )
    try:
        duration = parse_duration_s(m.group(1), name="--outage duration")
        period = parse_duration_s(m.group(2), name="--outage period")
    except ConfigError as exc:
        raise ProtocolError("value", str(exc)) from None
    if duration > 0.0 and period <= duration:
        raise ProtocolError(
            "value",
            f"--outage {text!r}: the period ({period} s) must be longer than the outage "
            f"({duration} s)",
        )
    return duration, period


def add_injection_arguments(
    parser: argparse.ArgumentParser, *, prefix: str = "", direction: str = "outgoing"
) -> None:
    """Add ``--latency --jitter --jitter-dist --loss --outage --injection-seed --reorder``.

    Args:
        parser: The parser to extend.
        prefix: Prepended to every option name (``"l2r-"`` gives ``--l2r-latency``), for a
            launcher that sets both directions.
        direction: Words for the help text (e.g. ``"local → remote"``).
    """
    p = f"--{prefix}"
    g = parser.add_argument_group(f"latency injection ({direction} messages)")
    g.add_argument(
        f"{p}latency",
        default="0",
        metavar="DURATION",
        help="constant one-way delay, e.g. 20ms, 0.02s (default: 0)",
    )
    g.add_argument(
        f"{p}jitter",
        default="0",
        metavar="DURATION",
        help="jitter: half-width (uniform) or std deviation (normal) (default: 0)",
    )
    g.add_argument(
        f"{p}jitter-dist",
        choices=JITTER_DISTS,
        default="uniform",
        help="jitter distribution (default: uniform)",
    )
    g.add_argument(
        f"{p}loss",
        default="0",
        metavar="FRACTION",
        help="probability of dropping a message, e.g. 10%% or 0.1 (default: 0)",
    )
    g.add_argument(
        f"{p}outage",
        default="none",
        metavar="DURATION/PERIOD",
        help="periodic blackout, e.g. 200ms/5s (default: none)",
    )
    g.add_argument(
        f"{p}injection-seed",
        type=int,
        default=0,
        metavar="INT",
        help="seed of the loss and jitter draws (default: 0)",
    )
    g.add_argument(
        f"{p}reorder",
        action="store_true",
        help="let jitter reorder messages (default: keep sending order)",
    )


def injection_config_from_args(args: argparse.Namespace, *, prefix: str = "") -> InjectionConfig:
    """Build the :class:`InjectionConfig` parsed by :func:`add_injection_arguments`.

    Raises:
        ProtocolError: A value is invalid; the message names the option and the value.
    """
    a = prefix.replace("-", "_")
    return injection_config_from_strings(
        latency=getattr(args, f"{a}latency"),
        jitter=getattr(args, f"{a}jitter"),
        jitter_dist=getattr(args, f"{a}jitter_dist"),
        loss=getattr(args, f"{a}loss"),
        outage=getattr(args, f"{a}outage"),
        seed=getattr(args, f"{a}injection_seed"),
        keep_order=not getattr(args, f"{a}reorder"),
    )
