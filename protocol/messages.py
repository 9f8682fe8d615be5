"""The messages exchanged by the two sites: end-effector state, object set, command.

Every message is a small immutable value, validated when it is built, whichever way it is
built (keyword constructor, :func:`msgspec.structs.replace`, or :func:`telemap.protocol.decode`):
a message that exists is a message a controller may use.

One validation path per message: its ``__post_init__``, which msgspec runs after every
construction, every ``replace`` and every decode. On a decode, msgspec's typed decoder has
already checked the wire's structure in C (the tag, every field's type, every tuple's
length, no unknown field), so the values reach ``__post_init__`` with their exact types and
its first branch, the one a well-formed message takes, is a few comparisons; whatever does
not pass it outright (numpy arrays, lists, ints for floats, bad values) goes to one slow
path that converts what it may or raises :class:`ProtocolError` with the precise reason.
The value rules (finite, ranges, unit quaternion, schema version) are written once, there,
and not as ``msgspec.Meta`` constraints: msgspec applies those only when decoding, never
to a constructor or a ``replace``, so they would be a second copy of the same rules.

Why :class:`msgspec.Struct` and tuples rather than frozen dataclasses holding numpy arrays:
the 1 kHz loop builds one :class:`EEState` per tick and decodes one per tick, and on this
class of machine a frozen dataclass ``__init__`` alone costs ~5 µs and each read-only
numpy copy ~1.5 µs, so the pair would blow the ≤ 10 µs encode+decode budget. A frozen
Struct is built in well under a microsecond. Vectors are stored as tuples of ``float``:
immutable copies, never aliased to a caller's buffer, and ``np.asarray(state.position_m)``
gives an array when one is needed (do not do arithmetic on the tuples themselves:
``tuple * 2`` repeats). Constructors accept numpy arrays, lists or tuples and convert them.

Conventions (the same everywhere in telemap):
    - positions in [m] in the world frame of the sender's own workspace (table frame, z up);
    - velocities in [m/s] and [rad/s] in that frame;
    - quaternions ``(w, x, y, z)``, unit norm within :data:`QUATERNION_TOLERANCE`;
    - ``*_ns`` stamps from the sender's ``time.monotonic_ns()``; ``*_s`` floats in seconds.

Schema: every message carries ``v`` (:data:`SCHEMA_VERSION`) and, on the wire, a ``type``
tag (``"ee_state"``, ``"object_set"``, ``"command"``). Any change to a field bumps the
version; receivers refuse versions they do not speak (a counted drop, reason ``version``).
Version 2 added ``incarnation`` to every message and ``ready`` to the state; version 3
``passivity_energy_rot_j`` to the state (the passivity layer's rotational port).

Incarnation: each sending process draws a random 63-bit id at start
(:func:`new_incarnation`; int64 on the wire) and puts it in every message it sends;
sequence numbers are ordered **within** an incarnation, so a restarted peer (seq from 0
again) is told apart from a replay of an old one. ``0`` is the incarnation of tools and
tests that do not draw one.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from typing import Any

import msgspec
import numpy as np
from msgspec.structs import force_setattr

from telemap.protocol.fields import (
    as_integer,
    as_rows,
    check_choice,
    fail,
)
from telemap.protocol.schema import (
    _STRUCT_OPTIONS,
    MAX_ID_LENGTH,
    MAX_OBJECTS,
    NO_CHART,
    QUATERNION_TOLERANCE,
    SCHEMA_VERSION,
    SITES,
    Chart,
    Origin,
    Quat,
    Site,
    Vec3,
    _version,
    new_incarnation,
)
from telemap.protocol.state import EEState

__all__ = [
    "MAX_ID_LENGTH", "MAX_OBJECTS", "MESSAGE_TYPES", "NO_CHART", "QUATERNION_TOLERANCE",
    "SCHEMA_VERSION", "SITES", "Chart", "Command", "CommandKind", "EEState", "Message",
    "ObjectSet", "Origin", "Quat", "Site", "Vec3", "new_incarnation",
]  # fmt: skip


class CommandKind(str, enum.Enum):
    """What a :class:`Command` asks the receiving site to do."""

    ENGAGE = "engage"
    DISENGAGE = "disengage"
    CLUTCH = "clutch"
    UNCLUTCH = "unclutch"
    GRIPPER_OPEN = "gripper_open"
    GRIPPER_CLOSE = "gripper_close"
    STOP = "stop"


class ObjectSet(msgspec.Struct, tag="object_set", **_STRUCT_OPTIONS):
    """The objects of interest in one site's workspace, in its world frame.

    Published by each site (the remote's may move; the local's are usually static) at a
    low rate and whenever they change; both sites rebuild the mapping from the newest
    valid set. Object ``i`` of the local set corresponds to object ``i`` of the remote set.

    Attributes:
        site: The sender, ``"local"`` or ``"remote"``.
        seq: Sequence number, strictly increasing per sender from 0.
        stamp_ns: Sender's ``time.monotonic_ns()`` when the set was measured [ns].
        ids: Object names, unique, 1..:data:`MAX_ID_LENGTH` characters each.
        positions_m: (N, 3) object positions [m], one row per id.
        orientations_wxyz: Optional (N, 4) unit quaternions (w, x, y, z).
        incarnation: The sending process's random id (see the module docstring).
        v: Schema version, :data:`SCHEMA_VERSION`.
    """

    site: Site
    seq: int
    stamp_ns: int
    ids: tuple[str, ...]
    positions_m: tuple[Vec3, ...]
    orientations_wxyz: tuple[Quat, ...] | None = None
    incarnation: int = 0
    v: int = SCHEMA_VERSION

    def replace(self, **changes: Any) -> ObjectSet:
        """A copy with ``changes`` applied, validated like any construction."""
        return msgspec.structs.replace(self, **changes)

    def __post_init__(self) -> None:
        o = "ObjectSet"
        _version(o, self.v)
        check_choice(o, "site", self.site, SITES)
        as_integer(o, "seq", self.seq)
        as_integer(o, "stamp_ns", self.stamp_ns)
        force_setattr(self, "incarnation", as_integer(o, "incarnation", self.incarnation))
        ids = self.ids
        if isinstance(ids, (str, bytes)) or not isinstance(ids, (Sequence, np.ndarray)):
            raise fail("type", f"ObjectSet.ids must be a sequence of strings, got {ids!r}")
        ids = tuple(ids)
        n = len(ids)
        if n > MAX_OBJECTS:
            raise fail("too_large", f"ObjectSet holds {n} objects, at most {MAX_OBJECTS}")
        for i in ids:
            if type(i) is not str or not (1 <= len(i) <= MAX_ID_LENGTH):
                raise fail(
                    "value",
                    f"ObjectSet.ids must be strings of 1..{MAX_ID_LENGTH} characters, got {i!r}",
                )
        if len(set(ids)) != n:
            dupes = sorted({i for i in ids if ids.count(i) > 1})
            raise fail("value", f"ObjectSet.ids must be unique, repeated: {dupes}")
        force_setattr(self, "ids", ids)
        force_setattr(self, "positions_m", as_rows(o, "positions_m", self.positions_m, n, 3))
        if self.orientations_wxyz is not None:
            rows = as_rows(o, "orientations_wxyz", self.orientations_wxyz, n, 4)
            for k, q in enumerate(rows):
                norm = math.sqrt(sum(c * c for c in q))
                if abs(norm - 1.0) > QUATERNION_TOLERANCE:
                    raise fail(
                        "quaternion",
                        f"ObjectSet.orientations_wxyz[{k}] (object {ids[k]!r}) must be a unit "
                        f"quaternion, got norm {norm!r}: {q!r}",
                    )
            force_setattr(self, "orientations_wxyz", rows)

    @property
    def positions_array(self) -> np.ndarray:
        """A fresh read-only (N, 3) float64 array of :attr:`positions_m` [m]."""
        a = np.array(self.positions_m, dtype=np.float64).reshape(len(self.ids), 3)
        a.setflags(write=False)
        return a

    @property
    def orientations_array(self) -> np.ndarray | None:
        """A fresh read-only (N, 4) float64 array of :attr:`orientations_wxyz`, or None."""
        if self.orientations_wxyz is None:
            return None
        a = np.array(self.orientations_wxyz, dtype=np.float64).reshape(len(self.ids), 4)
        a.setflags(write=False)
        return a


class Command(msgspec.Struct, tag="command", **_STRUCT_OPTIONS):
    """A control message: engage, disengage, clutch, gripper open/close, stop.

    Sent reliably (never dropped by congestion, never by injected loss) to the key of the
    receiving site.

    Attributes:
        kind: What to do (:class:`CommandKind`).
        site: The sender: ``"local"``, ``"remote"`` or ``"operator"`` (any other tool).
        seq: Sequence number, strictly increasing per sender from 0.
        stamp_ns: Sender's ``time.monotonic_ns()`` when the command was issued [ns].
        reason: Free text for logs, at most 200 characters (e.g. why a STOP was sent).
        incarnation: The sending process's random id (see the module docstring).
        v: Schema version, :data:`SCHEMA_VERSION`.
    """

    kind: CommandKind
    site: Origin
    seq: int
    stamp_ns: int
    reason: str = ""
    incarnation: int = 0
    v: int = SCHEMA_VERSION

    def replace(self, **changes: Any) -> Command:
        """A copy with ``changes`` applied, validated like any construction."""
        return msgspec.structs.replace(self, **changes)

    def __post_init__(self) -> None:
        o = "Command"
        _version(o, self.v)
        kind = self.kind
        if type(kind) is not CommandKind:
            try:
                kind = CommandKind(kind)
            except ValueError:
                raise fail(
                    "value",
                    f"Command.kind must be one of {[k.value for k in CommandKind]}, got {kind!r}",
                ) from None
            force_setattr(self, "kind", kind)
        check_choice(o, "site", self.site, ("local", "remote", "operator"))
        as_integer(o, "seq", self.seq)
        as_integer(o, "stamp_ns", self.stamp_ns)
        force_setattr(self, "incarnation", as_integer(o, "incarnation", self.incarnation))
        if type(self.reason) is not str or len(self.reason) > 200:
            raise fail(
                "value",
                f"Command.reason must be a string of <= 200 characters, got {self.reason!r}",
            )


Message = EEState | ObjectSet | Command
"""Any message of the protocol."""

MESSAGE_TYPES: tuple[type[EEState], type[ObjectSet], type[Command]] = (EEState, ObjectSet, Command)
