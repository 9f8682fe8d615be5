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

from telemap.protocol.session import (
    DEFAULT_ROUTER_ENDPOINT,
    add_session_arguments,
    open_session,
    session_config_from_args,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``telemap router``: ``--listen --connect --config --lease --scouting``."""
    add_session_arguments(parser, router=True)
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="lock the router's memory and raise its threads' priority (nice -10; it is on "
        "the sites' data path); a warning where not permitted",
    )


def run(args: argparse.Namespace) -> int:
    """Run the router until SIGINT/SIGTERM; returns 0 on a clean stop.

    Raises:
        ProtocolError: Bad endpoint, unreadable config, or the port is taken.
    """
    cfg = session_config_from_args(args, default_listen=(DEFAULT_ROUTER_ENDPOINT,))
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
            print(f"telemap router: zid {session.zid()}, stop with Ctrl-C", flush=True)
            while not stop.wait(0.1):
                pass
        print("telemap router: stopped", flush=True)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
