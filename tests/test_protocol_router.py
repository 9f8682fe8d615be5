"""``telemap router`` runs a Zenoh router in Python that relays two clients, and stops cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from protocol_peer import free_port

from telemap.protocol import EEState, Link, SessionConfig, open_session

ROOT = Path(__file__).resolve().parents[1]


def _router(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "telemap", "router", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )


def _first_line(proc: subprocess.Popen[str], timeout_s: float = 15.0) -> str:
    got: list[str] = []
    assert proc.stdout is not None
    stdout = proc.stdout
    t = threading.Thread(target=lambda: got.append(stdout.readline()), daemon=True)
    t.start()
    t.join(timeout_s)
    return got[0] if got else ""


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_router_relays_two_clients_and_exits_0_on_signal(sig: signal.Signals) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = _router("--listen", endpoint)
    try:
        assert _first_line(router) == f"telemap router: listening on {endpoint}\n"
        client = SessionConfig(mode="client", connect=(endpoint,))
        with (
            open_session(client) as a,
            open_session(client) as b,
            Link(a, "r", "local", "remote") as local,
            Link(b, "r", "remote", "local") as remote,
        ):
            assert local.wait_for_peer(10.0)
            deadline = time.monotonic() + 10.0
            seq = 0
            while remote.latest_state() is None and time.monotonic() < deadline:
                local.publish_state(
                    EEState(
                        site="local",
                        seq=seq,
                        stamp_ns=time.monotonic_ns(),
                        position_m=(0.0, 0.0, 0.0),
                        orientation_wxyz=(1.0, 0.0, 0.0, 0.0),
                    )
                )
                seq += 1
                time.sleep(0.01)
            assert remote.latest_state() is not None
        router.send_signal(sig)
        out, err = router.communicate(timeout=10)
    finally:
        if router.poll() is None:
            router.kill()
            router.communicate()
    assert router.returncode == 0, err
    assert "telemap router: stopped" in out


def test_router_refuses_a_bad_endpoint_with_a_one_line_error() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "telemap", "router", "--listen", "127.0.0.1:7447"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "telemap router: error: --listen '127.0.0.1:7447' must look like tcp/127.0.0.1:7447 "
        "(protocol one of tcp, udp, tls, quic, ws, unixsock-stream, serial)"
    ]


@pytest.mark.slow
def test_router_on_a_taken_port_fails_with_the_port_in_the_error() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(SessionConfig(listen=(endpoint,))):
        proc = subprocess.run(
            [sys.executable, "-m", "telemap", "router", "--listen", endpoint],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
        )
    assert proc.returncode == 2
    assert endpoint in proc.stderr


def _count(path: Path, text: str) -> int:
    return path.read_text(errors="replace").count(text) if path.exists() else 0


def _wait_for_more(path: Path, text: str, than: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while _count(path, text) <= than:
        assert time.monotonic() < deadline, f"{text!r} not seen again:\n{path.read_text()}"
        time.sleep(0.05)


@pytest.mark.slow
def test_sites_hold_and_recouple_by_themselves_when_the_router_restarts(tmp_path: Path) -> None:
    """Client mode puts the router on the data path: killed, both sites hold; restarted on
    the same loopback port, both re-engage by themselves, and then stop cleanly."""
    import json

    from site_procs import Router, start_site, stop

    router = Router()
    args = ("--duration", "90s", "--no-record")
    sites = {s: start_site(s, router, tmp_path, "restart", *args) for s in ("remote", "local")}
    logs = {s: tmp_path / f"{s}.log" for s in sites}
    try:
        for site in sites:
            _wait_for_more(logs[site], "engaging -> engaged", 0, timeout_s=90)
        time.sleep(1.0)
        before = {s: _count(logs[s], "engaging -> engaged") for s in sites}
        router.proc.kill()  # no goodbye: its links just close
        router.proc.wait()
        for site in sites:
            _wait_for_more(logs[site], "engaged -> holding", 0, timeout_s=30)
        time.sleep(1.0)
        router = Router(port=router.port)
        for site in sites:
            _wait_for_more(logs[site], "engaging -> engaged", before[site], timeout_s=30)
        codes = {s: stop(p)[0] for s, p in sites.items()}
    finally:
        for p in sites.values():
            stop(p)
        router.stop()
    assert codes == {"local": 0, "remote": 0}
    for site in sites:
        summary = json.loads((tmp_path / f"{site}.json").read_text())
        phases = [e.split("] ", 1)[1] for e in summary["events"] if " -> " in e]
        held = max(i for i, e in enumerate(phases) if e.startswith("engaged -> holding"))
        assert any(e.startswith("engaging -> engaged") for e in phases[held:]), phases
        assert summary["holds"] >= 1
