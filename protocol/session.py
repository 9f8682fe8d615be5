"""Zenoh session setup from a validated :class:`SessionConfig` (the command-line options
that build one are in :mod:`telemap.protocol.session_args`).

Every telemap process opens its session through :func:`open_session`, which applies, in
this order: the optional Zenoh JSON5 config file (for everything telemap does not expose:
TLS, authentication, access control, ...), then the explicit options (mode, endpoints,
multicast scouting, lease). The lease is ~1 s: a frozen peer is declared dead after about
that long, a killed one as soon as its TCP link closes.

Network defaults (where the JSON5 file leaves Zenoh's own default):

1. A process listens on nothing unless given ``--listen`` (Zenoh's peer default is every
   interface, ``tcp/[::]:0``); the router listens on :data:`DEFAULT_ROUTER_ENDPOINT`.
2. Multicast and gossip scouting are off: processes only meet through explicit endpoints,
   so two sites connected to a router talk *through* it (a site given ``--connect`` runs
   in client mode unless ``--mode peer`` is asked for) and a policy on the router holds.
3. A lost connection is retried after 50 ms, then every 1.2× longer up to 200 ms
   (:data:`CONNECT_RETRY`; Zenoh's default is 1 s doubling up to 4 s), so sites are
   coupled again well within 1 s after a restarted router is back.

``low_latency`` (``--low-latency``) selects Zenoh's low-latency unicast transport: a put is
written to the socket by the calling thread, with no batching queue and no transmit task
between (about 40 µs less per trip between two Python processes here, see
``benchmarks/bench_lockstep.py``). It has one priority for everything (Zenoh requires its
QoS off with it) and no fragmentation, so every message must fit one batch (64 KiB; telemap's
largest, a lockstep frame, is kept within
:data:`telemap.protocol.lockstep.LOW_LATENCY_FRAME_BYTES`).
Both ends of a link must ask for it, or Zenoh keeps its ordinary transport. The lockstep
trials of ``telemap experiment`` use it (two peers on loopback, one key each way, nothing to
prioritise); real-time sites keep the ordinary transport, whose priorities they use.

A zenoh-python process with an open session and a Python callback subscriber may never
exit, so a session is always used as a context manager (``with open_session(cfg) as s:``)
or closed in ``finally``.
"""

from __future__ import annotations

import ipaddress
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from telemap.protocol.errors import ProtocolError
from telemap.protocol.keys import validate_session_name
from telemap.protocol.security import Security, check_site_endpoints

if TYPE_CHECKING:
    import zenoh

Mode = Literal["peer", "client", "router"]
MODES: tuple[Mode, ...] = ("peer", "client", "router")
_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "serial")

DEFAULT_SESSION_NAME = "default"
DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
CONNECT_RETRY = {"period_init_ms": 50, "period_max_ms": 200, "period_increase_factor": 1.2}
"""Zenoh ``connect/retry``: how soon a lost router (or peer) is tried again."""
_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
_HOSTNAME = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
                       r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")  # fmt: skip
_SHAPE = "tcp/127.0.0.1:7447"


def _check_ip_address(endpoint: str, address: str, name: str) -> None:
    """Refuse ``host:port`` addresses that cannot exist (bad IPv4 octet, port > 65535)."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or int(port) > 65535:
        raise ProtocolError(
            "value", f"{name} {endpoint!r}: the port must be 0..65535, as in {_SHAPE}"
        )
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1].split("%")[0])
        except ValueError:
            raise ProtocolError(
                "value", f"{name} {endpoint!r}: {host} is not an IPv6 address"
            ) from None
        return
    if re.fullmatch(r"[0-9.]+", host):
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise ProtocolError(
                "value", f"{name} {endpoint!r}: {host!r} is not an IPv4 address, as in {_SHAPE}"
            ) from None
        return
    if not _HOSTNAME.match(host):
        raise ProtocolError(
            "value", f"{name} {endpoint!r}: {host!r} is neither an IP address nor a host name"
        )


def validate_endpoint(endpoint: str, name: str = "endpoint") -> str:
    """Return ``endpoint`` if it is a Zenoh locator ``<proto>/<address>[?meta][#config]``.

    For the IP protocols the address must be ``host:port`` with a real IPv4 address (every
    octet ≤ 255), a bracketed IPv6 address or a host name, and a port ≤ 65535: an address
    that cannot exist is refused here, before any connection is attempted.

    Raises:
        ProtocolError: Naming the endpoint and showing an accepted form.
    """
    proto, sep, address = endpoint.partition("/") if isinstance(endpoint, str) else ("", "", "")
    if not sep or proto not in _PROTOCOLS or not address:
        raise ProtocolError(
            "value",
            f"{name} {endpoint!r} must look like {_SHAPE} "
            f"(protocol one of {', '.join(_PROTOCOLS)})",
        )
    if proto in _IP_PROTOCOLS:
        _check_ip_address(endpoint, re.split(r"[?#]", address, maxsplit=1)[0], name)
    return endpoint


@dataclass(frozen=True)
class SessionConfig:
    """How to open a Zenoh session.

    Attributes:
        mode: ``"peer"``, ``"client"`` (connects to a router only) or ``"router"``.
        connect: Endpoints to connect to, e.g. ``("tcp/127.0.0.1:7447",)``.
        listen: Endpoints to listen on; empty means none (unless the JSON5 file says).
        multicast_scouting: Discover peers by UDP multicast (off by default); gossip
            scouting (peers learning of each other through the router) is always off
            unless the JSON5 file turns it on.
        lease_s: Session lease [s]: how long a silent peer is considered alive.
        connect_timeout_s: In client mode, how long opening the session waits for a
            router to answer (retrying), so a site may start before its router; after
            that the open fails with the endpoints named. Once connected, a lost router
            is retried for ever (``connect/retry``).
        config_file: Optional Zenoh JSON5 configuration file applied first.
        session_name: Namespace of the key expressions (``telemap/<session_name>/...``).
        security: TLS, user/password and (router) access control from a ``telemap certs``
            directory (:class:`telemap.protocol.security.Security`), applied last; a
            secured site must be a client connecting over ``tls/`` with scouting off.
        low_latency: Zenoh's low-latency unicast transport (see the module docstring).
    """

    mode: Mode = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    lease_s: float = 1.0
    connect_timeout_s: float = 10.0
    config_file: Path | None = None
    session_name: str = DEFAULT_SESSION_NAME
    security: Security | None = None
    low_latency: bool = False

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ProtocolError("value", f"mode {self.mode!r} must be one of {list(MODES)}")
        object.__setattr__(self, "connect", tuple(validate_endpoint(e) for e in self.connect))
        object.__setattr__(self, "listen", tuple(validate_endpoint(e) for e in self.listen))
        if not isinstance(self.lease_s, (int, float)) or not (
            math.isfinite(self.lease_s) and 0.1 <= self.lease_s <= 3600.0
        ):
            raise ProtocolError("value", f"lease_s {self.lease_s!r} must be in [0.1, 3600] s")
        if not isinstance(self.connect_timeout_s, (int, float)) or not (
            math.isfinite(self.connect_timeout_s) and 0.0 <= self.connect_timeout_s <= 3600.0
        ):
            raise ProtocolError(
                "value", f"connect_timeout_s {self.connect_timeout_s!r} must be in [0, 3600] s"
            )
        if self.mode == "client" and not self.connect:
            raise ProtocolError(
                "value", "mode 'client' needs at least one --connect endpoint (a router)"
            )
        if self.config_file is not None:
            path = Path(self.config_file)
            if not path.is_file():
                raise ProtocolError("value", f"Zenoh config file {str(path)!r} does not exist")
            object.__setattr__(self, "config_file", path)
        validate_session_name(self.session_name)
        if type(self.low_latency) is not bool:
            raise ProtocolError("value", f"low_latency {self.low_latency!r} must be a bool")
        if self.security is not None and self.security.role != "router":
            if self.mode != "client":
                raise ProtocolError("value", "--secure: a secured site runs in client mode")
            check_site_endpoints(self.connect, self.listen, self.multicast_scouting)

    def _connect_timeout_ms(self) -> dict[str, int]:
        # Zenoh's defaults: a client tries once (0), peers and routers wait for ever (-1)
        return {"client": int(self.connect_timeout_s * 1000), "peer": -1, "router": -1}

    def to_zenoh(self) -> zenoh.Config:
        """Build the ``zenoh.Config``: the JSON5 file first, then these options on top.

        Raises:
            ProtocolError: The JSON5 file cannot be read or parsed by Zenoh.
        """
        import zenoh

        if self.config_file is not None:
            try:
                conf = zenoh.Config.from_json5(self.config_file.read_text())
            except (OSError, zenoh.ZError) as exc:
                raise ProtocolError(
                    "value", f"cannot load Zenoh config {str(self.config_file)!r}: {exc}"
                ) from None
        else:
            conf = zenoh.Config()
        default = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        # telemap's network defaults, where the file leaves Zenoh's (see the module docstring)
        for key, value in (
            ("listen/endpoints", list(self.listen)),
            ("scouting/gossip/enabled", False),
            ("connect/retry", CONNECT_RETRY),
            ("connect/timeout_ms", self._connect_timeout_ms()),
        ):
            if (self.listen and key == "listen/endpoints") or (
                conf.get_json(key) == default.get_json(key)
            ):
                conf.insert_json5(key, json.dumps(value))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        conf.insert_json5("transport/link/tx/lease", json.dumps(int(self.lease_s * 1000)))
        if self.low_latency:  # Zenoh refuses it with QoS on
            conf.insert_json5("transport/unicast/lowlatency", "true")
            conf.insert_json5("transport/unicast/qos/enabled", "false")
        if self.security is not None:
            self.security.apply(conf)
        return conf


def open_session(cfg: SessionConfig) -> zenoh.Session:
    """Open a Zenoh session; use it as a context manager so it is always closed.

    Raises:
        ProtocolError: Zenoh refused the configuration or an endpoint (e.g. port in use).
    """
    import zenoh

    conf = cfg.to_zenoh()
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        if cfg.mode == "client" and "Unable to connect" in str(exc):
            raise ProtocolError(
                "session",
                f"cannot open Zenoh session: no router accepted this client at "
                f"{', '.join(cfg.connect)} within {cfg.connect_timeout_s:g} s (is it running, "
                "and, secured, does it take this site's certificate and password? "
                "see --connect-timeout)",
            ) from None
        raise ProtocolError(
            "session",
            f"cannot open Zenoh session (mode={cfg.mode}, listen={list(cfg.listen)}, "
            f"connect={list(cfg.connect)}): {exc}",
        ) from None
