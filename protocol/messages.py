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
Version 2 added ``incarnation`` to every message and ``ready`` to the state.

Incarnation: each sending process draws a random 63-bit id at start
(:func:`new_incarnation`; int64 on the wire) and puts it in every message it sends;
sequence numbers are ordered **within** an incarnation, so a restarted peer (seq from 0
again) is told apart from a replay of an old one. ``0`` is the incarnation of tools and
tests that do not draw one.
"""

from __future__ import annotations

import enum
import math
import secrets
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import msgspec
import numpy as np
from msgspec.structs import force_setattr

from telemap.protocol.fields import (
    MAX_INT,
    as_flag,
    as_integer,
    as_rows,
    as_scalar,
    as_vector,
    check_choice,
    fail,
)

_isfinite = math.isfinite
_hypot = math.hypot


SCHEMA_VERSION = 2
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


class CommandKind(str, enum.Enum):
    """What a :class:`Command` asks the receiving site to do."""

    ENGAGE = "engage"
    DISENGAGE = "disengage"
    CLUTCH = "clutch"
    UNCLUTCH = "unclutch"
    GRIPPER_OPEN = "gripper_open"
    GRIPPER_CLOSE = "gripper_close"
    STOP = "stop"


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


_EE_VECTOR_FIELDS = (
    "position_m",
    "linear_velocity_m_s",
    "orientation_wxyz",
    "angular_velocity_rad_s",
)


class EEState(msgspec.Struct, tag="ee_state", **_STRUCT_OPTIONS):
    """The end-effector state of one site, published every control tick.

    Round trip without synchronised clocks: the sender copies the ``stamp_ns`` of the last
    peer state it received into ``echo_stamp_ns`` and how long it held it into
    ``echo_age_ns``; the peer then measures, on its own clock,
    RTT = now − echo_stamp_ns − echo_age_ns [ns]. :meth:`telemap.protocol.Link.echo` fills both.

    Attributes:
        site: The sender, ``"local"`` or ``"remote"``.
        seq: Sequence number, strictly increasing per sender from 0.
        stamp_ns: Sender's ``time.monotonic_ns()`` when the state was sampled [ns].
        echo_stamp_ns: ``stamp_ns`` of the last peer state received, 0 if none [ns].
        echo_age_ns: How long the sender held that echo before sending [ns].
        position_m: End-effector position in the sender's workspace world frame [m].
        linear_velocity_m_s: End-effector linear velocity in that frame [m/s].
        orientation_wxyz: End-effector orientation, unit quaternion (w, x, y, z).
        angular_velocity_rad_s: End-effector angular velocity in that frame [rad/s].
        gripper_closed: Gripper state (or command, for the local site): closed when True.
        gripper_width_m: Gripper opening [m], >= 0.
        chart: Mapping chart used by the sender (see :class:`Chart`).
        engaged: Coupling engaged or engaging (the site follows its peer).
        holding: The site is holding its pose (watchdog or peer lost).
        ready: The sender sees this receiver fresh and may couple: the peer's half of the
            two-sided engagement rule (:mod:`telemap.core.safety`).
        incarnation: The sending process's random id (see the module docstring).
        clutched: Clutch pressed (direct mapping re-anchors on release).
        sim_time_s: Sender's simulated time [s], >= 0.
        passivity_energy_j: Sender's cumulative input energy at its port [J], >= 0 and
            finite (0 with ``--passivity none``). Non-decreasing within one incarnation:
            a property of the stream, checked where the peer receives it
            (:mod:`telemap.core.passivity`), not here.
        v: Schema version, :data:`SCHEMA_VERSION`.
    """

    site: Site
    seq: int
    stamp_ns: int
    position_m: Vec3
    orientation_wxyz: Quat
    linear_velocity_m_s: Vec3 = (0.0, 0.0, 0.0)
    angular_velocity_rad_s: Vec3 = (0.0, 0.0, 0.0)
    echo_stamp_ns: int = 0
    echo_age_ns: int = 0
    gripper_closed: bool = False
    gripper_width_m: float = 0.0
    chart: Chart = NO_CHART
    engaged: bool = False
    holding: bool = False
    clutched: bool = False
    ready: bool = False
    sim_time_s: float = 0.0
    passivity_energy_j: float = 0.0
    incarnation: int = 0
    v: int = SCHEMA_VERSION

    def replace(self, **changes: Any) -> EEState:
        """A copy with ``changes`` applied, validated like any construction."""
        return msgspec.structs.replace(self, **changes)

    def __post_init__(self) -> None:
        """Validate and normalise, after every construction, ``replace`` and decode.

        The branch a well-formed state takes (the loop builds one and decodes one per
        tick) is inlined: exact types, finite, in range, unit quaternion; the unpacking
        checks the lengths. Anything else (numpy arrays, lists, ints for floats,
        plain-tuple charts, bad values) goes to :meth:`_from_arrays` or
        :meth:`_normalise`, which convert what they may and raise
        :class:`ProtocolError` with the precise reason.
        """
        p = self.position_m
        lv = self.linear_velocity_m_s
        q = self.orientation_wxyz
        av = self.angular_velocity_rad_s
        if not (type(p) is tuple and type(lv) is tuple and type(q) is tuple and type(av) is tuple):
            self._from_arrays()
            return
        try:
            p0, p1, p2 = p
            l0, l1, l2 = lv
            w, x, y, z = q
            a0, a1, a2 = av
            c0, c1, c2, c3 = ch = self.chart
        except Exception:  # wrong lengths, or a chart that is not 4 values
            self._normalise()
            return
        seq = self.seq
        st = self.stamp_ns
        es = self.echo_stamp_ns
        ea = self.echo_age_ns
        inc = self.incarnation
        gw = self.gripper_width_m
        sim = self.sim_time_s
        en = self.passivity_energy_j
        site = self.site
        if (
            type(p0) is float
            and type(p1) is float
            and type(p2) is float
            and type(l0) is float
            and type(l1) is float
            and type(l2) is float
            and type(w) is float
            and type(x) is float
            and type(y) is float
            and type(z) is float
            and type(a0) is float
            and type(a1) is float
            and type(a2) is float
            and type(gw) is float
            and type(sim) is float
            and type(en) is float
            # inf + (-inf) is NaN and huge + huge is inf: both refused here, and the
            # slow path then checks each value on its own.
            and _isfinite(p0 + p1 + p2 + l0 + l1 + l2 + a0 + a1 + a2 + gw + sim + en)
            and abs(_hypot(w, x, y, z) - 1.0) <= QUATERNION_TOLERANCE  # NaN/inf fail too
            and gw >= 0.0
            and sim >= 0.0
            and en >= 0.0
            and type(seq) is int
            and type(st) is int
            and type(es) is int
            and type(ea) is int
            and type(inc) is int
            # for ints, a | b | ... is >= 0 iff all are, and <= 2**63-1 iff all are
            and 0 <= seq | st | es | ea | inc <= MAX_INT
            and type(self.gripper_closed) is bool
            and type(self.engaged) is bool
            and type(self.holding) is bool
            and type(self.clutched) is bool
            and type(self.ready) is bool
            and (
                ch is NO_CHART
                or (
                    (type(ch) is Chart or type(ch) is tuple)
                    and type(c0) is int
                    and type(c1) is int
                    and type(c2) is int
                    and type(c3) is int
                    and -1 <= c0 <= MAX_INT
                    and -1 <= c1 <= MAX_INT
                    and -1 <= c2 <= MAX_INT
                    and -1 <= c3 <= MAX_INT
                )
            )
            and type(site) is str
            and (site == "local" or site == "remote")
            and type(self.v) is int
            and self.v == SCHEMA_VERSION
        ):
            if type(ch) is tuple:  # a plain (n1, n2, c, d), checked above
                force_setattr(self, "chart", Chart(c0, c1, c2, c3))
            return
        self._normalise()

    def _from_arrays(self) -> None:
        """Vectors that are not all tuples: float64 arrays become tuples, then validate.

        Anything else (lists, other dtypes, wrong shapes) is left to :meth:`_normalise`.
        """
        converted = False
        for name in _EE_VECTOR_FIELDS:
            value = getattr(self, name)
            if type(value) is np.ndarray and value.dtype == np.float64 and value.ndim == 1:
                force_setattr(self, name, tuple(value.tolist()))
                converted = True
        if converted:
            EEState.__post_init__(self)  # every vector a tuple now, or _normalise explains
        else:
            self._normalise()

    def _normalise(self) -> None:
        """Slow path of validation: convert array-likes, or raise with the reason."""
        o = "EEState"
        _version(o, self.v)
        check_choice(o, "site", self.site, SITES)
        set_ = force_setattr
        for name in ("seq", "stamp_ns", "echo_stamp_ns", "echo_age_ns", "incarnation"):
            set_(self, name, as_integer(o, name, getattr(self, name)))
        set_(self, "position_m", as_vector(o, "position_m", self.position_m, 3))
        set_(
            self,
            "linear_velocity_m_s",
            as_vector(o, "linear_velocity_m_s", self.linear_velocity_m_s, 3),
        )
        q = as_vector(o, "orientation_wxyz", self.orientation_wxyz, 4)
        norm = _hypot(*q)
        if not abs(norm - 1.0) <= QUATERNION_TOLERANCE:
            raise fail(
                "quaternion",
                f"EEState.orientation_wxyz must be a unit quaternion, got norm {norm!r}: {q!r}",
            )
        set_(self, "orientation_wxyz", q)
        set_(
            self,
            "angular_velocity_rad_s",
            as_vector(o, "angular_velocity_rad_s", self.angular_velocity_rad_s, 3),
        )
        set_(
            self,
            "gripper_width_m",
            as_scalar(o, "gripper_width_m", self.gripper_width_m, minimum=0.0),
        )
        set_(self, "sim_time_s", as_scalar(o, "sim_time_s", self.sim_time_s, minimum=0.0))
        set_(
            self,
            "passivity_energy_j",
            as_scalar(o, "passivity_energy_j", self.passivity_energy_j, minimum=0.0),
        )
        for name in ("gripper_closed", "engaged", "holding", "clutched", "ready"):
            set_(self, name, as_flag(o, name, getattr(self, name)))
        chart = self.chart
        if isinstance(chart, (str, bytes)) or not isinstance(chart, (Sequence, np.ndarray)):
            raise fail("type", f"EEState.chart must be 4 integers, got {chart!r}")
        if len(chart) != 4:
            raise fail("shape", f"EEState.chart must be 4 integers (n1, n2, c, d), got {chart!r}")
        set_(
            self,
            "chart",
            Chart(*(as_integer(o, f"chart[{k}]", chart[k], minimum=-1) for k in range(4))),
        )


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
