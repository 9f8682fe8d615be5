"""A seeded userspace TCP delay proxy: the network delay of the netns tests (no netem here).

Run as ``python tests/delay_proxy.py --listen HOST:PORT --target HOST:PORT --delay-ms 20
[--jitter-ms 2] [--seed 1]``. Every chunk read from one side of a connection is written to
the other side ``delay + jitter`` later, jitter drawn uniformly in ``[-jitter, +jitter]``
from a generator seeded per connection and direction. A TCP stream cannot reorder, so a
chunk is never released before the one read ahead of it (its release time is
``max(own, previous)``), as a real queue on a link behaves. Each direction of each
connection has a reader thread and a writer thread; closing either side closes both.

Prints ``READY`` once listening; stops on SIGINT/SIGTERM. Test tooling only: it listens on
the address given (an address inside a network namespace the test made) and connects only
to ``--target``.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import random
import signal
import socket
import sys
import threading
import time
from types import FrameType


def _addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host, int(port)


class _Direction:
    """One direction of one connection: read chunks, release each ``delay`` later, in order."""

    def __init__(
        self, src: socket.socket, dst: socket.socket, delay_s: float, jitter_s: float, seed: int
    ) -> None:
        self.src, self.dst = src, dst
        self.delay_s, self.jitter_s = delay_s, jitter_s
        self.rng = random.Random(seed)
        self.queue: collections.deque[tuple[float, bytes]] = collections.deque()
        self.cv = threading.Condition()
        self.closed = False
        self.last_release = 0.0

    def read(self) -> None:
        try:
            while True:
                data = self.src.recv(65536)
                if not data:
                    break
                jitter = self.rng.uniform(-self.jitter_s, self.jitter_s) if self.jitter_s else 0
                release = max(time.monotonic() + self.delay_s + jitter, self.last_release)
                self.last_release = release
                with self.cv:
                    self.queue.append((release, data))
                    self.cv.notify()
        except OSError:
            pass
        with self.cv:
            self.closed = True
            self.cv.notify()

    def write(self) -> None:
        try:
            while True:
                with self.cv:
                    while not self.queue and not self.closed:
                        self.cv.wait()
                    if not self.queue:
                        break
                    release, data = self.queue.popleft()
                wait = release - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                self.dst.sendall(data)
        except OSError:
            pass
        for s in (self.src, self.dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)


def serve(
    listen: tuple[str, int], target: tuple[str, int], delay_s: float, jitter_s: float, seed: int
) -> None:
    server = socket.create_server(listen, reuse_port=False)
    server.settimeout(0.2)
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    print("READY", flush=True)
    n = 0
    while not stop.is_set():
        try:
            client, _ = server.accept()
        except TimeoutError:
            continue
        try:
            upstream = socket.create_connection(target, timeout=5)
        except OSError:
            client.close()
            continue
        for s in (client, upstream):
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            s.settimeout(None)
        for k, (a, b) in enumerate(((client, upstream), (upstream, client))):
            d = _Direction(a, b, delay_s, jitter_s, seed * 1000 + 2 * n + k)
            threading.Thread(target=d.read, daemon=True).start()
            threading.Thread(target=d.write, daemon=True).start()
        n += 1
    server.close()


def main() -> int:
    p = argparse.ArgumentParser(prog="delay_proxy")
    p.add_argument("--listen", type=_addr, required=True)
    p.add_argument("--target", type=_addr, required=True)
    p.add_argument("--delay-ms", type=float, default=0.0)
    p.add_argument("--jitter-ms", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    serve(a.listen, a.target, a.delay_ms / 1e3, a.jitter_ms / 1e3, a.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
