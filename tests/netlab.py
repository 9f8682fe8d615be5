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
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from telemap.cli.processes import stop_process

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
        """Drop every packet on ``site``'s link, both ways at once (the cable pulled).

        One ``iptables-restore`` transaction: with two ``iptables`` calls the link would
        be cut one way for as long as the second call takes to start (tens of ms under
        load), and a site could tell its peer that it holds before the cut is whole.
        """
        rules = "*filter\n-A INPUT -i eth0 -j DROP\n-A OUTPUT -o eth0 -j DROP\nCOMMIT\n"
        subprocess.run(
            self.cmd(site, ["iptables-restore", "--noflush"]), input=rules, check=True,
            capture_output=True, text=True,
        )  # fmt: skip

    def restore(self, site: str) -> None:
        """Remove every rule of ``site``'s namespace (cut or loss)."""
        self.iptables(site, "-F")

    def loss(self, site: str, fraction: float) -> None:
        """Drop a random ``fraction`` of the packets ``site`` sends (``-m statistic``)."""
        self.iptables(
            site, "-A", "OUTPUT", "-o", "eth0", "-m", "statistic", "--mode", "random",
            "--probability", f"{fraction:.4f}", "-j", "DROP",
        )  # fmt: skip

    def dropped_packets(self, site: str) -> int:
        """Packets the ``DROP`` rules in ``site``'s namespace dropped (iptables' counters)."""
        total = 0
        for chain in ("INPUT", "OUTPUT"):
            listing = self.run(site, "iptables", "-L", chain, "-v", "-n", "-x").stdout
            for line in listing.splitlines()[2:]:
                fields = line.split()
                if len(fields) > 2 and fields[2] == "DROP":
                    total += int(fields[0])
        return total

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


class Log:
    """A process's output file, read as it grows: each line stamped with when it was seen.

    A thread polls the file every 5 ms, so :attr:`lines` holds ``(monotonic s, line)``;
    the stamps are when the line reached the file (within the poll), for measurements
    that want a wall-clock time next to the events' own simulated-time stamps.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.lines: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._follow, daemon=True)
        self._thread.start()

    def _follow(self) -> None:
        pos, tail = 0, b""
        while not self._stop.is_set():
            if self.path.exists():
                with open(self.path, "rb") as f:
                    f.seek(pos)
                    data = f.read()
                pos += len(data)
                now = time.monotonic()
                *done, tail = (tail + data).split(b"\n")
                self.lines.extend((now, raw.decode(errors="replace")) for raw in done)
            self._stop.wait(0.005)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()

    def mark(self) -> int:
        """The number of lines seen so far: pass it as ``after`` to look only at newer ones."""
        return len(self.lines)

    def find(self, text: str, after: int = 0) -> int | None:
        """Index of the first line from ``after`` on that contains ``text``, or None."""
        for i in range(after, len(self.lines)):
            if text in self.lines[i][1]:
                return i
        return None

    def wait(self, text: str, after: int = 0, timeout_s: float = 60.0) -> int:
        """Wait for a line containing ``text`` (from line ``after`` on); its index."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = self.find(text, after)
            if found is not None:
                return found
            time.sleep(0.01)
        shown = "\n".join(line for _, line in self.lines[after:][-40:])
        raise AssertionError(f"{text!r} not in {self.path} within {timeout_s} s:\n{shown}")

    def texts(self, after: int = 0) -> list[str]:
        return [line for _, line in self.lines[after:]]


PHASE = re.compile(r"\[t=\s*([0-9.]+)s\] (\w+) -> (\w+) \(([^;)]*)")
"""A site's phase change event: sim time, from, to, cause."""


def phases(lines: Sequence[str]) -> list[tuple[float, str, str, str]]:
    """The phase changes among a site's event lines: ``(t [s], from, to, cause)``."""
    out = []
    for line in lines:
        m = PHASE.search(line)
        if m:
            out.append((float(m.group(1)), m.group(2), m.group(3), m.group(4)))
    return out


def telemap(*args: str) -> list[str]:
    """The command line of ``telemap ARGS`` with this interpreter."""
    return [sys.executable, "-m", "telemap", *args]


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONUNBUFFERED="1")


class Rig:
    """A ``telemap router`` in the router namespace and the two sites in theirs.

    The router listens on ``tcp/0.0.0.0:<port>`` inside its namespace (both of its link
    addresses); each site runs in client mode (``--mode client``, as in production) and
    connects to the router's address on its own link, or to a delay proxy's port there.
    Every output goes to ``<run_dir>/<process>.log``, followed by a :class:`Log`.
    """

    def __init__(self, lab: Lab, run_dir: Path, session: str, port: int = 7447) -> None:
        self.lab, self.run_dir, self.session, self.port = lab, run_dir, session, port
        run_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: dict[str, Log] = {}

    def _start(self, name: str, host: str, argv: Sequence[str]) -> subprocess.Popen[bytes]:
        path = self.run_dir / f"{name}.log"
        if name not in self.logs:
            self.logs[name] = Log(path)
        with open(path, "ab") as out:  # the child keeps its own copy
            proc = self.lab.popen(host, argv, env=_env(), stdout=out, stderr=subprocess.STDOUT)
        self.procs[name] = proc
        return proc

    def start_router(self, timeout_s: float = 60.0) -> float:
        """Start the router (again) and wait until it listens; when it did (monotonic s)."""
        mark = self.logs["router"].mark() if "router" in self.logs else 0
        self._start("router", "router", telemap("router", "--listen", f"tcp/0.0.0.0:{self.port}"))
        i = self.logs["router"].wait("listening on", after=mark, timeout_s=timeout_s)
        return self.logs["router"].lines[i][0]

    def kill_router(self) -> float:
        """``kill -9`` the router; when it was dead (monotonic s)."""
        proc = self.procs["router"]
        proc.kill()
        proc.wait()
        return time.monotonic()

    def start_site(self, site: str, *args: str, port: int | None = None) -> None:
        """Start ``telemap <site>`` in client mode on its link (to ``port``: a proxy)."""
        endpoint = f"tcp/{self.lab.router_addr(site)}:{port or self.port}"
        self._start(site, site, telemap(
            site, "--mode", "client", "--connect", endpoint, "--session", self.session,
            "--run-dir", str(self.run_dir), "--run-id", self.session, "--no-record", *args,
        ))  # fmt: skip

    def wait_exit(self, site: str, timeout_s: float = 120.0) -> int:
        return self.procs[site].wait(timeout=timeout_s)

    def stop(self, name: str, timeout_s: float = 20.0) -> int:
        """SIGINT ``name`` and wait (SIGKILL after ``timeout_s``); its exit code."""
        return stop_process(self.procs[name], timeout_s)

    def summary(self, site: str) -> Any:
        """The site's summary, ``<run_dir>/<site>.json``."""
        return json.loads((self.run_dir / f"{site}.json").read_text())

    def close(self) -> None:
        """Stop every process still running (sites first), stop following the logs."""
        for name in ("local", "remote", "router"):
            if name in self.procs:
                self.stop(name, timeout_s=10.0)
        for log in self.logs.values():
            log.close()
