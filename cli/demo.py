"""``telemap demo``: the main job — a router and both sites as separate processes on loopback.

It picks a free port, starts ``telemap router`` there, then ``telemap local`` (with the
virtual operator) and ``telemap remote`` connected to it, with the injected latency, jitter
and loss of each direction passed to the sending site. Both sites run for ``--duration``
seconds of their own loop, write their recordings and summaries into ``runs/<name>/``, and
exit; the demo then merges the summaries into ``runs/<name>/summary.json``, prints a
summary and stops the router. Ctrl-C stops everything cleanly.

``--secure [DIR]`` runs the same on ``tls/127.0.0.1:PORT``, secured as a deployment is
(see ``telemap certs`` and :mod:`telemap.protocol.security`): the router with ``--secure
DIR --secure-session <the demo's session>`` (TLS asking for client certificates unless
``--no-mtls``, the sites' passwords, access control denying by default), the sites with
``--secure DIR``. ``DIR`` defaults to ``$TELEMAP_SECURE``, as for the router and the sites;
with neither, the demo makes a throw-away set in ``runs/<name>/private/`` (mode 0700, every
file 0600) and removes it at the end. The summary says whether and how the run was secured.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import socket
import ssl
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from telemap.core.recording.config import require_viewer_display
from telemap.errors import ConfigError
from telemap.signals import stop_on_signals
from telemap.units import parse_duration_s, parse_fraction

MAPPINGS = ("locally-linear", "diffeomorphic", "direct")
DIRECTIONS = {"local": "l2r", "remote": "r2l"}  # each site injects on what it sends
STARTUP_TIMEOUT_S = 60.0
HOST = "127.0.0.1"
"""The loopback address of the demo's router (``telemap certs`` makes it valid for it)."""
THROW_AWAY = "throw-away"
"""The origin of a set the demo makes itself: a bare ``--secure`` (no DIR, which argparse
gives as ``True``, a const it does not pass to ``type``) without ``$TELEMAP_SECURE``."""
PRIVATE = "private"
"""The run's folder for a throw-away set of certificates (removed at the end)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``telemap demo``."""
    from telemap.robot import SCENARIOS

    parser.add_argument(
        "--scenario", default="pick-and-place", choices=sorted(SCENARIOS), help="the task"
    )
    parser.add_argument(
        "--mapping", default="locally-linear", choices=MAPPINGS,
        help="workspace mapping: the paper's locally linear one, or a baseline",
    )  # fmt: skip
    parser.add_argument("--duration", default="30s", help="run time of each site (e.g. 30s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of operator, noise and link")
    for name, what in (
        ("latency", "constant one-way delay, e.g. 20ms"),
        ("jitter", "delay jitter, e.g. 2ms"),
        ("loss", "random loss, e.g. 5%%"),
    ):
        parser.add_argument(f"--{name}", default=None, help=f"{what}, both directions")
        parser.add_argument(f"--{name}-l2r", default=None, help=f"{what}, local to remote only")
        parser.add_argument(f"--{name}-r2l", default=None, help=f"{what}, remote to local only")
    parser.add_argument(
        "--jitter-dist", default="uniform", choices=("uniform", "normal"),
        help="jitter distribution: uniform (± jitter) or normal (std = jitter)",
    )  # fmt: skip
    parser.add_argument("--outage", default=None, help="blackouts both ways, e.g. 200ms/5s")
    parser.add_argument("--name", default=None, help="run name: results go to <runs-dir>/<name>")
    parser.add_argument("--runs-dir", type=Path, default=Path("runs"), help="where runs go")
    parser.add_argument(
        "--record", type=Path, default=None, help="directory for the .rrd files (default: run)"
    )
    parser.add_argument("--no-record", action="store_true", help="write no Rerun recording")
    parser.add_argument("--spawn-viewer", action="store_true", help="open a live Rerun viewer")
    parser.add_argument("--connect", default=None, metavar="URL", help="stream to a viewer")
    parser.add_argument("--session", default=None, help="key-expression namespace")
    parser.add_argument("--watchdog", default="50ms", help="peer silence before holding")
    parser.add_argument(
        "--clock",
        default="realtime",
        choices=("realtime", "lockstep"),
        help="realtime: both sites on the wall clock; lockstep: control ticks in step "
        "(deterministic: same options and seed, same results; faster than real time)",
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="run both sites' loops under SCHED_FIFO with memory locked (see telemap local)",
    )
    parser.add_argument(
        "--secure", nargs="?", type=Path, const=True, default=None, metavar="DIR",
        help="run secured on tls/127.0.0.1: TLS with client certificates, the sites' "
        "passwords and the router's deny-by-default access control for the demo's session, "
        "from DIR as written by `telemap certs DIR` (default: $TELEMAP_SECURE if set); a "
        "bare --secure without $TELEMAP_SECURE makes a throw-away set in "
        f"<runs-dir>/<name>/{PRIVATE}/ (mode 0700) and removes it at the end",
    )  # fmt: skip
    parser.add_argument(
        "--no-mtls", action="store_true",
        help="with --secure: the router asks no client certificate (passwords only)",
    )  # fmt: skip
    parser.add_argument(
        "--passivity", default="none", choices=("none", "tdpa"),
        help="stability layer of both sites: none (the plain coupling) or tdpa (time "
        "domain passivity, see telemap local --help)",
    )  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="print only the summary")


@dataclass(frozen=True)
class Secured:
    """How a secured demo runs.

    Attributes:
        directory: The ``telemap certs`` directory; None: a throw-away set, made at start.
        origin: Where it comes from: ``--secure``, ``$TELEMAP_SECURE`` or ``throw-away``.
        mtls: The router asks every site for a certificate signed by the CA.
    """

    directory: Path | None
    origin: str
    mtls: bool


def secured_from_args(args: argparse.Namespace) -> Secured | None:
    """``--secure DIR``, a bare ``--secure`` or ``$TELEMAP_SECURE``; None: plain TCP.

    Raises:
        ConfigError: ``--no-mtls`` without security.
    """
    from telemap.protocol.security import ENV_DIR, secure_dir_from

    mtls = not args.no_mtls
    if isinstance(args.secure, Path):
        return Secured(args.secure, "--secure", mtls)
    env = secure_dir_from(None)
    if env is not None:
        return Secured(env, f"${ENV_DIR}", mtls)
    if args.secure is True:
        return Secured(None, THROW_AWAY, mtls)
    if args.no_mtls:
        raise ConfigError("--no-mtls: only with --secure (without it the demo runs plain TCP)")
    return None


def _direction_value(args: argparse.Namespace, name: str, direction: str) -> str | None:
    value: str | None = getattr(args, f"{name}_{direction}")
    return value if value is not None else getattr(args, name)


def _option_of(args: argparse.Namespace, name: str, direction: str) -> str:
    """The demo option that set ``name`` for ``direction`` (for the message)."""
    own = getattr(args, f"{name}_{direction}") is not None
    return f"--{name}-{direction}" if own else f"--{name}"


def _check(
    args: argparse.Namespace, run_dir: Path, session: str, secured: Secured | None = None
) -> None:
    """Validate every value before any process starts (one clear line per bad value).

    The demo's own options first, then the secure directory (:func:`check_secured`), then
    both sites' whole command lines through the sites' own parser and checks
    (:func:`telemap.cli.runner.prepare_site`), so that a value a site would refuse is
    refused here, before anything runs or is written.
    """
    from telemap.cli import build_parser
    from telemap.cli.runner import prepare_site

    parse_duration_s(args.duration, name="--duration")
    for direction in DIRECTIONS.values():
        for name in ("latency", "jitter"):
            v = _direction_value(args, name, direction)
            if v is not None:
                parse_duration_s(v, default_unit="ms", name=_option_of(args, name, direction))
        loss = _direction_value(args, "loss", direction)
        if loss is not None:
            parse_fraction(loss, name=_option_of(args, "loss", direction))
    if args.spawn_viewer:
        require_viewer_display("--connect URL")
    if args.connect is not None and not args.connect.startswith(
        ("rerun://", "rerun+http://", "rerun+https://")
    ):
        raise ConfigError(
            f"--connect {args.connect!r}: expected a Rerun gRPC URL such as "
            "rerun+http://127.0.0.1:9876/proxy"
        )
    if args.name is not None and (not args.name or "/" in args.name or args.name.startswith(".")):
        raise ConfigError(f"--name {args.name!r}: use a plain directory name")
    if args.session is not None and not args.session.replace("-", "").replace("_", "").isalnum():
        raise ConfigError(f"--session {args.session!r}: use letters, digits, - and _")
    for option, path in (("--runs-dir", args.runs_dir), ("--record", args.record)):
        if path is not None and path.exists() and not path.is_dir():
            raise ConfigError(f"{option} {str(path)!r}: exists and is not a directory")
    endpoint = f"{'tcp' if secured is None else 'tls'}/{HOST}:7447"
    directory = None
    if secured is not None:
        check_secured(secured, session)
        directory = secured.directory
    for site in DIRECTIONS:
        argv = site_argv(args, site, endpoint, run_dir, "check", session, secure=directory)[3:]
        prepare_site(build_parser(argv).parse_args(argv), site)


def check_secured(secured: Secured, session: str) -> None:
    """The secure directory holds every file the router and both sites read, and they fit.

    Each role's key belongs to its certificate, every certificate is signed by ``ca.pem``
    and the router's is valid for :data:`HOST`; each site has its own password file (the
    demo runs both sites, so one ``$TELEMAP_PASSWORD`` cannot serve, and it is not passed
    on). For a throw-away set: the package that makes it is installed.

    Raises:
        ConfigError, ProtocolError: One line naming ``--secure`` and the directory.
    """
    from telemap.protocol.security import FILES, Security

    if secured.directory is None:
        try:
            import cryptography  # noqa: F401
        except ImportError:
            raise ConfigError(
                "--secure: a throw-away set needs the cryptography package (pip install "
                "'telemap[secure]'), or give --secure DIR"
            ) from None
        return
    directory = secured.directory
    Security(directory, "router", session=session, mtls=secured.mtls)
    option = f"--secure {str(directory)!r}"
    for site in DIRECTIONS:
        Security(directory, site)
        if not (directory / FILES[f"{site}_password"]).is_file():
            raise ConfigError(
                f"{option} has no {FILES[f'{site}_password']} (the demo runs both sites, "
                "each with its own password file; $TELEMAP_PASSWORD is not passed on)"
            )
    for role in ("router", *DIRECTIONS):
        try:
            tls_context(directory, role)
        except (OSError, ssl.SSLError) as exc:
            raise ConfigError(
                f"{option}: {role}.pem, {role}.key and ca.pem do not load together ({exc})"
            ) from None
    _check_certificates(directory, option)


def _check_certificates(directory: Path, option: str) -> None:
    """Every certificate is signed by ``ca.pem``; the router's is valid for :data:`HOST`.

    Needs the cryptography package; without it zenoh checks the same at connect time.
    """
    import ipaddress

    try:
        from cryptography import x509
    except ImportError:
        return
    ca = x509.load_pem_x509_certificate((directory / "ca.pem").read_bytes())
    for role in ("router", *DIRECTIONS):
        cert = x509.load_pem_x509_certificate((directory / f"{role}.pem").read_bytes())
        try:
            cert.verify_directly_issued_by(ca)
        except Exception:  # ValueError, TypeError, InvalidSignature: all mean "not by ca.pem"
            raise ConfigError(f"{option}: {role}.pem is not signed by its ca.pem") from None
        if role == "router":
            try:
                san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName)
                ips = san.value.get_values_for_type(x509.IPAddress)
            except x509.ExtensionNotFound:
                ips = []
            if ipaddress.ip_address(HOST) not in ips:
                raise ConfigError(
                    f"{option}: router.pem is not valid for {HOST}, where the demo's router "
                    "listens (telemap certs DIR makes one that is)"
                )


def tls_context(directory: Path, role: str) -> ssl.SSLContext:
    """A TLS client context trusting ``ca.pem`` and presenting ``<role>.pem``.

    Raises:
        OSError, ssl.SSLError: A file is missing, unreadable or does not fit.
    """
    ctx = ssl.create_default_context(cafile=str(directory / "ca.pem"))
    ctx.load_cert_chain(directory / f"{role}.pem", directory / f"{role}.key")
    return ctx


def make_throw_away(directory: Path) -> list[Path]:
    """Write a throw-away ``telemap certs`` set into ``directory`` (mode 0700, files 0600).

    Returns:
        The files written (to remove at the end).

    Raises:
        ConfigError: The directory cannot be made or written.
    """
    from telemap.cli.certs import make

    try:
        directory.mkdir(mode=0o700, exist_ok=True)
        directory.chmod(0o700)  # whatever the umask, or an older folder's mode
        written = make(directory, [], force=True)
        for path in written:
            path.chmod(0o600)
    except OSError as exc:
        raise ConfigError(
            f"--secure: cannot write a throw-away set to {str(directory)!r} ({exc.strerror})"
        ) from None
    return written


def remove_throw_away(directory: Path, written: list[Path]) -> None:
    """Remove the throw-away set's files, and its folder if nothing else is in it."""
    for path in written:
        path.unlink(missing_ok=True)
    with contextlib.suppress(OSError):  # not empty: someone else's files stay
        directory.rmdir()


def child_env() -> dict[str, str]:
    """Environment for the router and site processes: they import the telemap we run.

    ``python -m`` puts the working directory first on ``sys.path``, so a child started in a
    directory holding a ``telemap`` folder (or any module named like one of our
    dependencies) would import that instead of the installed namespace. ``PYTHONSAFEPATH``
    (Python >= 3.11) keeps the working directory off the path; the installed ``telemap``
    (editable or not) is found through site-packages like in this process.
    """
    return dict(os.environ, PYTHONUNBUFFERED="1", PYTHONSAFEPATH="1")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def site_argv(
    args: argparse.Namespace,
    site: str,
    endpoint: str,
    run_dir: Path,
    run_id: str,
    session: str,
    *,
    secure: Path | None = None,
) -> list[str]:
    """The command line of one site process (with ``secure``: ``--secure secure``)."""
    direction = DIRECTIONS[site]
    argv = [
        sys.executable, "-m", "telemap", site,
        "--scenario", args.scenario,
        "--mapping", args.mapping,
        f"--duration={args.duration}",
        "--seed", str(args.seed),
        f"--session={session}",
        "--connect", endpoint,  # client mode: everything goes through the router
        *(["--secure", str(secure)] if secure is not None else []),
        "--run-dir", str(run_dir),
        "--run-id", run_id,
        f"--watchdog={args.watchdog}",
        "--jitter-dist", args.jitter_dist,
        "--injection-seed", str(2 * args.seed + (0 if site == "local" else 1)),
    ]  # fmt: skip
    for name in ("latency", "jitter", "loss"):
        value = _direction_value(args, name, direction)
        if value is not None:
            argv += [f"--{name}={value}"]
    if args.outage:
        argv += [f"--outage={args.outage}"]
    if args.realtime:
        argv += ["--realtime"]
    if args.clock != "realtime":
        argv += ["--clock", args.clock]
    passivity = getattr(args, "passivity", "none")
    if passivity != "none":
        argv += ["--passivity", passivity]
    if args.no_record:
        argv += ["--no-record"]
    elif args.record is not None:
        argv += ["--record", str(args.record / f"{site}.rrd")]
    if args.connect:
        argv += ["--connect-viewer", args.connect]
    if site == "local":
        argv += ["--operator", "virtual"]
        if args.spawn_viewer:
            argv += ["--spawn-viewer"]
    elif args.spawn_viewer:
        argv += ["--connect-viewer", args.connect or "rerun+http://127.0.0.1:9876/proxy"]
    return argv


def stop_process(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int:
    """SIGINT ``proc``, wait up to ``timeout_s`` [s], SIGKILL it if still there; its exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


def _wait_ready(
    proc: subprocess.Popen[bytes], port: int, timeout_s: float, tls: ssl.SSLContext | None = None
) -> None:
    """Wait until the router on ``port`` answers (with ``tls``: completes a TLS handshake).

    Raises:
        ConfigError: The router exited, did not listen in time, or its certificate was
            refused.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ConfigError(f"the router exited with code {proc.returncode} before listening")
        if _answers(port, tls):
            return
        time.sleep(0.05)
    raise ConfigError(f"the router did not listen on port {port} within {timeout_s:.0f} s")


def _answers(port: int, tls: ssl.SSLContext | None) -> bool:
    """The router accepts a connection on ``port``; with ``tls`` it also completes a TLS
    handshake (a connection closed before it would log a warning in the router)."""
    try:
        with socket.create_connection((HOST, port), timeout=5.0) as s:
            if tls is not None:
                with tls.wrap_socket(s, server_hostname=HOST):
                    pass
    except ssl.SSLCertVerificationError as exc:
        raise ConfigError(
            f"the router's TLS certificate was refused: {exc.verify_message}"
        ) from None
    except OSError:
        return False
    return True


def run(args: argparse.Namespace) -> int:
    """Run the demo; returns 0 when both sites ran and exited cleanly.

    Every value is checked first (exit 2, one line, nothing started and nothing written).
    """
    from telemap.core.options import make_dir
    from telemap.protocol.security import ENV_DIR, ENV_PASSWORD

    duration_s = parse_duration_s(args.duration, name="--duration")
    name = args.name or time.strftime(f"{args.scenario}-{args.mapping}-%Y%m%d-%H%M%S")
    run_dir = args.runs_dir / name
    session = args.session or f"demo{uuid.uuid4().hex[:6]}"
    secured = secured_from_args(args)
    _check(args, run_dir, session, secured)
    make_dir(run_dir, "--runs-dir")
    if args.record is not None:
        make_dir(args.record, "--record")
    run_id = f"{name}-{uuid.uuid4().hex[:8]}"
    port = free_port()
    endpoint = f"{'tcp' if secured is None else 'tls'}/{HOST}:{port}"
    env = child_env()
    router = [sys.executable, "-m", "telemap", "router", "--listen", endpoint]
    secure = None if secured is None else secured.directory
    if secured is not None:
        if env.pop(ENV_PASSWORD, None) and not args.quiet:
            print(
                f"telemap demo: ${ENV_PASSWORD} is not passed on: each site logs in with "
                "its own <site>.password",
                file=sys.stderr,
            )
        env.pop(ENV_DIR, None)  # the children are told --secure explicitly
    throw_away: list[Path] = []
    out = subprocess.DEVNULL if args.quiet else None
    procs: dict[str, subprocess.Popen[bytes]] = {}
    codes: dict[str, int] = {}
    with stop_on_signals() as stop:
        try:
            tls = None
            if secured is not None:
                if secure is None:
                    secure = run_dir / PRIVATE
                    throw_away = make_throw_away(secure)
                    if not args.quiet:
                        print(
                            "telemap demo: secured with a throw-away CA, certificates and "
                            f"passwords in {secure}/ (mode 0700, files 0600), removed at the end",
                            flush=True,
                        )
                router += ["--secure", str(secure), "--secure-session", session]
                router += [] if secured.mtls else ["--no-mtls"]
                tls = tls_context(secure, "local")
            procs["router"] = subprocess.Popen(
                router + (["--realtime"] if args.realtime else []), env=env, stdout=out
            )
            _wait_ready(procs["router"], port, STARTUP_TIMEOUT_S, tls)
            for site in ("remote", "local"):
                argv = site_argv(args, site, endpoint, run_dir, run_id, session, secure=secure)
                procs[site] = subprocess.Popen(argv, env=env, stdout=out)
            deadline = time.monotonic() + duration_s + STARTUP_TIMEOUT_S
            while not stop.stop and any(procs[s].poll() is None for s in ("local", "remote")):
                if time.monotonic() > deadline:
                    print("telemap demo: a site overran its duration; stopping", file=sys.stderr)
                    break
                time.sleep(0.05)
        finally:
            for site in ("local", "remote", "router"):
                if site in procs:
                    codes[site] = stop_process(procs[site])
            if throw_away and secure is not None:
                remove_throw_away(secure, throw_away)
    interrupted = stop.stop
    security = None
    if secured is not None:
        security = {
            "tls": True,
            "mtls": secured.mtls,
            "passwords": True,
            "access_control": "deny-by-default",
            "session": session,
            "certificates": str(secure),
            "origin": secured.origin,
            "removed": bool(throw_away),
        }
    summary = merge_summaries(run_dir, args, codes, router=endpoint, security=security)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print_summary(summary, run_dir)
    if interrupted:
        return 130
    return 0 if codes.get("local") == 0 and codes.get("remote") == 0 else 1


def _injected_ms(args: argparse.Namespace, direction: str) -> float:
    value = _direction_value(args, "latency", direction)
    return 0.0 if value is None else parse_duration_s(value, default_unit="ms") * 1e3


def merge_summaries(
    run_dir: Path,
    args: argparse.Namespace,
    codes: dict[str, int],
    *,
    router: str | None = None,
    security: dict[str, Any] | None = None,
) -> Any:
    """Merge ``local.json`` and ``remote.json`` (written by the sites) into one summary.

    Args:
        run_dir: Where the sites wrote them.
        args: The demo's options.
        codes: Each process's exit code.
        router: The router's endpoint.
        security: How the run was secured (None: plain TCP), see :func:`run`.
    """
    sites: dict[str, Any] = {}
    for site in ("local", "remote"):
        path = run_dir / f"{site}.json"
        sites[site] = json.loads(path.read_text()) if path.exists() else {}
    from telemap.core.summary import stability_object

    local, remote = sites["local"], sites["remote"]
    dropped: dict[str, int] = {}
    for s in (local, remote):
        for reason, n in s.get("dropped", {}).items():
            dropped[reason] = dropped.get(reason, 0) + int(n)
    return {
        "duration_s": max(local.get("duration_s", 0.0), remote.get("duration_s", 0.0)),
        "scenario": args.scenario,
        "mapping": args.mapping,
        "seed": args.seed,
        "tracking_error_rms_m": remote.get("tracking_error_rms_m", math.nan),
        "tracking_error_max_m": remote.get("tracking_error_max_m", math.nan),
        "latency_ms": {
            "local_to_remote": remote.get("latency_from_peer_ms", {}),
            "remote_to_local": local.get("latency_from_peer_ms", {}),
        },
        "round_trip_ms": local.get("round_trip_ms", {}),
        "injected_latency_ms": {
            "local_to_remote": _injected_ms(args, "l2r"),
            "remote_to_local": _injected_ms(args, "r2l"),
        },
        "dropped": dropped,
        "holds": {"local": local.get("holds", 0), "remote": remote.get("holds", 0)},
        "task": remote.get("task", {"completed": False, "progress": 0.0, "duration_s": None}),
        "exit_codes": codes,
        "router": router,
        "secure": security is not None,
        "security": security,
        "stability": stability_object(local, remote, getattr(args, "passivity", "none")),
        "sites": sites,
    }


def _fmt(value: Any, scale: float = 1.0, unit: str = "") -> str:
    if isinstance(value, (int, float)) and math.isfinite(value):
        return f"{value * scale:.2f}{unit}"
    return "n/a"


def print_summary(summary: Any, run_dir: Path) -> None:
    """Print the run's summary in a few lines."""
    task = summary["task"]
    lat = summary["latency_ms"]
    inj = summary["injected_latency_ms"]
    print(f"\ntelemap demo: {summary['scenario']} with the {summary['mapping']} mapping")
    print(
        f"  task        completed={task.get('completed')} progress={_fmt(task.get('progress'))}"
        f" time={_fmt(task.get('duration_s'), unit=' s')}"
    )
    print(
        f"  tracking    rms={_fmt(summary['tracking_error_rms_m'], 1e3, ' mm')}"
        f" max={_fmt(summary['tracking_error_max_m'], 1e3, ' mm')}"
    )
    for key, label in (("local_to_remote", "local→remote"), ("remote_to_local", "remote→local")):
        d = lat.get(key, {})
        print(
            f"  latency     {label}: p50={_fmt(d.get('p50'), unit=' ms')}"
            f" p99={_fmt(d.get('p99'), unit=' ms')} (injected {_fmt(inj[key], unit=' ms')})"
        )
    rtt = summary.get("round_trip_ms", {})
    p50, p99 = _fmt(rtt.get("p50"), unit=" ms"), _fmt(rtt.get("p99"), unit=" ms")
    print(f"  round trip  p50={p50} p99={p99}")
    print(f"  dropped     {summary['dropped'] or 'none'}   holds {summary['holds']}")
    print(f"  exit codes  {summary['exit_codes']}")
    sec = summary.get("security")
    if sec:
        certs = (
            f"throw-away (removed) from {sec['certificates']}"
            if sec["removed"]
            else (f"{sec['certificates']} ({sec['origin']})")
        )
        print(
            f"  secured     {summary['router']}: TLS "
            f"{'with' if sec['mtls'] else 'without'} client certificates, passwords, "
            f"access control deny-by-default for session {sec['session']}; certificates {certs}"
        )
    elif summary.get("router"):
        print(f"  router      {summary['router']}, not secured (see --secure)")
    print(f"  results     {run_dir}/ (summary.json, *.rrd: telemap view {run_dir})")
