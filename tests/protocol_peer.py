"""A peer process for the protocol's two-process tests: one site, a 1 kHz publisher.

Run as ``python tests/protocol_peer.py --site remote --listen tcp/127.0.0.1:PORT ...``.
It prints ``READY`` once its link is declared (and, with ``--wait-peer``, once the peer's
liveliness token is seen), publishes states at ``--rate`` for ``--duration`` seconds (or
until SIGINT/SIGTERM), echoing the peer's stamps, and finally prints one JSON line with
its link snapshot and the states it received, then exits 0.

``--seqs 0,1,1,3,2,4`` publishes exactly those sequence numbers instead (to check that
duplicates and reordering are dropped); ``--garbage N`` first puts N undecodable payloads
on the state key.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from types import FrameType

from telemap.protocol import (
    EEState,
    Link,
    add_injection_arguments,
    add_session_arguments,
    injection_config_from_args,
    open_session,
    session_config_from_args,
    state_key,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--site", choices=("local", "remote"), required=True)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--duration", type=float, default=2.0)
    parser.add_argument("--wait-peer", type=float, default=0.0)
    parser.add_argument("--seqs", default="")
    parser.add_argument("--garbage", type=int, default=0)
    parser.add_argument("--linger", type=float, default=0.3)
    add_session_arguments(parser)
    add_injection_arguments(parser)
    args = parser.parse_args(argv)
    cfg = session_config_from_args(args)
    injection = injection_config_from_args(args)
    peer = "remote" if args.site == "local" else "local"

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    received: list[tuple[int, int]] = []
    with (
        open_session(cfg) as session,
        Link(session, cfg.session_name, args.site, peer, injection) as link,
    ):
        if args.wait_peer > 0 and not link.wait_for_peer(args.wait_peer):
            print("NO-PEER", flush=True)
            return 3
        print("READY", flush=True)
        if args.garbage:
            raw = session.declare_publisher(state_key(cfg.session_name, args.site))
            for k in range(args.garbage):
                raw.put(bytes([0xC1, k % 256]))
            raw.undeclare()
        seqs = [int(s) for s in args.seqs.split(",")] if args.seqs else None
        period_ns = int(1e9 / args.rate)
        count = len(seqs) if seqs is not None else int(args.duration * args.rate)
        t_next = time.monotonic_ns()
        last_peer_seq = -1
        for k in range(count):
            if stop.is_set():
                break
            now = time.monotonic_ns()
            if t_next > now:
                time.sleep((t_next - now) * 1e-9)
            t_next += period_ns
            got = link.latest_state()
            if got is not None and got[0].seq != last_peer_seq:
                last_peer_seq = got[0].seq
                received.append((got[0].seq, got[1]))
            echo_stamp, echo_age = link.echo()
            link.publish_state(
                EEState(
                    site=args.site,
                    seq=seqs[k] if seqs is not None else k,
                    stamp_ns=time.monotonic_ns(),
                    position_m=(0.001 * k, 0.0, 0.5),
                    orientation_wxyz=(1.0, 0.0, 0.0, 0.0),
                    echo_stamp_ns=echo_stamp,
                    echo_age_ns=echo_age,
                    sim_time_s=k / args.rate,
                )
            )
        # keep receiving for a moment (the peer may still be sending), unless stopped
        stop.wait(args.linger)
        snap = link.snapshot()
    print(json.dumps({"snapshot": snap, "received": received}), flush=True)
    return 0


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for explicit test endpoints)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


if __name__ == "__main__":
    sys.exit(main())
