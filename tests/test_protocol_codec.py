"""The codec round-trips every message, speaks plain msgpack, and only ever raises ProtocolError."""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from telemap.protocol import (
    DECODE_REASONS,
    MAX_MESSAGE_BYTES,
    NO_CHART,
    SCHEMA_VERSION,
    Chart,
    Command,
    CommandKind,
    EEState,
    Message,
    ObjectSet,
    ProtocolError,
    decode,
    decode_command,
    decode_objects,
    decode_state,
    encode,
)

FUZZ = settings(
    max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
ROUND = settings(max_examples=300, deadline=None, derandomize=True)

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
stamps = st.integers(min_value=0, max_value=2**63 - 1)
sites = st.sampled_from(["local", "remote"])
vec3 = st.tuples(finite, finite, finite)


@st.composite
def unit_quaternions(draw: st.DrawFn) -> tuple[float, float, float, float]:
    q = np.array(draw(st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4)))
    n = float(np.linalg.norm(q))
    if n < 1e-3:
        return (1.0, 0.0, 0.0, 0.0)
    w, x, y, z = (q / n).tolist()
    return (w, x, y, z)


ee_states = st.builds(
    EEState,
    site=sites,
    seq=stamps,
    stamp_ns=stamps,
    position_m=vec3,
    orientation_wxyz=unit_quaternions(),
    linear_velocity_m_s=vec3,
    angular_velocity_rad_s=vec3,
    echo_stamp_ns=stamps,
    echo_age_ns=stamps,
    gripper_closed=st.booleans(),
    gripper_width_m=st.floats(0, 0.1),
    chart=st.builds(Chart, *[st.integers(-1, 1000)] * 4),
    engaged=st.booleans(),
    holding=st.booleans(),
    clutched=st.booleans(),
    sim_time_s=st.floats(0, 1e6),
    passivity_energy_j=st.floats(0, 1e6),  # cumulative energy: never negative
    passivity_energy_rot_j=st.floats(0, 1e6),
)


@st.composite
def object_sets(draw: st.DrawFn) -> ObjectSet:
    ids = draw(st.lists(st.text(min_size=1, max_size=12), max_size=12, unique=True))
    n = len(ids)
    positions = draw(st.lists(vec3, min_size=n, max_size=n))
    orientations = draw(st.none() | st.lists(unit_quaternions(), min_size=n, max_size=n).map(tuple))
    return ObjectSet(
        site=draw(sites),
        seq=draw(stamps),
        stamp_ns=draw(stamps),
        ids=tuple(ids),
        positions_m=tuple(positions),
        orientations_wxyz=orientations,
    )


commands = st.builds(
    Command,
    kind=st.sampled_from(list(CommandKind)),
    site=st.sampled_from(["local", "remote", "operator"]),
    seq=stamps,
    stamp_ns=stamps,
    reason=st.text(max_size=200),
)

messages = st.one_of(ee_states, object_sets(), commands)


@ROUND
@given(messages)
def test_decode_inverts_encode(msg: Message) -> None:
    assert decode(encode(msg)) == msg
    assert type(decode(encode(msg))) is type(msg)


@ROUND
@given(messages)
def test_any_msgpack_client_reads_the_payload(msg: Message) -> None:
    raw = msgpack.unpackb(encode(msg))
    assert isinstance(raw, dict)
    assert (
        raw["type"] == {EEState: "ee_state", ObjectSet: "object_set", Command: "command"}[type(msg)]
    )
    assert raw["v"] == msg.v
    assert raw["seq"] == msg.seq
    assert raw["site"] == msg.site
    if isinstance(msg, EEState):
        assert tuple(raw["position_m"]) == msg.position_m
        assert tuple(raw["orientation_wxyz"]) == msg.orientation_wxyz
        assert raw["chart"] == list(msg.chart)
        assert raw["engaged"] is msg.engaged
    elif isinstance(msg, ObjectSet):
        assert raw["ids"] == list(msg.ids)
        assert [tuple(p) for p in raw["positions_m"]] == list(msg.positions_m)
    else:
        assert raw["kind"] == msg.kind.value


def test_a_state_from_another_msgpack_writer_is_accepted() -> None:
    payload = msgpack.packb(
        {
            "type": "ee_state",
            "site": "remote",
            "seq": 1,
            "stamp_ns": 10,
            "position_m": [1, 2, 3],  # integers are fine for float fields
            "orientation_wxyz": [0.0, 0.0, 0.0, 1.0],
            "v": SCHEMA_VERSION,
        }
    )
    s = decode(payload)
    assert isinstance(s, EEState)
    assert s.position_m == (1.0, 2.0, 3.0)
    assert s.chart == NO_CHART


def _valid_state_dict() -> dict[str, Any]:
    return msgpack.unpackb(
        encode(
            EEState(
                site="local",
                seq=1,
                stamp_ns=2,
                position_m=(0.1, 0.2, 0.3),
                orientation_wxyz=(1.0, 0.0, 0.0, 0.0),
            )
        )
    )


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"position_m": [0.1, float("nan"), 0.3]}, "non_finite"),
        ({"linear_velocity_m_s": [float("inf"), 0.0, 0.0]}, "non_finite"),
        ({"orientation_wxyz": [1.0, 1.0, 0.0, 0.0]}, "quaternion"),
        ({"position_m": [0.1, 0.2]}, "schema"),
        ({"position_m": [0.1, 0.2, 0.3, 0.4]}, "schema"),
        ({"position_m": ["a", 0.2, 0.3]}, "schema"),
        ({"seq": "3"}, "schema"),
        ({"seq": -3}, "range"),
        ({"site": "mars"}, "schema"),
        ({"engaged": 1}, "schema"),
        ({"extra_field": 1}, "schema"),
        ({"type": "teleport"}, "schema"),
        ({"v": 1}, "version"),
        ({"v": 0, "position_m": "changed in v0"}, "version"),
        ({"chart": [1, 2, 3]}, "schema"),
    ],
)
def test_bad_payloads_are_refused_with_their_reason(change: dict[str, Any], reason: str) -> None:
    d = _valid_state_dict()
    d.update(change)
    with pytest.raises(ProtocolError) as exc:
        decode(msgpack.packb(d))
    assert exc.value.reason == reason
    assert reason in DECODE_REASONS


def test_each_stream_decoder_takes_its_own_type_and_calls_the_others_wrong_type() -> None:
    state = EEState(
        site="local", seq=1, stamp_ns=2, position_m=(0.0, 0.0, 0.0),
        orientation_wxyz=(1.0, 0.0, 0.0, 0.0),
    )  # fmt: skip
    objects = ObjectSet(site="local", seq=0, stamp_ns=0, ids=("a",), positions_m=((0, 0, 0),))
    command = Command(kind=CommandKind.STOP, site="operator", seq=0, stamp_ns=0)
    decoders = {EEState: decode_state, ObjectSet: decode_objects, Command: decode_command}
    for cls, decoder in decoders.items():
        for msg in (state, objects, command):
            if type(msg) is cls:
                assert decoder(encode(msg)) == msg
            else:
                with pytest.raises(ProtocolError) as exc:
                    decoder(encode(msg))
                assert exc.value.reason == "wrong_type"
        # what the general decoder refuses, a stream decoder refuses with the same reason
        for payload, reason in ((b"\xc1", "malformed"), (msgpack.packb({"type": "x"}), "schema")):
            with pytest.raises(ProtocolError) as exc:
                decoder(payload)
            assert exc.value.reason == reason
    nan_objects = msgpack.unpackb(encode(objects))
    nan_objects["positions_m"][0][1] = math.nan
    with pytest.raises(ProtocolError) as exc:
        decode_state(msgpack.packb(nan_objects))
    assert exc.value.reason == "non_finite"


def test_missing_fields_and_non_maps_are_schema_errors() -> None:
    d = _valid_state_dict()
    del d["stamp_ns"]
    for payload in (msgpack.packb(d), msgpack.packb([1, 2, 3]), msgpack.packb(None)):
        with pytest.raises(ProtocolError) as exc:
            decode(payload)
        assert exc.value.reason == "schema"


def test_oversized_truncated_and_non_bytes_payloads_are_refused() -> None:
    good = encode(
        EEState(
            site="local", seq=1, stamp_ns=2, position_m=(0, 0, 0), orientation_wxyz=(1, 0, 0, 0)
        )
    )
    cases = {
        "too_large": b"\x00" * (MAX_MESSAGE_BYTES + 1),
        "malformed": good[:-3],
    }
    for reason, payload in cases.items():
        with pytest.raises(ProtocolError) as exc:
            decode(payload)
        assert exc.value.reason == reason
    with pytest.raises(ProtocolError, match=r"trailing|malformed"):
        decode(good + b"\x00")
    with pytest.raises(ProtocolError) as exc:
        decode("not bytes")  # type: ignore[arg-type]
    assert exc.value.reason == "type"
    assert decode(bytearray(good)) == decode(memoryview(good))


def test_encode_refuses_non_messages() -> None:
    with pytest.raises(ProtocolError, match="dict"):
        encode({"type": "ee_state"})  # type: ignore[arg-type]


def test_deeply_nested_payloads_do_not_escape() -> None:
    payload = b"\x91" * 10_000 + b"\xc0"  # 10 000 nested one-element arrays
    with pytest.raises(ProtocolError):
        decode(payload)


def _all_floats(msg: Message) -> list[float]:
    out: list[float] = []
    for name in msg.__struct_fields__:
        v = getattr(msg, name)
        stack = [v]
        while stack:
            x = stack.pop()
            if isinstance(x, float):
                out.append(x)
            elif isinstance(x, tuple):
                stack.extend(x)
    return out


def _check_outcome(data: bytes) -> None:
    try:
        msg = decode(data)
    except ProtocolError as exc:
        reason = exc.reason
        assert reason in DECODE_REASONS
        return
    assert all(math.isfinite(x) for x in _all_floats(msg))
    if isinstance(msg, EEState):
        assert abs(math.sqrt(sum(c * c for c in msg.orientation_wxyz)) - 1.0) <= 1e-6


@FUZZ
@given(st.binary(max_size=600))
def test_random_bytes_only_ever_raise_protocol_error(data: bytes) -> None:
    _check_outcome(data)


@st.composite
def mutated_payloads(draw: st.DrawFn) -> bytes:
    base = bytearray(encode(draw(messages)))
    for _ in range(draw(st.integers(1, 8))):
        op = draw(st.sampled_from(["flip", "set", "insert", "delete", "truncate"]))
        if not base:
            break
        i = draw(st.integers(0, len(base) - 1))
        if op == "flip":
            base[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            base[i] = draw(st.integers(0, 255))
        elif op == "insert":
            base.insert(i, draw(st.integers(0, 255)))
        elif op == "delete":
            del base[i]
        else:
            del base[i:]
    return bytes(base)


@settings(FUZZ, max_examples=1000)
@given(mutated_payloads())
def test_mutated_valid_payloads_only_ever_raise_protocol_error(data: bytes) -> None:
    _check_outcome(data)


@st.composite
def structured_garbage(draw: st.DrawFn) -> bytes:
    """Well-formed msgpack maps with the right keys and arbitrary values."""
    d = _valid_state_dict()
    values = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**64), 2**64),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=5),
        st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
    )
    for key in draw(st.lists(st.sampled_from(sorted(d)), min_size=1, max_size=4)):
        d[key] = draw(values)
    try:
        return bytes(msgpack.packb(d))
    except (OverflowError, ValueError):
        return b""


@FUZZ
@given(structured_garbage())
def test_well_formed_maps_with_bad_values_only_ever_raise_protocol_error(data: bytes) -> None:
    _check_outcome(data)
