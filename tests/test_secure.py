"""The secured deployment: TLS with client certificates, passwords and the router's policy.

A real ``telemap router --secure DIR`` process on loopback (zenoh's own access control, in
the Python router), real site processes, and in-process Zenoh clients with good, wrong or
foreign credentials. Every claim is a count: refused logins, samples an observer sees,
samples a site dropped with their reasons.
"""

from __future__ import annotations

import json
import os
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from site_procs import env, stop, telemap

from telemap.cli.certs import make
from telemap.cli.processes import free_port
from telemap.protocol import ProtocolError
from telemap.protocol.security import Security, access_control
from telemap.protocol.session import SessionConfig, open_session

SESSION = "sec1"


class SecureRouter:
    """``telemap router --secure DIR`` on ``tls/HOST:PORT``, its log (stdout) in ``log``."""

    def __init__(
        self, certs: Path, log: Path, host: str = "localhost", argv_prefix: tuple[str, ...] = ()
    ) -> None:
        self.port = free_port()
        self.endpoint = f"tls/{host}:{self.port}"
        self.log = log
        argv = [
            *argv_prefix,
            *telemap("router", "--secure", str(certs), "--listen", self.endpoint,
                     "--secure-session", SESSION),
        ]  # fmt: skip
        with open(log, "ab") as out:
            self.proc = subprocess.Popen(argv, env=env(), stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 30
        while "stop with Ctrl-C" not in log.read_text(errors="replace"):
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.stop()
                raise RuntimeError(f"secured router did not start:\n{log.read_text()}")
            time.sleep(0.05)

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def stop(self) -> None:
        stop(self.proc)


def client(endpoint: str, certs: Path, site: str) -> SessionConfig:
    return SessionConfig(
        mode="client", connect=(endpoint,), security=Security(certs, site), connect_timeout_s=1.0
    )


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("certs")
    make(d, ["198.18.1.2", "198.18.2.2"])
    return d


@pytest.fixture(scope="module")
def router(certs: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureRouter]:
    r = SecureRouter(certs, tmp_path_factory.mktemp("router") / "router.log")
    yield r
    r.stop()


def test_secure_certs_writes_private_files_only_for_the_owner(certs: Path) -> None:
    for name in ("ca.key", "router.key", "local.key", "users.txt", "local.password"):
        assert (certs / name).stat().st_mode & 0o077 == 0, name
    users = (certs / "users.txt").read_text().split()
    assert [u.split(":")[0] for u in users] == ["local", "remote"]
    assert users[0].split(":", 1)[1] == (certs / "local.password").read_text().strip()


def test_secure_policy_denies_by_default_and_gives_each_site_its_own_keys() -> None:
    acl = access_control(SESSION)
    assert acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["local-own"]["key_exprs"] == [f"telemap/{SESSION}/local/**"]
    assert "put" not in rules["local-hear-peer"]["messages"]  # nothing put on the peer's keys
    assert rules["local-command-peer"]["key_exprs"] == [f"telemap/{SESSION}/remote/cmd"]
    assert "declare_subscriber" in rules["local-forward"]["messages"]  # else publishers mute


def test_secure_a_site_must_be_a_tls_client_without_scouting(certs: Path) -> None:
    sec = Security(certs, "local")
    with pytest.raises(ProtocolError, match="tls/HOST:PORT"):
        SessionConfig(mode="client", connect=("tcp/127.0.0.1:7447",), security=sec)
    with pytest.raises(ProtocolError, match="client mode"):
        SessionConfig(mode="peer", connect=("tls/localhost:7447",), security=sec)
    with pytest.raises(ProtocolError, match="scouting"):
        SessionConfig(mode="client", connect=("tls/localhost:7447",), security=sec,
                      multicast_scouting=True)  # fmt: skip
    with pytest.raises(ProtocolError, match=r"has no ca\.pem"):
        Security(certs.parent, "local")


def test_secure_site_cli_takes_no_secret_and_refuses_tcp_with_one_line(certs: Path) -> None:
    out = subprocess.run(
        telemap("local", "--secure", str(certs), "--connect", "tcp/127.0.0.1:7447",
                "--duration", "1s"),
        env=env(), capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith("telemap local: error: --secure")
    help_text = subprocess.run(telemap("local", "--help"), capture_output=True, text=True).stdout
    assert "--password" not in help_text
    assert "--secure DIR" in help_text


def test_secure_wrong_password_or_certificate_cannot_connect(
    router: SecureRouter, certs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with open_session(client(router.endpoint, certs, "local")):
        pass  # the valid credentials connect
    refused = 0
    monkeypatch.setenv("TELEMAP_PASSWORD", "not-the-password")
    with pytest.raises(ProtocolError, match="cannot open Zenoh session"):
        open_session(client(router.endpoint, certs, "local")).close()
    refused += 1
    monkeypatch.delenv("TELEMAP_PASSWORD")
    foreign = tmp_path / "foreign"
    make(foreign, [])
    (foreign / "ca.pem").write_bytes((certs / "ca.pem").read_bytes())  # trusts the router
    with pytest.raises(ProtocolError, match="cannot open Zenoh session"):
        open_session(client(router.endpoint, foreign, "local")).close()  # cert of another CA
    refused += 1
    no_cert = client(router.endpoint, certs, "local").to_zenoh()
    no_cert.insert_json5("transport/link/tls/enable_mtls", "false")
    import zenoh

    with pytest.raises(zenoh.ZError):
        zenoh.open(no_cert).close()
    refused += 1
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        log = router.text()
        seen = {
            "password": log.count("Invalid password"),
            "no certificate": log.count("peer sent no certificates"),
        }
        if all(seen.values()):
            break
        time.sleep(0.1)
    print(f"\nrouter log: {seen} of {refused} refused clients")
    assert seen["password"] >= 1, log
    assert seen["no certificate"] >= 1, log


def _remote_site(
    router: SecureRouter, certs: Path, run_dir: Path, *args: str
) -> subprocess.Popen[bytes]:
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / "remote.log", "ab") as err:
        return subprocess.Popen(
            telemap("remote", "--secure", str(certs), "--connect", router.endpoint,
                    "--session", SESSION, "--run-dir", str(run_dir), "--no-record", *args),
            env=env(), stdout=subprocess.DEVNULL, stderr=err,
        )  # fmt: skip


@pytest.mark.slow
def test_secure_local_credentials_cannot_put_on_remote_keys_and_garbage_is_counted(
    router: SecureRouter, certs: Path, tmp_path: Path
) -> None:
    """The remote site runs secured; a client holding the local site's credentials attacks.

    1. It puts on the remote's keys (``remote/state``, ``remote/objects``): an observer with
       the remote's credentials, subscribed to ``remote/**``, sees none of those samples
       (the router refuses them), while it does see what the attacker puts on ``local/**``
       (its own keys: the attacker was connected and heard).
    2. It floods ``local/state`` (allowed) with garbage and oversized payloads: the remote
       site drops and counts every one by reason, its arm does not move, and its loop's
       jitter during the flood is printed.
    """
    site = _remote_site(router, certs, tmp_path / "run", "--duration", "9s")
    marker = b"attacker"
    seen = {"remote_keys": 0, "local_keys": 0, "real_remote_state": 0}
    lock = threading.Lock()

    def on_sample(sample: object) -> None:
        key = str(sample.key_expr)  # type: ignore[attr-defined]
        payload = sample.payload.to_bytes()  # type: ignore[attr-defined]
        with lock:
            if payload.startswith(marker):
                seen["remote_keys" if "/remote/" in key else "local_keys"] += 1
            elif key.endswith("/remote/state"):
                seen["real_remote_state"] += 1

    try:
        with (
            open_session(client(router.endpoint, certs, "remote")) as observer,
            open_session(client(router.endpoint, certs, "local")) as attacker,
        ):
            observer.declare_subscriber(f"telemap/{SESSION}/remote/**", on_sample)
            observer.declare_subscriber(f"telemap/{SESSION}/local/objects", on_sample)
            deadline = time.monotonic() + 60
            while seen["real_remote_state"] == 0:  # the remote site runs and is heard
                assert time.monotonic() < deadline, "the remote site was never heard"
                assert site.poll() is None, (tmp_path / "run" / "remote.log").read_text()
                time.sleep(0.05)
            pubs = {
                k: attacker.declare_publisher(f"telemap/{SESSION}/{k}")
                for k in ("remote/state", "remote/objects", "local/objects", "local/state")
            }
            time.sleep(0.5)  # the observer's subscribers reach the attacker through the router
            n = 200
            for i in range(n):
                for k in ("remote/state", "remote/objects", "local/objects"):
                    pubs[k].put(marker + str(i).encode())
                time.sleep(0.001)
            garbage = oversized = 0
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end:
                pubs["local/state"].put(os.urandom(64))
                garbage += 1
                if garbage % 100 == 0:
                    pubs["local/state"].put(b"\x00" * (256 * 1024))
                    oversized += 1
                time.sleep(0.001)  # about the rate of a real state stream
            time.sleep(0.5)
    finally:
        code, _ = stop(site, timeout_s=30)
    summary = json.loads((tmp_path / "run" / "remote.json").read_text())
    dropped = summary["link"]["local_to_remote"]["dropped"]
    loop = summary["timing"]
    print(f"\nobserver saw {seen}; attacker put {n} x 3 marked samples, {garbage} garbage "
          f"and {oversized} oversized on local/state; remote dropped {dropped}; loop "
          f"jitter {loop.get('jitter_ms')} ms, overruns {loop.get('overruns')}, "
          f"stalls {summary['stalls']}, ticks {summary['ticks']}")  # fmt: skip
    assert code == 0
    assert seen["remote_keys"] == 0  # refused by the router: the remote's keys are not local's
    assert seen["local_keys"] > 0  # the same client's samples on its own keys pass
    assert sum(dropped.values()) > 0, dropped
    assert dropped.get("too_large", 0) > 0, dropped
    assert summary["link"]["local_to_remote"]["received"] == {} or all(
        v == 0 for v in summary["link"]["local_to_remote"]["received"].values()
    )
    assert summary["max_ee_speed_m_per_s"] < 1e-3  # the robot did not move
    assert "is unauthorized to Put (ingress) on telemap/sec1/remote/state" in router.text()
