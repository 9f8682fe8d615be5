"""Network namespaces for the multi-host tests: a router host and one host per site.

:func:`lab` makes three namespaces joined by two veth pairs, as two machines joined to a
router machine by their own links::

    <p>-local 198.18.1.1 ── 198.18.1.2 <p>-router 198.18.2.2 ── 198.18.2.1 <p>-remote

The addresses are from 198.18.0.0/15, the range set aside for network testing (RFC 2544),
and exist only inside these namespaces: no packet leaves them. Each namespace has its own
loopback up. Everything is removed again when the context exits (and namespaces of an
earlier run killed midway are removed at the next start: they carry the prefix).

What the tests do on the links: ``iptables`` in a site's namespace (random loss with
``-m statistic``, a cut with ``-j DROP``), a userspace delay proxy (``delay_proxy.py``) in
the router's namespace, and processes started with ``ip netns exec``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

PREFIX = "tmlab"
HERE = Path(__file__).resolve().parent

LINKS = {"local": ("198.18.1.1", "198.18.1.2"), "remote": ("198.18.2.1", "198.18.2.2")}
"""site -> (the site host's address, the router host's address on that link)."""


def unavailable() -> str | None:
    """Why namespaces cannot be used here, or None."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    for tool in ("ip", "iptables"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (apt-get install iproute2 iptables)"
    probe = f"{PREFIX}-probe-{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"ip netns add failed: {made.stderr.strip()}"
    ipt = subprocess.run(
        ["ip", "netns", "exec", probe, "iptables", "-L", "-n"], capture_output=True, text=True
    )
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    if ipt.returncode != 0:
        return f"iptables does not work in a namespace: {ipt.stderr.strip()}"
    return None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@dataclass(frozen=True)
class Lab:
    """The three namespaces of one test."""

    prefix: str

    def ns(self, host: str) -> str:
        """The namespace name of ``host`` (``router``, ``local`` or ``remote``)."""
        return f"{self.prefix}-{host}"

    def router_addr(self, site: str) -> str:
        """The router host's address on ``site``'s link."""
        return LINKS[site][1]

    def cmd(self, host: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside ``host``'s namespace."""
        return ["ip", "netns", "exec", self.ns(host), *argv]

    def run(self, host: str, *argv: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(self.cmd(host, argv), check=True, capture_output=True, text=True)

    def popen(self, host: str, argv: Sequence[str], **kw: object) -> subprocess.Popen[bytes]:
        return subprocess.Popen(self.cmd(host, argv), **kw)  # type: ignore[call-overload]

    def iptables(self, site: str, *rule: str) -> None:
        """An iptables command in ``site``'s namespace (e.g. ``"-A", "OUTPUT", ...``)."""
        self.run(site, "iptables", *rule)

    def cut(self, site: str) -> None:
        """Drop every packet on ``site``'s link, both ways (the cable pulled)."""
        for chain in ("INPUT", "OUTPUT"):
            self.iptables(
                site, "-A", chain, "-i" if chain == "INPUT" else "-o", "eth0", "-j", "DROP"
            )

    def restore(self, site: str) -> None:
        """Remove every rule of ``site``'s namespace (cut or loss)."""
        self.iptables(site, "-F")

    def loss(self, site: str, fraction: float) -> None:
        """Drop a random ``fraction`` of the packets ``site`` sends (``-m statistic``)."""
        self.iptables(
            site, "-A", "OUTPUT", "-o", "eth0", "-m", "statistic", "--mode", "random",
            "--probability", f"{fraction:.4f}", "-j", "DROP",
        )  # fmt: skip

    def delay_proxy(
        self, site: str, port: int, target_port: int, delay_ms: float, jitter_ms: float = 0.0
    ) -> subprocess.Popen[bytes]:
        """A delay proxy on the router host, on ``site``'s link, in front of the router."""
        argv = [
            sys.executable, str(HERE / "delay_proxy.py"),
            "--listen", f"{self.router_addr(site)}:{port}",
            "--target", f"{self.router_addr(site)}:{target_port}",
            "--delay-ms", str(delay_ms), "--jitter-ms", str(jitter_ms),
        ]  # fmt: skip
        proc = self.popen("router", argv, stdout=subprocess.PIPE)
        assert proc.stdout is not None
        line = proc.stdout.readline()
        if b"READY" not in line:
            proc.kill()
            raise RuntimeError(f"delay proxy did not start: {line!r}")
        return proc


def _cleanup(prefix: str) -> None:
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    for line in listed.splitlines():
        name = line.split()[0] if line.strip() else ""
        if name.startswith(prefix + "-"):
            subprocess.run(["ip", "netns", "del", name], capture_output=True)


@contextlib.contextmanager
def lab(tag: str = "") -> Iterator[Lab]:
    """Make the router, local and remote namespaces and their links; remove them after."""
    _cleanup(f"{PREFIX}{tag}")
    the = Lab(f"{PREFIX}{tag}{os.getpid() % 10000}")
    try:
        for host in ("router", "local", "remote"):
            _ip("netns", "add", the.ns(host))
            _ip("-n", the.ns(host), "link", "set", "lo", "up")
        for site, (site_addr, router_addr) in LINKS.items():
            peer = f"r-{site}"
            _ip("link", "add", "eth0", "netns", the.ns(site), "type", "veth", "peer", "name",
                peer, "netns", the.ns("router"))  # fmt: skip
            _ip("-n", the.ns(site), "addr", "add", f"{site_addr}/24", "dev", "eth0")
            _ip("-n", the.ns(site), "link", "set", "eth0", "up")
            _ip("-n", the.ns("router"), "addr", "add", f"{router_addr}/24", "dev", peer)
            _ip("-n", the.ns("router"), "link", "set", peer, "up")
        yield the
    finally:
        for host in ("router", "local", "remote"):
            subprocess.run(["ip", "netns", "del", the.ns(host)], capture_output=True)
