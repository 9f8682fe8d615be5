"""Key expressions: one namespace per session, keyed by site, with the QoS written beside them."""

from __future__ import annotations

import pytest
import zenoh

from telemap.protocol import (
    COMMAND_QOS,
    OBJECTS_QOS,
    STATE_QOS,
    ProtocolError,
    command_key,
    liveliness_key,
    objects_key,
    state_key,
)


def test_keys_are_namespaced_by_session_and_site() -> None:
    assert state_key("demo", "local") == "telemap/demo/local/state"
    assert objects_key("demo", "remote") == "telemap/demo/remote/objects"
    assert command_key("s-1.a_b", "remote") == "telemap/s-1.a_b/remote/cmd"
    assert liveliness_key("demo", "local") == "telemap/demo/local/alive"
    keys = {
        f("x", s)
        for f in (state_key, objects_key, command_key, liveliness_key)
        for s in ("local", "remote")
    }
    assert len(keys) == 8
    for k in keys:  # every key is a valid, canonical, wildcard-free zenoh key expression
        assert str(zenoh.KeyExpr(k)) == k
        assert "*" not in k


@pytest.mark.parametrize("name", ["", "a/b", "a*", "$x", "a b", "x" * 65, "ü"])
def test_bad_session_names_are_refused(name: str) -> None:
    with pytest.raises(ProtocolError, match="session name"):
        state_key(name, "local")


def test_unknown_sites_are_refused() -> None:
    with pytest.raises(ProtocolError, match="site 'both'"):
        state_key("demo", "both")


def test_qos_per_stream() -> None:
    state = STATE_QOS.publisher_options()
    assert state == {
        "express": True,
        "priority": zenoh.Priority.REAL_TIME,
        "reliability": zenoh.Reliability.BEST_EFFORT,
        "congestion_control": zenoh.CongestionControl.DROP,
    }
    cmd = COMMAND_QOS.publisher_options()
    assert cmd["reliability"] == zenoh.Reliability.RELIABLE
    assert cmd["congestion_control"] == zenoh.CongestionControl.BLOCK
    objects = OBJECTS_QOS.publisher_options()
    assert objects["reliability"] == zenoh.Reliability.RELIABLE
    assert objects["congestion_control"] == zenoh.CongestionControl.DROP
