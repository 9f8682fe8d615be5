"""What every message of the protocol shares: the schema version, the incarnation, site
names, the chart, the struct options and the version check.

See :mod:`telemap.protocol.messages` for the messages and their rules."""

from __future__ import annotations

import secrets
from typing import Any, Literal, NamedTuple

from telemap.protocol.fields import fail

SCHEMA_VERSION = 3
"""Version of the message schema written in every message's ``v`` field."""


def new_incarnation() -> int:
    """A random incarnation id in [1, 2**63-1]: drawn once per process (see the module doc)."""
    return secrets.randbits(63) or 1


QUATERNION_TOLERANCE = 1e-6
"""Largest accepted | ‖q‖ − 1 | of an orientation quaternion."""

MAX_OBJECTS = 256
"""Largest number of objects in an :class:`ObjectSet`."""

MAX_ID_LENGTH = 64
"""Longest object id [characters]."""

Site = Literal["local", "remote"]
"""Name of a site: ``"local"`` (operator's robot) or ``"remote"`` (remote workspace)."""

SITES: tuple[Site, Site] = ("local", "remote")

Origin = Literal["local", "remote", "operator"]
"""Sender of a command: a site, or ``"operator"`` for any other tool (the demo, a GUI)."""

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class Chart(NamedTuple):
    """The mapping chart a sender used: centre ``n1``, axis ``n2``, sector ``c``..``d``.

    Indices are into the object set; ``-1`` when not applicable (e.g. a mapping without
    charts, or not engaged: :data:`NO_CHART`). On the wire a chart is the array
    ``[n1, n2, c, d]`` (exactly four integers).
    """

    n1: int
    n2: int
    c: int
    d: int


NO_CHART = Chart(-1, -1, -1, -1)


_STRUCT_OPTIONS: dict[str, Any] = {
    "frozen": True,
    "kw_only": True,
    "forbid_unknown_fields": True,
    "tag_field": "type",
}


def _version(owner: str, value: Any) -> None:
    if value != SCHEMA_VERSION or type(value) is not int:
        raise fail(
            "version",
            f"{owner}: unsupported schema version {value!r} (this build speaks {SCHEMA_VERSION})",
        )
