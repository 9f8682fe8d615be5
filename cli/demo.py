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
import json
import math
import subprocess
import sys
import time
import uuid
from pathlib import Path

from telemap.cli.demo_secure import (
    PRIVATE,
    Secured,
    check_secured,
    make_throw_away,
    remove_throw_away,
    secured_from_args,
    tls_context,
)
from telemap.cli.demo_summary import direction_value, merge_summaries, print_summary
from telemap.cli.processes import (
    HOST,
    LOCKSTEP_GRACE_S,
    SITE_STOP_TIMEOUT_S,
    STARTUP_TIMEOUT_S,
    child_env,
    free_port,
    stop_process,
    stop_processes,
    wait_ready,
)
from telemap.core.passivity import MODES as PASSIVITY_MODES
from telemap.core.recording.config import require_viewer_display
from telemap.errors import ConfigError
from telemap.realtime import allowed_cpus
from telemap.signals import stop_on_signals
from telemap.units import parse_duration_s, parse_fraction

MAPPINGS = ("locally-linear", "diffeomorphic", "direct")
DIRECTIONS = {"local": "l2r", "remote": "r2l"}  # each site injects on what it sends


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
        help="run both sites' loops under SCHED_FIFO with memory locked (see telemap local); "
        "with two or more CPUs, the local site is pinned to the first and the remote site to "
        "the second (telemap local --cpu)",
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
        "--passivity", default="none", choices=PASSIVITY_MODES,
        help="stability layer of both sites: none (the plain coupling), tdpa (time "
        "domain passivity) or tdpa-damper (see telemap local --help)",
    )  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="print only the summary")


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
            v = direction_value(args, name, direction)
            if v is not None:
                parse_duration_s(v, default_unit="ms", name=_option_of(args, name, direction))
        loss = direction_value(args, "loss", direction)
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
        value = direction_value(args, name, direction)
        if value is not None:
            argv += [f"--{name}={value}"]
    if args.outage:
        argv += [f"--outage={args.outage}"]
    if args.realtime:
        argv += ["--realtime"]
        cpus = sorted(allowed_cpus())
        if len(cpus) >= 2:  # the two SCHED_FIFO loops never share a core
            argv += ["--cpu", str(cpus[0 if site == "local" else 1])]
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
            wait_ready(procs["router"], port, STARTUP_TIMEOUT_S, tls)
            for site in ("remote", "local"):
                argv = site_argv(args, site, endpoint, run_dir, run_id, session, secure=secure)
                procs[site] = subprocess.Popen(argv, env=env, stdout=out)
            lockstep = args.clock == "lockstep"
            # real time: the duration plus start-up; lockstep: no wall-clock deadline (see
            # LOCKSTEP_GRACE_S), only a grace once one site has exited
            deadline = math.inf if lockstep else time.monotonic() + duration_s + STARTUP_TIMEOUT_S
            sites = ("local", "remote")
            while not stop.stop and any(procs[s].poll() is None for s in sites):
                now = time.monotonic()
                if (
                    lockstep
                    and deadline == math.inf
                    and any(procs[s].poll() is not None for s in sites)
                ):
                    deadline = now + LOCKSTEP_GRACE_S
                if now > deadline:
                    why = "its peer exited" if lockstep else "it overran its duration"
                    print(f"telemap demo: a site runs on although {why}; stopping", file=sys.stderr)
                    break
                time.sleep(0.05)
        finally:
            # both sites at once (each flushes its recording), then the router they talk through
            sites_up = [s for s in ("local", "remote") if s in procs]
            stopped = stop_processes([procs[s] for s in sites_up], SITE_STOP_TIMEOUT_S)
            codes.update(zip(sites_up, stopped, strict=True))
            if "router" in procs:
                codes["router"] = stop_process(procs["router"])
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
    recordings = None if args.no_record else (args.record or run_dir)
    print_summary(summary, run_dir, recordings)
    if interrupted:
        return 130
    return 0 if codes.get("local") == 0 and codes.get("remote") == 0 else 1
