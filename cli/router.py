"""``telemap router``: a Zenoh router in this Python process, no separate binary.

Opens a session in ``router`` mode listening on the given endpoints (default
``tcp/127.0.0.1:7447``), prints ``telemap router: listening on <endpoint>`` for each, and
runs until SIGINT or SIGTERM, then closes the session and exits 0. Sites connect to it
with ``--mode client --connect <endpoint>`` (or ``--mode peer --connect ...``).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from types import FrameType

from telemap.protocol.session import DEFAULT_ROUTER_ENDPOINT, open_session
from telemap.protocol.session_args import add_session_arguments, session_config_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``telemap router``: ``--listen --connect --config --lease --scouting``."""
    add_session_arguments(parser, router=True)
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="lock the router's memory and raise its threads' priority (nice -10; it is on "
        "the sites' data path); a warning where not permitted",
    )


REFUSAL_LOG = (
    "warn,zenoh::net::routing::interceptor::access_control=trace,"
    "zenoh_transport::unicast::establishment=debug"
)
"""Zenoh's log filter of a secured router: access-control decisions and refused logins."""
REFUSALS = (
    "is unauthorized to Put",
    "is unauthorized to Declare/Undeclare Subscriber",
    "is unauthorized to Declare/Undeclare Liveliness Token",
    "Invalid password",
    "Invalid user",
)
"""The trace and debug lines a secured router keeps (zenoh decides once per client and key,
so ``<zid> on ...Username(local)... is unauthorized to Put (ingress) on <key>`` appears the
first time that client's messages on that key meet a rule); warnings always pass."""


def _log_refusals() -> None:
    """Turn on zenoh's log (stdout) and keep only refusals of its trace and debug lines.

    ``RUST_LOG`` overrides :data:`REFUSAL_LOG`; a thread filters file descriptor 1.
    """
    import os
    import sys

    import zenoh

    sys.stdout.flush()
    read_fd, write_fd = os.pipe()
    out_fd = os.dup(1)
    os.dup2(write_fd, 1)
    os.close(write_fd)

    def pump() -> None:
        with os.fdopen(read_fd, "rb") as lines, os.fdopen(out_fd, "wb", buffering=0) as out:
            for line in lines:
                text = line.decode(errors="replace")
                noisy = "TRACE" in text or "DEBUG" in text
                if not noisy or any(r in text for r in REFUSALS):
                    out.write(line)

    threading.Thread(target=pump, name="telemap-router-log", daemon=True).start()
    zenoh.init_log_from_env_or(REFUSAL_LOG)


def run(args: argparse.Namespace) -> int:
    """Run the router until SIGINT/SIGTERM; returns 0 on a clean stop.

    Raises:
        ProtocolError: Bad endpoint, unreadable config, or the port is taken.
    """
    cfg = session_config_from_args(args, default_listen=(DEFAULT_ROUTER_ENDPOINT,))
    if cfg.security is not None:
        _log_refusals()
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with open_session(cfg) as session:
            for endpoint in cfg.listen:
                print(f"telemap router: listening on {endpoint}", flush=True)
            if getattr(args, "realtime", False):
                from telemap.realtime import enter_realtime

                status = enter_realtime(None)  # memory locked, its threads at nice -10
                if (warning := status.warning()) is not None:
                    print(f"telemap router: warning: {warning}", file=sys.stderr, flush=True)
            if cfg.security is not None:
                sec = cfg.security
                print(
                    f"telemap router: secured from {sec.directory}: TLS"
                    f"{' with client certificates' if sec.mtls else ''}, passwords, "
                    f"access control deny-by-default (session {sec.session})",
                    flush=True,
                )
            print(f"telemap router: zid {session.zid()}, stop with Ctrl-C", flush=True)
            while not stop.wait(0.1):
                pass
        print("telemap router: stopped", flush=True)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
