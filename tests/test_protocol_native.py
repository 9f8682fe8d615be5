"""The C kernels of protocol (protocol/_native.c) behave as their pure-Python references.

The latency target of the state stream needs them; these tests prove they change nothing
but the speed:

- ``check_state`` (EEState's ``__post_init__``) accepts, converts and refuses exactly what
  ``EEState._post_init_python`` does, with the same reasons and messages;
- ``decode_state`` (the fast path of :func:`telemap.protocol.decode`) returns, for every payload,
  either None or the message msgspec's general decoder gives, and never raises;
- ``record_state`` writes the same statistics as ``DirectionStats._record_state_python``,
  and ``receive_state`` (the state callback's accepting path) leaves a Link exactly as its
  Python callback does, declining without a trace whatever it does not accept;
- neither leaks memory, and with ``TELEMAP_NATIVE=0`` the Python paths pass the protocol
  tests on their own.
"""

from __future__ import annotations

import array
import copy
import gc
import math
import os
import subprocess
import sys
import tracemalloc
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from msgspec.structs import force_setattr

from telemap.protocol import (
    NO_CHART,
    QUATERNION_TOLERANCE,
    Chart,
    EEState,
    Link,
    ObjectSet,
    ProtocolError,
    SessionConfig,
    codec,
    decode,
    encode,
    native,
    open_session,
)
from telemap.protocol.stats import DirectionStats

ROOT = Path(__file__).resolve().parents[1]
MANY = settings(
    max_examples=1500, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
MAX_INT = 2**63 - 1


def _ext():  # type: ignore[no-untyped-def]
    assert native.ext is not None, (
        f"the C extension is not in use: {native.REASON}. Install with a C compiler "
        "(pip install -e .) so that protocol/_native.c is built."
    )
    return native.ext


def test_the_extension_is_built_and_used_on_every_path() -> None:
    ext = _ext()
    assert native.BACKEND == "c"
    assert EEState.__post_init__ is ext.check_state
    assert codec._decode_state is ext.decode_state
    assert DirectionStats().record_state.func is ext.record_state  # type: ignore[attr-defined]
    with open_session(SessionConfig()) as session, Link(session, "n", "local", "remote") as link:
        assert link._receive_state is not None
        assert link._receive_state.func is ext.receive_state  # type: ignore[attr-defined]


# ------------------------------------------------------------------ check_state

_BASE = EEState(
    site="local",
    seq=7,
    stamp_ns=11,
    position_m=(0.4, -0.1, 0.3),
    orientation_wxyz=(0.0, 1.0, 0.0, 0.0),
    linear_velocity_m_s=(0.01, 0.0, -0.02),
    angular_velocity_rad_s=(0.0, 0.1, 0.0),
    echo_stamp_ns=5,
    echo_age_ns=3,
    gripper_closed=True,
    gripper_width_m=0.04,
    chart=Chart(2, 0, 1, 3),
    engaged=True,
    sim_time_s=1.5,
    passivity_energy_j=-0.25,
)
_FIELDS = EEState.__struct_fields__
_TOL = QUATERNION_TOLERANCE


def _near_unit(scale: float) -> tuple[float, float, float, float]:
    return (scale, 0.0, 0.0, 0.0)


_ANY = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 3),
    st.integers(2**63 - 2, 2**64),
    st.integers(-(2**64), -(2**63)),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, -1e-300, 1e308, -1e308, math.nan, math.inf, np.float64(0.5)]),
    st.text(max_size=7),
    st.sampled_from(["local", "remote", "operator", ""]),
)
_VALUES: dict[str, Any] = {
    "vector": st.one_of(
        st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 3),
        st.tuples(*[st.floats(-10, 10)] * 3).map(np.array),
        st.tuples(*[st.floats(-10, 10)] * 3).map(list),
        st.tuples(*[st.integers(-5, 5)] * 3),
        st.tuples(*[st.floats(-10, 10)] * 2),
        st.tuples(*[st.floats(-10, 10)] * 4),
        st.just(np.zeros(3, dtype=np.float32)),
        st.just(np.zeros((1, 3))),
        _ANY,
    ),
    "quaternion": st.one_of(
        st.sampled_from(
            [
                (1.0, 0.0, 0.0, 0.0),
                _near_unit(1.0 + _TOL),
                _near_unit(1.0 - _TOL),
                _near_unit(1.0 + _TOL * (1 + 1e-9)),
                _near_unit(1.0 - _TOL * (1 - 1e-9)),
                _near_unit(1.0 + _TOL - 2e-12),
                (0.5, 0.5, 0.5, 0.5),
                (0.6, 0.5, 0.5, 0.5),
                (1e200, 0.0, 0.0, 0.0),
                (math.nan, 0.0, 0.0, 1.0),
            ]
        ),
        st.tuples(*[st.floats(-1, 1)] * 4).map(
            lambda q: tuple(v / (math.hypot(*q) or 1.0) for v in q)
        ),
        st.tuples(*[st.floats(-1, 1)] * 4).map(np.array),
        st.just([1.0, 0.0, 0.0, 0.0]),
        _ANY,
    ),
    "int": st.one_of(st.integers(-5, 5), st.integers(2**63 - 3, 2**63 + 3), _ANY),
    "flag": st.one_of(st.booleans(), st.just(np.bool_(True)), _ANY),
    "float": st.one_of(st.floats(allow_nan=True, allow_infinity=True), _ANY),
    "chart": st.one_of(
        st.just(NO_CHART),
        st.builds(Chart, *[st.integers(-2, 4)] * 4),
        st.tuples(*[st.integers(-2, 4)] * 4),
        st.lists(st.integers(-1, 4), min_size=3, max_size=5),
        st.just(Chart(0, 0, 0, 2**63)),
        st.just(Chart(0, 0, 0, 1.0)),  # type: ignore[arg-type]
        st.just(np.array([0, 1, 2, 3])),
        _ANY,
    ),
    "site": st.one_of(st.sampled_from(["local", "remote", "Local", "operator"]), _ANY),
}
_KIND = {
    "site": "site",
    "seq": "int",
    "stamp_ns": "int",
    "echo_stamp_ns": "int",
    "echo_age_ns": "int",
    "position_m": "vector",
    "linear_velocity_m_s": "vector",
    "angular_velocity_rad_s": "vector",
    "orientation_wxyz": "quaternion",
    "gripper_closed": "flag",
    "engaged": "flag",
    "holding": "flag",
    "clutched": "flag",
    "gripper_width_m": "float",
    "sim_time_s": "float",
    "passivity_energy_j": "float",
    "chart": "chart",
    "v": "int",
}


@st.composite
def _changes(draw: st.DrawFn) -> dict[str, Any]:
    names = draw(st.lists(st.sampled_from(_FIELDS), min_size=1, max_size=3, unique=True))
    return {name: draw(_VALUES[_KIND[name]]) for name in names}


def _outcome(check: Any, changes: dict[str, Any]) -> tuple[Any, ...]:
    """Run one validator on a copy of the base state with ``changes`` forced in."""
    state = copy.copy(_BASE)  # a copy is not validated again
    for name, value in changes.items():
        force_setattr(state, name, value)
    try:
        check(state)
    except ProtocolError as exc:
        return ("refused", exc.reason, str(exc))
    values = tuple(getattr(state, name) for name in _FIELDS)
    return ("accepted", values, tuple(type(v) for v in values))


@MANY
@given(_changes())
def test_check_state_accepts_converts_and_refuses_as_the_python_reference(
    changes: dict[str, Any],
) -> None:
    c = _outcome(_ext().check_state, changes)
    py = _outcome(EEState._post_init_python, changes)
    assert c == py


def test_check_state_leaves_the_quaternion_boundary_to_math_hypot() -> None:
    """Norms inside the C margin are accepted in C; the band around the tolerance is
    decided by the Python reference (math.hypot), so both sides of it agree exactly."""
    for scale in np.linspace(1 - 2 * _TOL, 1 + 2 * _TOL, 2001):
        q = {"orientation_wxyz": (float(scale), 0.0, 0.0, 0.0)}
        assert _outcome(_ext().check_state, q) == _outcome(EEState._post_init_python, q)


def test_check_state_takes_the_instance_and_needs_its_fields() -> None:
    ext = _ext()
    with pytest.raises(AttributeError):
        ext.check_state(object())
    assert ext.check_state(_BASE) is None


# ------------------------------------------------------------------ decode_state

finite = st.floats(-1e6, 1e6)
stamps = st.integers(0, MAX_INT)


@st.composite
def _unit(draw: st.DrawFn) -> tuple[float, ...]:
    q = draw(st.tuples(*[st.floats(-1, 1)] * 4))
    n = math.hypot(*q)
    return (1.0, 0.0, 0.0, 0.0) if n < 1e-3 else tuple(v / n for v in q)


states = st.builds(
    EEState,
    site=st.sampled_from(["local", "remote"]),
    seq=stamps,
    stamp_ns=stamps,
    position_m=st.tuples(finite, finite, finite),
    orientation_wxyz=_unit(),
    linear_velocity_m_s=st.tuples(finite, finite, finite),
    angular_velocity_rad_s=st.tuples(finite, finite, finite),
    echo_stamp_ns=stamps,
    echo_age_ns=stamps,
    gripper_closed=st.booleans(),
    gripper_width_m=st.floats(0, 0.1),
    chart=st.one_of(st.just(NO_CHART), st.builds(Chart, *[st.integers(-1, MAX_INT)] * 4)),
    engaged=st.booleans(),
    holding=st.booleans(),
    clutched=st.booleans(),
    sim_time_s=st.floats(0, 1e9),
    passivity_energy_j=finite,
)


def _general(data: bytes) -> Any:
    """msgspec's general decoder (the path decode takes when decode_state returns None)."""
    return codec._DECODER.decode(data)


@settings(MANY, max_examples=500)
@given(states)
def test_decode_state_builds_what_the_general_decoder_builds(msg: EEState) -> None:
    data = encode(msg)
    fast = _ext().decode_state(data)
    assert fast is not None
    assert fast == msg == _general(data)
    assert [type(getattr(fast, f)) for f in _FIELDS] == [type(getattr(msg, f)) for f in _FIELDS]
    assert type(fast.chart) is Chart
    for name in ("position_m", "orientation_wxyz", "linear_velocity_m_s"):
        assert all(type(v) is float for v in getattr(fast, name))


@st.composite
def _mutated(draw: st.DrawFn) -> bytes:
    data = bytearray(encode(draw(states)))
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(data) - 1))
        op = draw(st.sampled_from(["flip", "set", "insert", "delete", "truncate", "append"]))
        if op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            data[i] = draw(st.integers(0, 255))
        elif op == "insert":
            data.insert(i, draw(st.integers(0, 255)))
        elif op == "delete":
            del data[i]
        elif op == "truncate":
            del data[i:]
        else:
            data += bytes([draw(st.integers(0, 255))])
        if not data:
            break
    return bytes(data)


@settings(MANY, max_examples=1500)
@given(_mutated())
def test_decode_state_on_mutated_payloads_is_none_or_the_general_result(data: bytes) -> None:
    """It never raises and never accepts what msgspec refuses or reads differently."""
    fast = _ext().decode_state(data)
    if fast is not None:
        assert fast == _general(data)
        assert type(fast.chart) is Chart
        assert all(math.isfinite(v) for v in (*fast.position_m, *fast.orientation_wxyz))
    # and decode() gives one outcome whichever path it takes
    try:
        out = decode(data)
    except ProtocolError:
        assert fast is None
    else:
        assert fast is None or out == fast


def _dict(msg: EEState) -> dict[str, Any]:
    return dict(msgpack.unpackb(encode(msg)))


@pytest.mark.parametrize(
    "layout",
    [
        "reversed keys",
        "float32",
        "ints for floats",
        "defaults omitted",
        "int64 for every int",
    ],
)
def test_other_valid_layouts_are_left_to_the_general_decoder(layout: str) -> None:
    msg = _BASE.replace(  # values exact in float32 too
        position_m=(1.0, 2.0, 3.0),
        linear_velocity_m_s=(0.0, 0.0, 0.0),
        angular_velocity_rad_s=(0.5, 0.0, 0.0),
        gripper_width_m=0.5,
    )
    d = _dict(msg)
    if layout == "reversed keys":
        data = msgpack.packb(dict(reversed(list(d.items()))))
    elif layout == "float32":
        data = msgpack.packb(d, use_single_float=True)
    elif layout == "ints for floats":
        d["position_m"] = [1, 2, 3]
        data = msgpack.packb(d)
    elif layout == "defaults omitted":
        for key in ("holding", "clutched", "v"):
            del d[key]
        data = msgpack.packb(d)
    else:
        data = bytearray(encode(msg))
        data = data.replace(b"\xa3seq\x07", b"\xa3seq\xd3" + (7).to_bytes(8, "big"))
        data = bytes(data)
    assert _ext().decode_state(data) is None or layout == "int64 for every int"
    assert decode(data) == msg


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"position_m": [math.nan, 0.0, 0.0]}, "non_finite"),
        ({"orientation_wxyz": [0.6, 0.5, 0.5, 0.5]}, "quaternion"),
        ({"seq": -1}, "range"),
        ({"echo_age_ns": 2**64 - 1}, "range"),
        ({"gripper_width_m": -1e-9}, "range"),
        ({"chart": [-2, 0, 0, 0]}, "range"),
        ({"v": 2}, "version"),
        ({"site": "operator"}, "schema"),
        ({"engaged": 1}, "schema"),
    ],
)
def test_invalid_values_in_the_canonical_layout_go_to_the_reasons(
    change: dict[str, Any], reason: str
) -> None:
    d = _dict(_BASE)
    d.update(change)
    data = msgpack.packb(d)  # same key order as encode
    assert _ext().decode_state(data) is None
    with pytest.raises(ProtocolError) as info:
        decode(data)
    assert info.value.reason == reason


def test_charts_are_decoded_as_charts_and_an_unchanged_one_is_shared() -> None:
    ext = _ext()
    a, b = Chart(0, 1, 2, 3), Chart(4, 1, 2, 0)
    decoded = [ext.decode_state(encode(_BASE.replace(chart=c))) for c in (a, a, b, NO_CHART, a)]
    assert [s.chart for s in decoded] == [a, a, b, NO_CHART, a]
    assert all(type(s.chart) is Chart for s in decoded)
    assert decoded[0].chart is decoded[1].chart  # the same values: the same immutable value
    assert decoded[3].chart is NO_CHART


def test_decode_state_accepts_any_bytes_like_and_refuses_other_types() -> None:
    data = encode(_BASE)
    ext = _ext()
    assert ext.decode_state(bytearray(data)) == _BASE
    assert ext.decode_state(memoryview(data)) == _BASE
    with pytest.raises(TypeError):
        ext.decode_state("not bytes")


# ------------------------------------------------------------------ record_state

_times = st.integers(0, MAX_INT)


@settings(MANY, max_examples=150)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 10**9),  # step of the receive clock
            st.one_of(_times, st.integers(0, 10**6)),  # sender stamp (maybe after now)
            st.one_of(st.just(0), _times, st.integers(0, 10**7)),  # echo stamp
            st.one_of(_times, st.integers(0, 10**6)),  # echo age
        ),
        min_size=1,
        max_size=40,
    ),
    st.integers(0, MAX_INT - 40 * 10**9),
)
def test_record_state_writes_what_the_python_reference_writes(
    steps: list[tuple[int, int, int, int]], start: int
) -> None:
    c, py = DirectionStats(), DirectionStats()
    now = start
    for dt, stamp, echo_stamp, echo_age in steps:
        now += dt
        c.record_state(now, stamp, echo_stamp, echo_age)
        py._record_state_python(now, stamp, echo_stamp, echo_age)
    for h_c, h_py in ((c.age, py.age), (c.rtt, py.rtt)):
        assert h_c._bins == h_py._bins
        assert h_c._ints == h_py._ints
        assert h_c._total == h_py._total
    assert c._arrival == py._arrival
    assert np.array_equal(np.asarray(c._mean_dt), np.asarray(py._mean_dt), equal_nan=True)
    assert c.snapshot() == py.snapshot()


def test_record_state_refuses_bad_arguments_with_the_reason() -> None:
    ext = _ext()
    d = DirectionStats()
    with pytest.raises(ValueError, match=">= 0"):
        d.record_state(-1, 0, 0, 0)
    with pytest.raises(OverflowError):
        d.record_state(2**63, 0, 0, 0)
    with pytest.raises(TypeError, match="record_state"):
        ext.record_state((), 1, 2, 3, 4)
    ctx = list(d.record_state.args[0])  # type: ignore[attr-defined]
    ctx[1] = bytearray(8)  # not an int64 array
    with pytest.raises(TypeError, match="array"):
        ext.record_state(tuple(ctx), 1, 2, 3, 4)
    assert d.received["state"] == 0  # nothing half-recorded
    assert d.age.count == 0


# ------------------------------------------------------------------ receive_state


class _Sample:
    """What Link._on_state reads of a zenoh.Sample."""

    def __init__(self, data: bytes) -> None:
        self.payload = self
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


def _state_payloads() -> list[bytes]:
    def s(seq: int, site: str = "local", **kw: Any) -> bytes:
        return encode(_BASE.replace(site=site, seq=seq, **kw))

    nan = msgpack.unpackb(s(9))
    nan["position_m"][0] = math.nan
    return [
        s(1, echo_stamp_ns=0),
        s(2),
        s(2),  # duplicate
        s(1),  # out of order
        s(3, site="remote"),  # from the wrong site
        b"\xc1garbage",
        msgpack.packb(nan),
        msgpack.packb(dict(reversed(list(msgpack.unpackb(s(4)).items())))),  # other layout
        encode(ObjectSet(site="local", seq=5, stamp_ns=0, ids=(), positions_m=())),
        s(6, stamp_ns=2**63 - 1),  # a stamp in the future: age 0
        s(7, echo_stamp_ns=2**63 - 1, echo_age_ns=2**63 - 1),  # an absurd echo: no RTT
        s(8),
    ]


def test_receive_state_is_the_python_callback_on_every_kind_of_input() -> None:
    """The same mailbox, counts, drops and sequence state through C as through Python."""
    with (
        open_session(SessionConfig()) as session,
        Link(session, "native-a", "remote", "local") as c,
        Link(session, "native-b", "remote", "local") as py,
    ):
        assert c._receive_state is not None
        py._receive_state = None  # the reference path only
        for data in _state_payloads():
            c._on_state(_Sample(data))
            py._on_state(_Sample(data))
            got_c, got_py = c.latest_state(), py.latest_state()
            assert (got_c and got_c[0]) == (got_py and got_py[0])
            assert c._state_seq == py._state_seq
        snap_c, snap_py = (link.snapshot()["local_to_remote"] for link in (c, py))
        for key in ("received", "dropped", "dropped_total"):
            assert snap_c[key] == snap_py[key]
        assert snap_c["age_ms"]["count"] == snap_py["age_ms"]["count"] == 6
        assert snap_c["rtt_ms"]["count"] == snap_py["rtt_ms"]["count"]
        assert snap_c["dropped"] == {
            "duplicate": 1,
            "out_of_order": 1,
            "wrong_site": 1,
            "malformed": 1,
            "non_finite": 1,
            "wrong_type": 1,
        }


def test_receive_state_changes_nothing_when_it_declines() -> None:
    ext = _ext()
    stats = DirectionStats()
    last = array.array("q", [5])
    ctx = ("local", last, stats.native_ctx)
    now = 10**12
    for data in (
        encode(_BASE.replace(seq=5)),  # not newer
        encode(_BASE.replace(site="remote", seq=6)),  # another sender
        encode(_BASE.replace(seq=6))[:-1],  # truncated
    ):
        assert ext.receive_state(ctx, data, now) is None
    assert last[0] == 5
    assert stats.received == {}
    assert stats.age.count == 0
    accepted = ext.receive_state(ctx, encode(_BASE.replace(seq=6)), now)
    assert accepted == _BASE.replace(seq=6)
    assert last[0] == 6
    assert stats.received["state"] == 1
    assert stats.age.last_ns == now - _BASE.stamp_ns
    with pytest.raises(TypeError, match="receive_state"):
        ext.receive_state(("local", last), b"", now)
    with pytest.raises(ValueError, match=">= 0"):
        ext.receive_state(ctx, b"", -1)


# ------------------------------------------------------------------ memory, fallback


def test_the_kernels_do_not_leak() -> None:
    ext = _ext()
    good = encode(_BASE)
    bad = [good[:-1], good + b"\x00", good.replace(b"\xa5local", b"\xa5lokal")]
    stats = DirectionStats()
    changes = {"position_m": np.array([1.0, 2.0, 3.0]), "chart": (0, 1, 2, 3)}

    last = array.array("q", [-1])
    ctx = ("local", last, DirectionStats().native_ctx)

    def work(n: int) -> None:
        for k in range(n):
            last[0] = -1
            ext.receive_state(ctx, good, 10**12)
            ext.receive_state(ctx, good, 10**12)  # declined: not newer
            ext.decode_state(good)
            for b in bad:
                ext.decode_state(b)
            stats.record_state(10**9 + k, 10**9, 5, 1)
            _outcome(ext.check_state, changes)
            _outcome(ext.check_state, {"seq": -1})

    work(200)  # warm caches, the interned names and the chart cache
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        work(5000)
        gc.collect()  # the numpy conversions leave cyclic garbage until a collection
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    growth = sum(s.size_diff for s in after.compare_to(before, "filename"))
    assert growth < 16 * 1024, f"{growth} bytes more after 5000 rounds"


def test_telemap_native_0_selects_python_and_the_protocol_tests_pass_on_it() -> None:
    env = {**os.environ, "TELEMAP_NATIVE": "0"}
    probe = subprocess.run(
        [
            sys.executable,
            "-c",
            "import telemap.protocol.native as n; from telemap.protocol import EEState, codec; "
            "print(n.BACKEND, EEState.__post_init__.__name__, codec._decode_state)",
        ],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    assert probe.stdout.split() == ["python", "_post_init_python", "None"]
    files = ["codec", "messages", "fastpath", "stats", "link"]
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "not slow"]
        + [f"tests/test_protocol_{f}.py" for f in files],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=240,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
