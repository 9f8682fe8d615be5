"""Helpers for the two-process site tests: start a router and sites as real processes.

Every process is a real ``telemap`` subprocess on loopback with explicit endpoints and
multicast scouting off; every helper stops what it started (SIGINT, then SIGKILL).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from telemap.cli.processes import free_port, stop_process


def telemap(*args: str) -> list[str]:
    return [sys.executable, "-m", "telemap", *args]


def env() -> dict[str, str]:
    return dict(os.environ, PYTHONUNBUFFERED="1")


def run_demo(runs_dir: Path, name: str, *args: str, timeout_s: float = 240) -> tuple[Any, str]:
    """Run ``telemap demo`` to the end; returns (summary.json, combined output)."""
    cmd = telemap("demo", "--runs-dir", str(runs_dir), "--name", name, *args)
    proc = subprocess.run(cmd, env=env(), capture_output=True, text=True, timeout=timeout_s)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    return json.loads((runs_dir / name / "summary.json").read_text()), out


class Router:
    """A ``telemap router`` on a free loopback port."""

    def __init__(self, port: int | None = None) -> None:
        self.port = free_port() if port is None else port
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.proc = subprocess.Popen(
            telemap("router", "--listen", self.endpoint), env=env(),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    return
            time.sleep(0.05)
        self.stop()
        raise RuntimeError("router did not start")

    def stop(self) -> None:
        stop(self.proc)


def start_site(
    site: str, router: Router, run_dir: Path, session: str, *args: str, log: Path | None = None
) -> subprocess.Popen[bytes]:
    """Start ``telemap <site>`` connected to ``router``; its stderr goes to ``log``."""
    cmd = telemap(
        site, "--connect", router.endpoint, "--session", session,
        "--run-dir", str(run_dir), "--run-id", session, *args,
    )  # fmt: skip
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(log or run_dir / f"{site}.log", "ab") as err:  # the child keeps its own copy
        return subprocess.Popen(cmd, env=env(), stdout=subprocess.DEVNULL, stderr=err)


def stop(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> tuple[int, float]:
    """SIGINT, wait; SIGKILL if it does not stop. Returns (exit code, seconds it took)."""
    t0 = time.monotonic()
    return stop_process(proc, timeout_s), time.monotonic() - t0


def wait_for_line(path: Path, text: str, timeout_s: float = 60.0, after: int = 0) -> str:
    """Wait until ``text`` appears in the log file ``path``; returns the line.

    ``after``: only lines past the first ``after`` lines count (to wait for a second
    occurrence, pass the line count at the moment it may start).
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            for line in path.read_text(errors="replace").splitlines()[after:]:
                if text in line:
                    return line
        time.sleep(0.05)
    raise AssertionError(f"{text!r} not in {path}:\n{path.read_text() if path.exists() else ''}")
