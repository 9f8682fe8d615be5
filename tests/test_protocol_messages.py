"""Messages validate themselves on every construction path and are immutable copies."""

from __future__ import annotations

import math
from typing import Any

import msgspec
import numpy as np
import pytest

from telemap.errors import TelemapError
from telemap.protocol import (
    NO_CHART,
    QUATERNION_TOLERANCE,
    SCHEMA_VERSION,
    Chart,
    Command,
    CommandKind,
    EEState,
    ObjectSet,
    ProtocolError,
)


def _state(**overrides: Any) -> EEState:
    fields: dict[str, Any] = {
        "site": "local",
        "seq": 3,
        "stamp_ns": 1_000_000,
        "position_m": (0.4, 0.1, 0.3),
        "orientation_wxyz": (1.0, 0.0, 0.0, 0.0),
    }
    fields.update(overrides)
    return EEState(**fields)


def test_protocol_error_is_a_telemap_error_with_a_reason() -> None:
    assert issubclass(ProtocolError, TelemapError)
    with pytest.raises(ProtocolError) as exc:
        _state(seq=-1)
    assert exc.value.reason == "range"
    assert "seq" in str(exc.value)
    assert "-1" in str(exc.value)


def test_defaults_describe_an_idle_site() -> None:
    s = _state()
    assert s.linear_velocity_m_s == (0.0, 0.0, 0.0)
    assert s.angular_velocity_rad_s == (0.0, 0.0, 0.0)
    assert s.echo_stamp_ns == 0
    assert s.echo_age_ns == 0
    assert s.chart == NO_CHART == Chart(-1, -1, -1, -1)
    assert (s.engaged, s.holding, s.clutched, s.gripper_closed) == (False,) * 4
    assert s.v == SCHEMA_VERSION


def test_arrays_are_copied_into_immutable_tuples() -> None:
    p = np.array([0.4, 0.1, 0.3])
    q = np.array([0.0, 1.0, 0.0, 0.0])
    s = _state(position_m=p, orientation_wxyz=q, linear_velocity_m_s=[1, 2, 3])
    p[0] = 99.0  # the caller's buffer changes; the message does not
    assert s.position_m == (0.4, 0.1, 0.3)
    assert s.orientation_wxyz == (0.0, 1.0, 0.0, 0.0)
    assert s.linear_velocity_m_s == (1.0, 2.0, 3.0)
    assert all(type(v) is float for v in s.linear_velocity_m_s)
    with pytest.raises(AttributeError):
        s.seq = 4  # type: ignore[misc]
    np.testing.assert_array_equal(np.asarray(s.position_m), [0.4, 0.1, 0.3])


def test_other_numeric_array_dtypes_and_numpy_scalars_are_accepted() -> None:
    s = _state(
        position_m=np.array([1, 2, 3], dtype=np.int32),
        orientation_wxyz=np.array([1, 0, 0, 0], dtype=np.float32),
        seq=np.int64(7),
        engaged=np.bool_(True),
        gripper_width_m=np.float32(0.04),
        chart=np.array([2, 0, 1, 3]),
    )
    assert s.position_m == (1.0, 2.0, 3.0)
    assert s.seq == 7
    assert type(s.seq) is int
    assert s.engaged is True
    assert s.chart == Chart(n1=2, n2=0, c=1, d=3)
    assert type(s.chart) is Chart


def test_replace_validates_again() -> None:
    s = _state()
    t = msgspec.structs.replace(s, seq=4, position_m=np.array([0.0, 0.0, 1.0]))
    assert t.seq == 4
    assert t.position_m == (0.0, 0.0, 1.0)
    assert s.replace(seq=4, position_m=[0.0, 0.0, 1.0]) == t
    assert s.seq == 3  # the original is untouched
    with pytest.raises(ProtocolError, match="position_m"):
        msgspec.structs.replace(s, position_m=(0.0, float("nan"), 0.0))
    with pytest.raises(ProtocolError, match="quaternion"):
        s.replace(orientation_wxyz=(2.0, 0.0, 0.0, 0.0))
    o = ObjectSet(site="local", seq=0, stamp_ns=0, ids=("a",), positions_m=((0, 0, 0),))
    assert o.replace(seq=1).seq == 1
    with pytest.raises(ProtocolError, match="rows"):
        o.replace(ids=("a", "b"))
    c = Command(kind=CommandKind.STOP, site="local", seq=0, stamp_ns=0)
    assert c.replace(kind="engage").kind is CommandKind.ENGAGE


@pytest.mark.parametrize(
    ("overrides", "reason", "needle"),
    [
        ({"site": "moon"}, "value", "site"),
        ({"seq": 1.5}, "type", "seq"),
        ({"seq": True}, "type", "seq"),
        ({"stamp_ns": 2**63}, "range", "stamp_ns"),
        ({"echo_age_ns": -5}, "range", "echo_age_ns"),
        ({"position_m": (0.0, 0.0)}, "shape", "position_m"),
        ({"position_m": np.zeros((3, 1))}, "shape", "position_m"),
        ({"position_m": "abc"}, "type", "position_m"),
        ({"position_m": (0.0, "x", 0.0)}, "type", "position_m"),
        ({"position_m": (0.0, math.inf, 0.0)}, "non_finite", "position_m"),
        ({"linear_velocity_m_s": (math.nan, 0.0, 0.0)}, "non_finite", "linear_velocity"),
        ({"angular_velocity_rad_s": (0.0, 0.0, -math.inf)}, "non_finite", "angular"),
        ({"orientation_wxyz": (1.0, 0.1, 0.0, 0.0)}, "quaternion", "norm"),
        ({"orientation_wxyz": (0.0, 0.0, 0.0, 0.0)}, "quaternion", "norm"),
        ({"orientation_wxyz": (math.nan, 0.0, 0.0, 0.0)}, "non_finite", "orientation"),
        ({"gripper_width_m": -0.01}, "range", "gripper_width_m"),
        ({"gripper_closed": 1}, "type", "gripper_closed"),
        ({"sim_time_s": math.nan}, "non_finite", "sim_time_s"),
        ({"passivity_energy_j": math.inf}, "non_finite", "passivity"),
        ({"passivity_energy_rot_j": -0.5}, "range", "passivity_energy_rot_j"),
        ({"chart": (1, 2, 3)}, "shape", "chart"),
        ({"chart": (1, 2, 3, -2)}, "range", "chart"),
        ({"chart": (1, 2, 3, 0.5)}, "type", "chart"),
        ({"chart": Chart(1, 2, 3, 0.5)}, "type", "chart"),  # type: ignore[arg-type]
        ({"v": 1}, "version", "version"),
    ],
)
def test_bad_state_fields_are_refused_with_their_reason(
    overrides: dict[str, Any], reason: str, needle: str
) -> None:
    with pytest.raises(ProtocolError, match=needle) as exc:
        _state(**overrides)
    assert exc.value.reason == reason


def test_quaternion_tolerance_is_the_boundary() -> None:
    scale = 1.0 + 0.5 * QUATERNION_TOLERANCE
    _state(orientation_wxyz=(scale, 0.0, 0.0, 0.0))
    with pytest.raises(ProtocolError):
        _state(orientation_wxyz=(1.0 + 4 * QUATERNION_TOLERANCE, 0.0, 0.0, 0.0))


def test_object_set_accepts_arrays_and_gives_read_only_arrays_back() -> None:
    pos = np.arange(12, dtype=float).reshape(4, 3)
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (4, 1))
    o = ObjectSet(
        site="remote",
        seq=0,
        stamp_ns=5,
        ids=["a", "b", "c", "d"],
        positions_m=pos,
        orientations_wxyz=quats,
    )
    pos[0, 0] = -1.0
    assert o.ids == ("a", "b", "c", "d")
    assert o.positions_m[0] == (0.0, 1.0, 2.0)
    arr = o.positions_array
    assert arr.shape == (4, 3)
    assert not arr.flags.writeable
    ori = o.orientations_array
    assert ori is not None
    assert ori.shape == (4, 4)
    empty = ObjectSet(site="local", seq=0, stamp_ns=0, ids=(), positions_m=())
    assert empty.positions_array.shape == (0, 3)
    assert empty.orientations_array is None


@pytest.mark.parametrize(
    ("overrides", "reason", "needle"),
    [
        ({"ids": ("a", "a")}, "value", "unique"),
        ({"ids": ("a", "")}, "value", "ids"),
        ({"ids": ("a", "x" * 65)}, "value", "ids"),
        ({"ids": "ab"}, "type", "ids"),
        ({"positions_m": ((0.0, 0.0, 0.0),)}, "shape", "rows"),
        ({"positions_m": np.zeros((2, 2))}, "shape", "positions_m"),
        ({"positions_m": ((0.0, 0.0, 0.0), (0.0, math.nan, 0.0))}, "non_finite", r"\[1\]"),
        ({"orientations_wxyz": ((1.0, 0, 0, 0), (2.0, 0, 0, 0))}, "quaternion", "'b'"),
        ({"site": "both"}, "value", "site"),
    ],
)
def test_bad_object_sets_are_refused(overrides: dict[str, Any], reason: str, needle: str) -> None:
    fields: dict[str, Any] = {
        "site": "local",
        "seq": 0,
        "stamp_ns": 0,
        "ids": ("a", "b"),
        "positions_m": ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    }
    fields.update(overrides)
    with pytest.raises(ProtocolError, match=needle) as exc:
        ObjectSet(**fields)
    assert exc.value.reason == reason


def test_object_set_size_is_bounded() -> None:
    n = 257
    with pytest.raises(ProtocolError, match="257") as exc:
        ObjectSet(
            site="local",
            seq=0,
            stamp_ns=0,
            ids=[f"o{i}" for i in range(n)],
            positions_m=np.zeros((n, 3)),
        )
    assert exc.value.reason == "too_large"


def test_commands_take_kinds_by_value_and_refuse_unknown_ones() -> None:
    c = Command(kind="clutch", site="operator", seq=0, stamp_ns=1)  # type: ignore[arg-type]
    assert c.kind is CommandKind.CLUTCH
    assert {k.value for k in CommandKind} == {
        "engage",
        "disengage",
        "clutch",
        "unclutch",
        "gripper_open",
        "gripper_close",
        "stop",
    }
    with pytest.raises(ProtocolError, match="jump") as exc:
        Command(kind="jump", site="local", seq=0, stamp_ns=1)  # type: ignore[arg-type]
    assert exc.value.reason == "value"
    with pytest.raises(ProtocolError, match="site"):
        Command(kind=CommandKind.STOP, site="robot", seq=0, stamp_ns=1)  # type: ignore[arg-type]
    with pytest.raises(ProtocolError, match="reason"):
        Command(kind=CommandKind.STOP, site="local", seq=0, stamp_ns=1, reason="x" * 201)


def test_messages_compare_by_value() -> None:
    assert _state() == _state()
    assert _state() != _state(seq=4)
