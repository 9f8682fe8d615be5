"""Session configs are validated when built and reach Zenoh; sessions open and close."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from protocol_peer import free_port

from telemap.protocol import (
    ProtocolError,
    SessionConfig,
    add_session_arguments,
    open_session,
    session_config_from_args,
)
from telemap.protocol.session import CONNECT_RETRY, validate_endpoint


def test_defaults_listen_on_nothing_scout_not_and_retry_fast() -> None:
    cfg = SessionConfig()
    conf = cfg.to_zenoh()
    assert cfg.mode == "peer"
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("listen/endpoints")) == []  # Zenoh's: every interface
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False
    assert json.loads(conf.get_json("connect/retry")) == CONNECT_RETRY
    assert CONNECT_RETRY["period_max_ms"] <= 250
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 1000


def test_a_json5_file_keeps_its_listen_gossip_and_retry(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        '{ listen: { endpoints: ["tcp/127.0.0.1:7999"] }, scouting: { gossip: { enabled: true } },'
        " connect: { retry: { period_init_ms: 500 } } }"
    )
    conf = SessionConfig(config_file=path).to_zenoh()
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7999"]
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is True
    assert json.loads(conf.get_json("connect/retry"))["period_init_ms"] == 500


@pytest.mark.parametrize(
    "endpoint",
    ["tcp/999.1.1.1:7447", "tcp/127.0.0.1:99999", "tcp/127.0.0.1", "udp/[::zz]:7447",
     "tcp/bad host:1"],
)  # fmt: skip
def test_endpoints_that_cannot_exist_are_refused_before_any_connection(endpoint: str) -> None:
    with pytest.raises(ProtocolError, match="--connect"):
        validate_endpoint(endpoint, "--connect")


@pytest.mark.parametrize(
    "endpoint",
    ["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447", "tls/router.lab:7447"],
)
def test_real_endpoints_are_accepted(endpoint: str) -> None:
    assert validate_endpoint(endpoint) == endpoint


def test_connect_means_client_mode_unless_peer_is_asked_for() -> None:
    parser = argparse.ArgumentParser()
    add_session_arguments(parser)
    e = ["--connect", "tcp/127.0.0.1:7447"]
    assert session_config_from_args(parser.parse_args(e)).mode == "client"
    assert session_config_from_args(parser.parse_args([*e, "--mode", "peer"])).mode == "peer"
    assert session_config_from_args(parser.parse_args([])).mode == "peer"


def test_options_reach_the_zenoh_config() -> None:
    cfg = SessionConfig(
        mode="client",
        connect=("tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"),
        listen=("tcp/127.0.0.1:7449",),
        multicast_scouting=True,
        lease_s=2.5,
    )
    conf = cfg.to_zenoh()
    assert json.loads(conf.get_json("mode")) == "client"
    assert json.loads(conf.get_json("connect/endpoints")) == list(cfg.connect)
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7449"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is True
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 2500


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"mode": "server"}, "mode"),
        ({"connect": ("127.0.0.1:7447",)}, "endpoint"),
        ({"listen": ("carrier-pigeon/coop",)}, "endpoint"),
        ({"lease_s": 0.0}, "lease"),
        ({"lease_s": float("nan")}, "lease"),
        ({"mode": "client"}, "router"),
        ({"config_file": Path("/nonexistent/zenoh.json5")}, "does not exist"),
        ({"session_name": "a/b"}, "session name"),
    ],
)
def test_bad_configs_are_refused_with_the_value(kwargs: dict[str, object], needle: str) -> None:
    with pytest.raises(ProtocolError, match=needle):
        SessionConfig(**kwargs)  # type: ignore[arg-type]


def test_a_json5_file_is_applied_first_and_options_override_it(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        "{\n  // comments and trailing commas are JSON5\n"
        '  mode: "router",\n  scouting: { multicast: { enabled: true } },\n'
        "  queries_default_timeout: 1234,\n}\n"
    )
    conf = SessionConfig(config_file=path, mode="peer").to_zenoh()
    assert json.loads(conf.get_json("queries_default_timeout")) == 1234
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


def test_an_unparsable_json5_file_is_a_protocol_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.json5"
    path.write_text("{ mode: ")
    with pytest.raises(ProtocolError, match=r"bad\.json5"):
        SessionConfig(config_file=path).to_zenoh()


def test_cli_helper_builds_the_config() -> None:
    parser = argparse.ArgumentParser()
    add_session_arguments(parser)
    args = parser.parse_args(
        ["--mode", "client", "-e", "tcp/127.0.0.1:7447", "--session", "exp1", "--lease", "500ms"]
    )
    cfg = session_config_from_args(args)
    assert cfg == SessionConfig(
        mode="client", connect=("tcp/127.0.0.1:7447",), session_name="exp1", lease_s=0.5
    )
    with pytest.raises(ProtocolError, match="--lease"):
        session_config_from_args(parser.parse_args(["--lease", "soon"]))


def test_the_router_takes_the_same_options_without_mode_and_session() -> None:
    parser = argparse.ArgumentParser()
    add_session_arguments(parser, router=True)
    default = ("tcp/127.0.0.1:7447",)
    cfg = session_config_from_args(parser.parse_args([]), default_listen=default)
    assert cfg == SessionConfig(mode="router", listen=default)
    args = parser.parse_args(["-l", "tcp/127.0.0.1:7500", "--lease", "2s", "--scouting"])
    assert session_config_from_args(args, default_listen=default) == SessionConfig(
        mode="router", listen=("tcp/127.0.0.1:7500",), lease_s=2.0, multicast_scouting=True
    )
    for option in ("--mode", "--session"):
        with pytest.raises(SystemExit):
            parser.parse_args([option, "x"])


def test_two_sessions_meet_over_explicit_loopback_endpoints() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    got: list[bytes] = []
    with (
        open_session(SessionConfig(listen=(endpoint,))) as a,
        open_session(SessionConfig(connect=(endpoint,))) as b,
    ):
        sub = b.declare_subscriber("telemap/test/x", lambda s: got.append(s.payload.to_bytes()))
        try:
            deadline = time.monotonic() + 5.0
            while not got and time.monotonic() < deadline:
                a.put("telemap/test/x", b"hello")
                time.sleep(0.02)
        finally:
            sub.undeclare()
    assert got
    assert got[0] == b"hello"
    assert a.is_closed()
    assert b.is_closed()


def test_a_taken_port_is_a_protocol_error() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        open_session(SessionConfig(listen=(endpoint,))),
        pytest.raises(ProtocolError, match=endpoint.split(":")[-1]),
    ):
        open_session(SessionConfig(listen=(endpoint,)))


def test_importing_protocol_does_not_load_zenoh() -> None:
    code = "import sys, telemap.protocol; print('zenoh' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_client_started_before_its_router_waits_for_it() -> None:
    """Start order does not matter: the client's open retries until the router listens."""
    import threading

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    opened: list[object] = []

    def client() -> None:
        with open_session(
            SessionConfig(mode="client", connect=(endpoint,), connect_timeout_s=30.0)
        ) as s:
            opened.append(s.info.zid())

    t = threading.Thread(target=client)
    t.start()
    time.sleep(0.5)
    assert not opened  # still waiting: nothing listens yet
    with open_session(SessionConfig(mode="router", listen=(endpoint,))):
        t.join(30.0)
    assert not t.is_alive()
    assert len(opened) == 1


def test_no_router_within_the_connect_timeout_is_a_clear_error() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = SessionConfig(mode="client", connect=(endpoint,), connect_timeout_s=0.3)
    assert cfg.mode == "client"
    needle = f"no router accepted this client at {endpoint} within 0.3 s"
    with pytest.raises(ProtocolError, match=needle):
        open_session(cfg)


def test_the_connect_timeout_option_reaches_the_zenoh_config() -> None:
    parser = argparse.ArgumentParser()
    add_session_arguments(parser)
    args = parser.parse_args(["--connect", "tcp/127.0.0.1:7447", "--connect-timeout", "2.5s"])
    conf = session_config_from_args(args).to_zenoh()
    assert json.loads(conf.get_json("connect/timeout_ms"))["client"] == 2500
    with pytest.raises(ProtocolError, match="--connect-timeout"):
        session_config_from_args(parser.parse_args(["--connect-timeout=-1s"]))


def test_low_latency_selects_zenoh_s_low_latency_transport_without_qos() -> None:
    assert json.loads(SessionConfig().to_zenoh().get_json("transport/unicast/lowlatency")) is False
    conf = SessionConfig(low_latency=True).to_zenoh()
    assert json.loads(conf.get_json("transport/unicast/lowlatency")) is True
    assert json.loads(conf.get_json("transport/unicast/qos/enabled")) is False  # Zenoh needs it
    parser = argparse.ArgumentParser()
    add_session_arguments(parser)
    assert session_config_from_args(parser.parse_args(["--low-latency"])).low_latency is True
    assert session_config_from_args(parser.parse_args([])).low_latency is False
    with pytest.raises(ProtocolError, match="low_latency"):
        SessionConfig(low_latency="yes")  # type: ignore[arg-type]
