"""The fast branch of EEState's one validation refuses exactly what its slow path refuses.

Decoding and constructing run the same ``__post_init__``; a decode reaches it with the
exact types msgspec's typed decoder checked (and refuses wrong types, lengths and tags as
``schema``), a construction with whatever the caller gave. These tests pin the reasons of
both, and that a construction is never trusted because another thread is decoding.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import msgpack
import numpy as np
import pytest

from telemap.protocol import NO_CHART, Chart, EEState, ProtocolError, decode, encode

_GOOD: dict[str, Any] = {
    "site": "local",
    "seq": 1,
    "stamp_ns": 2,
    "position_m": (0.1, 0.2, 0.3),
    "orientation_wxyz": (1.0, 0.0, 0.0, 0.0),
}


def _payload(**change: Any) -> bytes:
    d = msgpack.unpackb(encode(EEState(**_GOOD)))
    d.update(change)
    return msgpack.packb(d)


@pytest.mark.parametrize(
    ("field", "value", "reason"),
    [
        ("seq", 2**63, "range"),
        ("stamp_ns", -1, "range"),
        ("echo_stamp_ns", -5, "range"),
        ("echo_age_ns", 2**64 - 1, "range"),
        ("chart", [-2, 0, 0, 0], "range"),
        ("chart", [0, 0, 0, 2**63], "range"),
        ("gripper_width_m", -1e-9, "range"),
        ("sim_time_s", -1.0, "range"),
        ("gripper_width_m", math.inf, "non_finite"),
        ("passivity_energy_j", math.nan, "non_finite"),
        ("passivity_energy_j", -math.inf, "non_finite"),
        ("passivity_energy_rot_j", math.nan, "non_finite"),
        ("passivity_energy_rot_j", -1e-9, "range"),
        ("angular_velocity_rad_s", [0.0, -math.inf, 0.0], "non_finite"),
        ("orientation_wxyz", [math.nan, 0.0, 0.0, 1.0], "non_finite"),
        ("orientation_wxyz", [0.6, 0.5, 0.5, 0.5], "quaternion"),
        ("v", 1, "version"),
        ("v", True, "schema"),
        ("engaged", 0, "schema"),
        ("chart", [0, 0, 0, 1.5], "schema"),
    ],
)
def test_decode_constraints_give_the_constructor_reasons(
    field: str, value: Any, reason: str
) -> None:
    with pytest.raises(ProtocolError) as exc:
        decode(_payload(**{field: value}))
    assert exc.value.reason == reason


@pytest.mark.parametrize(
    "change",
    [
        {"linear_velocity_m_s": (1e308, 1e308, 1e308)},  # finite, though the sum is not
        {"orientation_wxyz": (0.5, 0.5, 0.5, 0.5)},
        {"position_m": (1, 2, 3)},
        {"position_m": np.array([1.0, 2.0, 3.0])},
        {"position_m": [1.0, 2.0, 3.0]},
        {"chart": (2, 0, 1, 3)},
        {"chart": Chart(2, 0, 1, 3)},
        {"chart": NO_CHART},
        {"seq": 2**63 - 1, "stamp_ns": 2**63 - 1},
        {"gripper_width_m": 0.0, "sim_time_s": 0.0},
    ],
)
def test_valid_constructions_are_normalised_and_round_trip(change: dict[str, Any]) -> None:
    s = EEState(**{**_GOOD, **change})
    for name in ("position_m", "linear_velocity_m_s", "orientation_wxyz"):
        v = getattr(s, name)
        assert type(v) is tuple
        assert all(type(x) is float for x in v)
    assert type(s.chart) is Chart
    assert decode(encode(s)) == s


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"position_m": (0.0, math.nan, 0.0)}, "non_finite"),
        ({"linear_velocity_m_s": (math.inf, -math.inf, 0.0)}, "non_finite"),
        ({"orientation_wxyz": (1.0, 1.0, 0.0, 0.0)}, "quaternion"),
        ({"orientation_wxyz": (math.nan, 0.0, 0.0, 1.0)}, "non_finite"),
        ({"position_m": (0.0, 0.0)}, "shape"),
        ({"position_m": (0.0, 0.0, 0.0, 0.0)}, "shape"),
        ({"position_m": (True, 0.0, 0.0)}, "type"),
        ({"position_m": ("a", 0.0, 0.0)}, "type"),
        ({"seq": -1}, "range"),
        ({"seq": 2**63}, "range"),
        ({"echo_age_ns": -1}, "range"),
        ({"seq": 1.0}, "type"),
        ({"seq": True}, "type"),
        ({"engaged": 1}, "type"),
        ({"chart": (-2, 0, 0, 0)}, "range"),
        ({"chart": (0, 0, 0)}, "shape"),
        ({"chart": (0, 0, 0, 0.5)}, "type"),
        ({"gripper_width_m": -0.1}, "range"),
        ({"site": "mars"}, "value"),
        ({"v": 1}, "version"),
    ],
)
def test_bad_constructions_are_refused_with_their_reason(
    change: dict[str, Any], reason: str
) -> None:
    with pytest.raises(ProtocolError) as exc:
        EEState(**{**_GOOD, **change})
    assert exc.value.reason == reason


def test_constructors_never_take_the_decoder_shortcut_of_another_thread() -> None:
    """While one thread decodes without pause, another's bad constructions all fail."""
    payload = encode(EEState(**_GOOD))
    stop = threading.Event()
    decoded = [0]

    def decoder() -> None:
        while not stop.is_set():
            decode(payload)
            decoded[0] += 1

    t = threading.Thread(target=decoder)
    t.start()
    try:
        deadline = time.monotonic() + 10.0
        while decoded[0] == 0 and time.monotonic() < deadline:
            time.sleep(0.001)
        refused = 0
        for k in range(3000):
            bad = {"position_m": ("x", 0.0, 0.0)} if k % 2 else {"seq": -k - 1}
            try:
                EEState(**{**_GOOD, **bad})
            except ProtocolError:
                refused += 1
    finally:
        stop.set()
        t.join()
    assert refused == 3000
    assert decoded[0] > 0
