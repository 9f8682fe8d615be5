"""``telemap demo --secure``: the whole demo secured on loopback, as a deployment is.

Real demo runs (a router and both sites as processes, a few seconds each) with a set made
by ``telemap certs`` and with a throw-away set the demo makes itself; while the first
runs, a plain TCP Zenoh client is refused by its router and a TLS handshake with the set's
CA and a site's certificate is completed. Bad values are refused before anything starts.
"""

from __future__ import annotations

import json
import re
import subprocess
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import pytest
from site_procs import env, run_demo, stop, telemap, wait_for_line

from telemap.cli import main
from telemap.cli.certs import make
from telemap.cli.demo_secure import make_throw_away, remove_throw_away, tls_context
from telemap.cli.processes import answers
from telemap.protocol import ProtocolError
from telemap.protocol.session import SessionConfig, open_session


@pytest.fixture(autouse=True)
def no_secure_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """The demo's children inherit the environment: none of the user's secure settings."""
    monkeypatch.delenv("TELEMAP_SECURE", raising=False)
    monkeypatch.delenv("TELEMAP_PASSWORD", raising=False)


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("certs")
    make(d, [])
    return d


def _assert_coupled_and_exchanged(summary: Any) -> None:
    sites = summary["sites"]
    for site in ("local", "remote"):
        assert any("-> engaged" in e for e in sites[site]["events"]), sites[site]["events"]
    assert sites["remote"]["link"]["local_to_remote"]["received"].get("state", 0) > 0
    assert sites["local"]["link"]["remote_to_local"]["received"].get("state", 0) > 0
    assert summary["exit_codes"] == {"local": 0, "remote": 0, "router": 0}


def test_secure_demo_runs_secured_end_to_end(certs: Path, tmp_path: Path) -> None:
    log = tmp_path / "demo.log"
    cmd = telemap("demo", "--secure", str(certs), "--duration", "6", "--no-record",
                  "--runs-dir", str(tmp_path), "--name", "sec")  # fmt: skip
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, env=env(), stdout=out, stderr=subprocess.STDOUT)
    try:
        line = wait_for_line(log, "telemap router: listening on", timeout_s=120)
        m = re.search(r"listening on (tls/127\.0\.0\.1:(\d+))", line)
        assert m, line
        endpoint, port = m.group(1), int(m.group(2))
        # the router completes a handshake with the set's CA and a site's cert ...
        assert answers(port, tls_context(certs, "local"))
        # ... and refuses a plain TCP client: it speaks TLS only. (That client gives up
        # after its timeout, and on a loaded machine may close a connection before its
        # first byte: the router then logs "tls handshake eof", so the check of the
        # log below stops where this starts.)
        plain_from = datetime.now(timezone.utc)
        plain = SessionConfig(
            mode="client", connect=(f"tcp/127.0.0.1:{port}",), connect_timeout_s=1.0
        )
        with pytest.raises(ProtocolError, match="no router accepted this client"):
            open_session(plain).close()
        code = proc.wait(timeout=240)
    finally:
        stop(proc)
    text = log.read_text(errors="replace")
    assert code == 0, text
    summary = json.loads((tmp_path / "sec" / "summary.json").read_text())
    assert summary["router"] == endpoint
    assert summary["secure"] is True
    sec = summary["security"]
    assert sec["mtls"] is True
    assert (sec["origin"], sec["certificates"], sec["removed"]) == ("--secure", str(certs), False)
    _assert_coupled_and_exchanged(summary)
    assert f"telemap router: secured from {certs}: TLS with client certificates" in text
    assert f"secured     {endpoint}: TLS with client certificates" in text
    # the readiness checks (the demo's and the one above) complete their TLS handshakes:
    # any "tls handshake eof" the router logged is stamped after the plain client started
    eofs = [
        datetime.fromisoformat(m.group(1).replace("Z", "+00:00"))
        for m in re.finditer(r"(\d{4}-\d\d-\d\dT[\d:.]+Z)[^\n]*tls handshake eof", text)
    ]
    assert len(eofs) == text.count("tls handshake eof"), text  # every one has its time
    assert all(t >= plain_from for t in eofs), text


def test_secure_demo_without_dir_makes_and_removes_a_throw_away_set(tmp_path: Path) -> None:
    summary, out = run_demo(tmp_path, "tmp", "--secure", "--no-mtls", "--duration", "3",
                            "--no-record")  # fmt: skip
    private = tmp_path / "tmp" / "private"
    assert f"throw-away CA, certificates and passwords in {private}/" in out
    assert "TLS without client certificates" in out  # the router's own line: --no-mtls
    assert summary["router"].startswith("tls/127.0.0.1:")
    sec = summary["security"]
    assert (sec["origin"], sec["mtls"], sec["removed"]) == ("throw-away", False, True)
    assert not private.exists()
    _assert_coupled_and_exchanged(summary)


def test_secure_throw_away_set_is_for_the_owner_only(tmp_path: Path) -> None:
    d = tmp_path / "private"
    written = make_throw_away(d)
    assert d.stat().st_mode & 0o777 == 0o700
    assert {p.name for p in written} >= {"ca.pem", "router.pem", "local.key", "users.txt"}
    assert all(p.stat().st_mode & 0o777 == 0o600 for p in written)
    remove_throw_away(d, written)
    assert not d.exists()


@pytest.fixture
def sets(certs: Path, tmp_path: Path) -> dict[str, Path]:
    """A regular file, an empty directory, a set without a password, a set of two CAs."""
    (tmp_path / "a-file").write_text("not a directory\n")
    (tmp_path / "empty").mkdir()
    partial = tmp_path / "partial"
    partial.mkdir()
    for f in certs.iterdir():
        if f.name != "remote.password":
            (partial / f.name).write_bytes(f.read_bytes())
    mixed = tmp_path / "mixed"
    make(mixed, [])
    (mixed / "ca.pem").write_bytes((certs / "ca.pem").read_bytes())
    return {n: tmp_path / n for n in ("a-file", "empty", "partial", "mixed")}


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("a-file", "is not a directory"),
        ("empty", "has no ca.pem"),
        ("partial", "has no remote.password"),
        ("mixed", "router.pem is not signed by its ca.pem"),
    ],
)
def test_secure_demo_bad_directory_starts_nothing_and_leaves_nothing(
    value: str,
    message: str,
    sets: dict[str, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import telemap.cli.demo

    def trap(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError(f"started with {args!r}")

    monkeypatch.setattr(telemap.cli.demo.subprocess, "Popen", trap)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)  # the demo's default runs/ would land here
    code = main(["demo", "--secure", str(sets[value]), "--duration", "2"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"telemap demo: error: --secure {str(sets[value])!r}"), lines
    assert message in lines[0]
    assert list(work.iterdir()) == []


def test_secure_demo_no_mtls_alone_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--no-mtls", "--name", "never", "--runs-dir", "/nonexistent"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "telemap demo: error: --no-mtls: only with --secure (without it the demo runs plain TCP)"
    )
