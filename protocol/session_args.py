"""The Zenoh session options every telemap command shares, and the config they build.

``--mode --connect --listen --config --session --lease --connect-timeout --scouting
--secure`` (the router: without ``--mode``/``--session``, with ``--secure-session`` and
``--no-mtls``); :func:`session_config_from_args` validates them into a
:class:`~telemap.protocol.session.SessionConfig`, each error naming the option.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from telemap.protocol.errors import ProtocolError
from telemap.protocol.keys import validate_session_name
from telemap.protocol.security import Security, secure_dir_from
from telemap.protocol.session import (
    DEFAULT_ROUTER_ENDPOINT,
    DEFAULT_SESSION_NAME,
    MODES,
    Mode,
    SessionConfig,
    validate_endpoint,
)

__all__ = ["add_session_arguments", "session_config_from_args"]


def add_session_arguments(parser: argparse.ArgumentParser, *, router: bool = False) -> None:
    """Add the Zenoh session options to ``parser``, for a site, a tool or the router.

    Args:
        parser: The parser to extend.
        router: For ``telemap router``, which *is* the router: no ``--mode`` (the mode is
            ``"router"``) and no ``--session`` (a router relays every key); ``--listen``
            says it defaults to :data:`DEFAULT_ROUTER_ENDPOINT` (which the router passes to
            :func:`session_config_from_args`). Otherwise the options are
            ``--mode --connect --listen --config --session --lease --scouting``.
    """
    g = parser.add_argument_group("Zenoh session")
    if router:
        parser.set_defaults(mode="router", session=DEFAULT_SESSION_NAME)
    else:
        g.add_argument(
            "--mode",
            choices=MODES,
            default=None,
            help="Zenoh mode (default: client when given --connect, so that all traffic "
            "goes through the router; otherwise peer)",
        )
    g.add_argument(
        "--connect",
        "-e",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=(
            "another router to connect to (repeatable)"
            if router
            else "endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)"
        ),
    )
    g.add_argument(
        "--listen",
        "-l",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=(
            f"endpoint to listen on (repeatable; default: {DEFAULT_ROUTER_ENDPOINT})"
            if router
            else "endpoint to listen on, e.g. tcp/127.0.0.1:7448 (repeatable)"
        ),
    )
    g.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="Zenoh JSON5 config file (TLS, auth, ...); the options above override it",
    )
    if not router:
        g.add_argument(
            "--session",
            default=DEFAULT_SESSION_NAME,
            metavar="NAME",
            help="namespace of the key expressions telemap/NAME/... "
            f"(default: {DEFAULT_SESSION_NAME})",
        )
    g.add_argument(
        "--lease",
        default="1s",
        metavar="DURATION",
        help="Zenoh session lease: a silent peer is dropped after this long (default: 1s)",
    )
    if not router:
        g.add_argument(
            "--connect-timeout",
            default="10s",
            metavar="DURATION",
            help="in client mode, how long to wait at start for the router to answer "
            "(default: 10s; start order does not matter within it)",
        )
    g.add_argument(
        "--low-latency",
        action="store_true",
        help="Zenoh's low-latency transport: no send queue, one priority, messages below "
        "64 KiB; the other end must ask for it too (telemap experiment's lockstep trials do)",
    )
    g.add_argument(
        "--scouting",
        action="store_true",
        help="enable UDP multicast scouting (off by default: use explicit endpoints)",
    )
    g.add_argument(
        "--secure",
        type=Path,
        default=None,
        metavar="DIR",
        help="TLS, password and (router) access control from DIR, as written by "
        "`telemap certs DIR` (default: $TELEMAP_SECURE if set); secrets are never options",
    )
    if router:
        g.add_argument(
            "--secure-session",
            default="*",
            metavar="NAME",
            help="with --secure: the one session the sites may use (default: any)",
        )
        g.add_argument(
            "--no-mtls",
            action="store_true",
            help="with --secure: do not ask clients for a certificate (password only)",
        )


def session_config_from_args(
    args: argparse.Namespace, *, default_listen: tuple[str, ...] = ()
) -> SessionConfig:
    """Build a validated :class:`SessionConfig` from :func:`add_session_arguments` options.

    Args:
        args: The parsed options.
        default_listen: The endpoints to listen on when no ``--listen`` was given (the
            router passes ``(DEFAULT_ROUTER_ENDPOINT,)``); empty leaves it to Zenoh.

    Raises:
        ProtocolError: A value is invalid; the message names it.
    """
    from telemap.errors import ConfigError
    from telemap.units import parse_duration_s

    try:
        lease_s = parse_duration_s(args.lease, name="--lease")
    except ConfigError as exc:
        raise ProtocolError("value", str(exc)) from None
    if not 0.1 <= lease_s <= 3600.0:
        raise ProtocolError("value", f"--lease {args.lease!r}: must be in [100ms, 3600s]")
    connect_timeout_s = 10.0
    if getattr(args, "connect_timeout", None) is not None:
        try:
            connect_timeout_s = parse_duration_s(args.connect_timeout, name="--connect-timeout")
        except ConfigError as exc:
            raise ProtocolError("value", str(exc)) from None
        if not 0.0 <= connect_timeout_s <= 3600.0:
            raise ProtocolError(
                "value", f"--connect-timeout {args.connect_timeout!r}: must be in [0s, 3600s]"
            )
    for option, endpoints in (("--connect", args.connect), ("--listen", args.listen)):
        for endpoint in endpoints:
            validate_endpoint(endpoint, option)
    if args.config is not None and not Path(args.config).is_file():
        raise ProtocolError(
            "value", f"--config {str(args.config)!r}: no such file (expected a Zenoh JSON5 file)"
        )
    try:
        validate_session_name(args.session)
    except ProtocolError as exc:
        raise ProtocolError("value", f"--session: {exc}") from None
    secure_session = getattr(args, "secure_session", "*")
    if secure_session != "*":  # checked with or without --secure ($TELEMAP_SECURE may set it)
        try:
            validate_session_name(secure_session)
        except ProtocolError:
            raise ProtocolError(
                "value",
                f"--secure-session {secure_session!r}: expected * (any session) or a session "
                "name of 1-64 characters among letters, digits, '_', '-', '.'",
            ) from None
    mode: Mode = args.mode or ("client" if args.connect else "peer")
    security = None
    secure_dir = secure_dir_from(getattr(args, "secure", None))
    if secure_dir is not None:
        role = "router" if mode == "router" else getattr(args, "command", None)
        if role not in ("router", "local", "remote"):
            raise ProtocolError("value", "--secure is for telemap router, local and remote")
        security = Security(
            secure_dir,
            role,
            session=secure_session,
            mtls=not getattr(args, "no_mtls", False),
        )
    return SessionConfig(
        mode=mode,
        connect=tuple(args.connect),
        listen=tuple(args.listen) or default_listen,
        multicast_scouting=bool(args.scouting),
        lease_s=lease_s,
        connect_timeout_s=connect_timeout_s,
        config_file=args.config,
        session_name=args.session,
        security=security,
        low_latency=bool(getattr(args, "low_latency", False)),
    )
