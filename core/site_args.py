"""The command-line options of ``telemap local`` / ``telemap remote`` and the validated
:class:`~telemap.core.options.SiteOptions` they build (each error names the option, the
value as given and what is accepted)."""

from __future__ import annotations

import argparse
import uuid
from pathlib import Path

from telemap.core.mappings import MAPPINGS
from telemap.core.options import CLOCKS, MAX_DURATION_S, ROBOT_MODELS, ROBOTS, SiteOptions
from telemap.core.passivity import MODES as PASSIVITY_MODES
from telemap.errors import ConfigError
from telemap.units import format_duration, parse_duration_s, parse_length_m

__all__ = ["add_site_arguments", "options_from_args"]


def add_site_arguments(parser: argparse.ArgumentParser, site: str) -> None:
    """The command-line options of ``telemap local`` / ``telemap remote``."""
    from telemap.protocol import add_injection_arguments, add_session_arguments
    from telemap.robot import SCENARIOS

    g = parser.add_argument_group("task")
    g.add_argument(
        "--scenario",
        default="pick-and-place",
        help=f"scenario name ({', '.join(sorted(SCENARIOS))}) or a scene file path",
    )
    g.add_argument(
        "--mapping",
        default="locally-linear",
        choices=MAPPINGS,
        help="workspace mapping: the paper's locally linear one, or a baseline",
    )
    g.add_argument("--threshold", default="5cm", help="centre-switch threshold, e.g. 5cm, 0.05")
    g.add_argument("--neighbors", type=int, default=None, help="charts from K nearest objects")
    g.add_argument("--seed", type=int, default=0)
    if site == "local":
        g.add_argument(
            "--operator",
            default=None,
            choices=("virtual", "viewer", "none"),
            help="who moves the local arm: a virtual operator (the default in "
            "simulation), you in MuJoCo's viewer (needs a display), or nobody (the "
            "default with --robot franka: a person at the robot)",
        )
    g = parser.add_argument_group("loop")
    g.add_argument("--duration", default=None, help="run time, e.g. 30s (default: until Ctrl-C)")
    g.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    g.add_argument("--watchdog", default="50ms", help="peer silence before holding, e.g. 50ms")
    if site == "remote":
        g.add_argument(
            "--stop-after-task", default=None, metavar="SETTLE",
            help="stop SETTLE (e.g. 1s) after the task completed (default: run --duration)",
        )  # fmt: skip
    if site == "local":
        g.add_argument(
            "--stop-after-plan", default=None, metavar="REST",
            help="stop REST (e.g. 5s) after the virtual operator's plan ended: the arms left "
            "alone that long (default: run --duration)",
        )  # fmt: skip
    g.add_argument(
        "--clock",
        default="realtime",
        choices=CLOCKS,
        help="realtime: the wall clock at --rate; lockstep: control ticks in conservative "
        "synchronisation with the peer (deterministic, faster than real time; both sites "
        "must use it)",
    )
    g.add_argument(
        "--lockstep-timeout",
        default="10s",
        metavar="DURATION",
        help="with --clock lockstep: how long a tick may wait for the peer (default: 10s)",
    )
    g.add_argument(
        "--realtime",
        action="store_true",
        help="run the loop under SCHED_FIFO with its memory locked (mlockall), as "
        "libfranka's realtime mode; a warning where not permitted",
    )
    g.add_argument(
        "--cpu",
        type=int,
        default=None,
        metavar="N",
        help="pin the site's process (all its threads) to CPU N, e.g. beside --realtime "
        "so that the two sites' loops never share a core (default: the kernel places them)",
    )
    g.add_argument(
        "--passivity",
        default="none",
        choices=PASSIVITY_MODES,
        help="stability layer: none (the plain coupling), tdpa (time domain passivity "
        "observers at both ports, a damper at the local's, position-drift compensation at "
        "the remote's; both sites must use a tdpa layer), or tdpa-damper (a damper at "
        "the remote's port too: the layer of earlier releases, to compare)",
    )
    g = parser.add_argument_group("robot")
    g.add_argument(
        "--robot",
        default="sim",
        choices=ROBOTS,
        help="sim: MuJoCo; franka: a real Panda through pylibfranka (telemap[franka])",
    )
    g.add_argument("--robot-host", default=None, metavar="HOST", help="the Franka's address")
    g.add_argument(
        "--robot-model",
        default="pinocchio",
        choices=ROBOT_MODELS,
        help="the controller's model with --robot franka: the URDF's (checked against the "
        "robot's at start) or the robot's own",
    )
    g = parser.add_argument_group("recording")
    g.add_argument("--run-dir", type=Path, default=None, help="where <site>.json (and .rrd) go")
    g.add_argument("--run-id", default=None, help="recording id shared by both sites")
    g.add_argument("--record", type=Path, default=None, help=".rrd path (default: run dir)")
    g.add_argument("--no-record", action="store_true", help="write no recording")
    g.add_argument(
        "--connect-viewer",
        default=None,
        metavar="URL",
        help="stream to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy",
    )
    g.add_argument("--spawn-viewer", action="store_true", help="start a Rerun viewer (display)")
    g.add_argument("--sample-every", type=int, default=5, help="record every N-th tick")
    add_session_arguments(parser)
    add_injection_arguments(parser)


def options_from_args(args: argparse.Namespace, site: str) -> SiteOptions:
    """Build validated :class:`SiteOptions` from parsed command-line arguments.

    Raises:
        ConfigError: One line naming the option, the value as given and what is accepted.
    """
    duration = None if args.duration is None else parse_duration_s(args.duration, name="--duration")
    if duration is not None and not 0.0 < duration < MAX_DURATION_S:
        raise ConfigError(
            f"--duration {args.duration!r}: must be more than 0 and less than "
            f"{MAX_DURATION_S:.0e} s (about 115 days)"
        )
    watchdog_s = parse_duration_s(args.watchdog, default_unit="ms", name="--watchdog")
    if not 2.0 / args.rate <= watchdog_s <= 10.0 and 10.0 <= args.rate <= 10_000.0:
        raise ConfigError(
            f"--watchdog {args.watchdog!r}: must be in [2 ticks "
            f"({format_duration(2.0 / args.rate)}), 10 s], got {format_duration(watchdog_s)}"
        )
    lockstep_timeout_s = parse_duration_s(args.lockstep_timeout, name="--lockstep-timeout")
    if not 0.1 <= lockstep_timeout_s <= 3600.0:
        raise ConfigError(
            f"--lockstep-timeout {args.lockstep_timeout!r}: must be in [100ms, 3600s]"
        )
    record: Path | None = None
    if not args.no_record:
        if args.record is not None:
            record = args.record
        elif args.run_dir is not None:
            record = args.run_dir / f"{site}.rrd"
    return SiteOptions(
        site=site,
        scenario=args.scenario,
        mapping=args.mapping,
        duration_s=duration,
        seed=args.seed,
        rate_hz=args.rate,
        watchdog_s=watchdog_s,
        session=args.session,
        run_dir=args.run_dir,
        run_id=uuid.uuid4().hex if args.run_id is None else args.run_id,
        record_path=record,
        connect_viewer=args.connect_viewer,
        spawn_viewer=args.spawn_viewer,
        threshold_m=parse_length_m(args.threshold, name="--threshold"),
        neighbors=args.neighbors,
        sample_every=args.sample_every,
        operator=_operator(args),
        stop_after_task_s=(
            None
            if getattr(args, "stop_after_task", None) is None
            else parse_duration_s(args.stop_after_task, name="--stop-after-task")
        ),
        stop_after_plan_s=(
            None
            if getattr(args, "stop_after_plan", None) is None
            else parse_duration_s(args.stop_after_plan, name="--stop-after-plan")
        ),
        realtime=args.realtime,
        cpu=args.cpu,
        robot=args.robot,
        robot_host=args.robot_host,
        robot_model=args.robot_model,
        clock=args.clock,
        lockstep_timeout_s=lockstep_timeout_s,
        passivity=getattr(args, "passivity", "none"),
    )


def _operator(args: argparse.Namespace) -> str:
    """``--operator``, by default the virtual one in simulation and nobody at a real robot."""
    operator = getattr(args, "operator", "none")
    if operator is None:
        return "virtual" if args.robot == "sim" else "none"
    return str(operator)
