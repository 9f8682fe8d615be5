"""The end-effector state, the message each site publishes every control tick.

Its validation is the fast path of :mod:`telemap.protocol.messages` (see there): the
branch a well-formed state takes is a few comparisons, everything else one slow path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import msgspec
import numpy as np
from msgspec.structs import force_setattr

from telemap.protocol.fields import (
    MAX_INT,
    as_flag,
    as_integer,
    as_scalar,
    as_vector,
    check_choice,
    fail,
)
from telemap.protocol.schema import (
    _STRUCT_OPTIONS,
    NO_CHART,
    QUATERNION_TOLERANCE,
    SCHEMA_VERSION,
    SITES,
    Chart,
    Quat,
    Site,
    Vec3,
    _version,
)

__all__ = ["EEState"]

_isfinite = math.isfinite
_hypot = math.hypot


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
        passivity_energy_rot_j: The same for the port's rotational axes [J] (the
            orientation coupling's observer; version 3).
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
    passivity_energy_rot_j: float = 0.0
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
        er = self.passivity_energy_rot_j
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
            and type(er) is float
            # inf + (-inf) is NaN and huge + huge is inf: both refused here, and the
            # slow path then checks each value on its own.
            and _isfinite(p0 + p1 + p2 + l0 + l1 + l2 + a0 + a1 + a2 + gw + sim + en + er)
            and abs(_hypot(w, x, y, z) - 1.0) <= QUATERNION_TOLERANCE  # NaN/inf fail too
            and gw >= 0.0
            and sim >= 0.0
            and en >= 0.0
            and er >= 0.0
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
        set_(
            self,
            "passivity_energy_rot_j",
            as_scalar(o, "passivity_energy_rot_j", self.passivity_energy_rot_j, minimum=0.0),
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
