"""The image's HEALTHCHECK: is this container's telemap process doing its network job?

- ``telemap router``: a socket listens on the router's port (``$TELEMAP_ROUTER_PORT``,
  default 7447);
- ``telemap local|remote``: the process runs and holds an established TCP connection to
  the router's port (a site that lost its router is unhealthy until it reconnects).

Reads ``/proc`` only (no tool, no network traffic of its own). Exit 0 healthy, 1 not.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

LISTEN, ESTABLISHED = "0A", "01"


def sockets() -> list[tuple[int, int, str]]:
    """(local port, remote port, state) of every TCP socket of this network namespace."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            out.append((int(f[1].rsplit(":", 1)[1], 16), int(f[2].rsplit(":", 1)[1], 16), f[3]))
    return out


def role() -> str:
    """The telemap subcommand of PID 1 (the container's main process)."""
    argv = Path("/proc/1/cmdline").read_bytes().split(b"\0")
    for arg in argv:
        if arg.decode(errors="replace") in ("router", "local", "remote"):
            return arg.decode()
    return "?"


def main() -> int:
    port = int(os.environ.get("TELEMAP_ROUTER_PORT", "7447"))
    who = role()
    socks = sockets()
    if who == "router":
        ok = any(lp == port and st == LISTEN for lp, _, st in socks)
    elif who in ("local", "remote"):
        ok = any(rp == port and st == ESTABLISHED for _, rp, st in socks)
    else:
        ok = False
    print(f"telemap healthcheck: {who} {'healthy' if ok else 'not connected'} (port {port})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
