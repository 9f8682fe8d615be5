"""The child processes of ``telemap demo`` and ``telemap experiment``: environment, ports,
readiness of the router, and stopping (SIGINT, then SIGKILL)."""

from __future__ import annotations

import os
import signal
import socket
import ssl
import subprocess
import time
from collections.abc import Sequence

from telemap.errors import ConfigError

__all__ = ["HOST", "LOCKSTEP_GRACE_S", "SITE_STOP_TIMEOUT_S", "STARTUP_TIMEOUT_S", "answers",
           "child_env", "free_port", "stop_process", "stop_processes", "wait_ready"]  # fmt: skip

HOST = "127.0.0.1"
"""The loopback address of the demo's router (``telemap certs`` makes it valid for it)."""
STARTUP_TIMEOUT_S = 60.0
"""How long the router may take to listen [s]."""
LOCKSTEP_GRACE_S = 40.0
"""In lockstep, how long [s] a site may run on after its peer exited before it is stopped
as hung. A lockstep run has no wall-clock deadline (a loaded machine only makes it slower,
and the result must not depend on that); what ends a hang is a site's own
``--lockstep-timeout`` (10 s by default: a tick that waited that long for the peer), then
this grace for the other site."""
SITE_STOP_TIMEOUT_S = 15.0
"""How long the demo gives its two sites, stopped together, to exit cleanly (farewell,
summary, the recording flushed) before it kills them [s]."""


def child_env() -> dict[str, str]:
    """Environment for the router and site processes: they import the telemap we run.

    ``python -m`` puts the working directory first on ``sys.path``, so a child started in a
    directory holding a ``telemap`` folder (or any module named like one of our
    dependencies) would import that instead of the installed namespace. ``PYTHONSAFEPATH``
    (Python >= 3.11) keeps the working directory off the path; the installed ``telemap``
    (editable or not) is found through site-packages like in this process.
    """
    return dict(os.environ, PYTHONUNBUFFERED="1", PYTHONSAFEPATH="1")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stop_process(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int:
    """SIGINT ``proc``, wait up to ``timeout_s`` [s], SIGKILL it if still there; its exit code."""
    return stop_processes([proc], timeout_s)[0]


def stop_processes(procs: Sequence[subprocess.Popen[bytes]], timeout_s: float) -> list[int]:
    """SIGINT all of ``procs`` at once, give them ``timeout_s`` [s] together, SIGKILL those
    still there; their exit codes, in order. Stopping a site flushes its recording, which on
    a loaded machine took most of 5 s: one after the other, the second waited for the first."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for proc in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return [int(proc.returncode) for proc in procs]


def wait_ready(
    proc: subprocess.Popen[bytes], port: int, timeout_s: float, tls: ssl.SSLContext | None = None
) -> None:
    """Wait until the router on ``port`` answers (with ``tls``: completes a TLS handshake).

    Raises:
        ConfigError: The router exited, did not listen in time, or its certificate was
            refused.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ConfigError(f"the router exited with code {proc.returncode} before listening")
        if answers(port, tls):
            return
        time.sleep(0.05)
    raise ConfigError(f"the router did not listen on port {port} within {timeout_s:.0f} s")


def answers(port: int, tls: ssl.SSLContext | None) -> bool:
    """The router accepts a connection on ``port``; with ``tls`` it also completes a TLS
    handshake (a connection closed before it would log a warning in the router)."""
    try:
        with socket.create_connection((HOST, port), timeout=5.0) as s:
            if tls is not None:
                with tls.wrap_socket(s, server_hostname=HOST):
                    pass
    except ssl.SSLCertVerificationError as exc:
        raise ConfigError(
            f"the router's TLS certificate was refused: {exc.verify_message}"
        ) from None
    except OSError:
        return False
    return True
