"""``telemap router``: a Zenoh router in this Python process, no separate binary.

Opens a session in ``router`` mode listening on the given endpoints (default
``tcp/127.0.0.1:7447``), prints ``telemap router: listening on <endpoint>`` for each, and
runs until SIGINT or SIGTERM, then closes the session and exits 0. Sites connect to it
with ``--mode client --connect <endpoint>`` (or ``--mode peer --connect ...``).
"""

from __future__ import annotations

import argparse
import signal
import threading
from types import FrameType

from telemap.protocol.session import DEFAULT_ROUTER_ENDPOINT


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``telemap router``."""
    parser.add_argument(
        "--listen",
        "-l",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to listen on (repeatable; default: {DEFAULT_ROUTER_ENDPOINT})",
    )
    parser.add_argument(
        "--connect",
        "-e",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="another router to connect to (repeatable)",
    )
    parser.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="Zenoh JSON5 config file (TLS, auth, ...); --listen/--connect override it",
    )
    parser.add_argument(
        "--lease",
        default="1s",
        metavar="DURATION",
        help="session lease: a silent peer is dropped after this long (default: 1s)",
    )
    parser.add_argument(
        "--scouting",
        action="store_true",
        help="enable UDP multicast scouting (off by default)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the router until SIGINT/SIGTERM; returns 0 on a clean stop.

    Raises:
        ProtocolError: Bad endpoint, unreadable config, or the port is taken.
    """
    from pathlib import Path

    from telemap.errors import ConfigError
    from telemap.protocol.errors import ProtocolError
    from telemap.protocol.session import SessionConfig, open_session
    from telemap.units import parse_duration_s

    try:
        lease_s = parse_duration_s(args.lease, name="--lease")
    except ConfigError as exc:
        raise ProtocolError("value", str(exc)) from None
    listen = tuple(args.listen) or (DEFAULT_ROUTER_ENDPOINT,)
    cfg = SessionConfig(
        mode="router",
        listen=listen,
        connect=tuple(args.connect),
        multicast_scouting=bool(args.scouting),
        lease_s=lease_s,
        config_file=Path(args.config) if args.config else None,
    )
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with open_session(cfg) as session:
            for endpoint in listen:
                print(f"telemap router: listening on {endpoint}", flush=True)
            print(f"telemap router: zid {session.zid()}, stop with Ctrl-C", flush=True)
            while not stop.wait(0.1):
                pass
        print("telemap router: stopped", flush=True)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
