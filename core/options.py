"""A site's options, validated once before the loop, its command line, log line and clock."""

from __future__ import annotations

import argparse
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from telemap.core.mappings import MAPPINGS
from telemap.core.recording.config import require_viewer_display
from telemap.errors import ConfigError
from telemap.units import parse_duration_s, parse_length_m


@dataclass(frozen=True)
class SiteOptions:
    """Everything a site process is configured with, validated once, before the loop.

    Attributes:
        site: ``"local"`` or ``"remote"``.
        scenario: Scenario name or path of a scene file.
        mapping: One of :data:`telemap.core.mappings.MAPPINGS`.
        duration_s: Loop run time [s], or None to run until stopped.
        seed: Seed of everything random (operator, perception noise, injected link faults).
        rate_hz: Control rate [Hz].
        watchdog_s: Peer silence after which the site holds [s].
        session: Key-expression namespace shared by the two sites of one run.
        run_dir: Where the summary (and by default the recording) goes, or None.
        run_id: Rerun recording id shared by the two sites.
        record_path: ``.rrd`` file, or None for no file.
        connect_viewer: gRPC URL of a live Rerun viewer, or None.
        spawn_viewer: Start a native Rerun viewer.
        threshold_m: Centre-switch threshold of the locally linear mapping [m].
        neighbors: Charts from the K nearest objects only (locally linear), or None.
        sample_every: Record every N-th tick.
        objects_period_s: Period of the object-set publication [s].
        operator: Local site only: ``virtual`` (headless operator), ``viewer`` (drag the
            arm in MuJoCo's viewer) or ``none``.
        stop_after_task_s: Remote site only: stop this long [s] after the task completed
            (``--stop-after-task``), or None to run the whole duration.
    """

    site: str
    scenario: str = "pick-and-place"
    mapping: str = "locally-linear"
    duration_s: float | None = None
    seed: int = 0
    rate_hz: float = 1000.0
    watchdog_s: float = 0.05
    session: str = "telemap"
    run_dir: Path | None = None
    run_id: str = field(default_factory=lambda: uuid.uuid4().hex)
    record_path: Path | None = None
    connect_viewer: str | None = None
    spawn_viewer: bool = False
    threshold_m: float = 0.05
    neighbors: int | None = None
    sample_every: int = 5
    objects_period_s: float = 1.0 / 30.0
    operator: str = "virtual"
    stop_after_task_s: float | None = None

    def __post_init__(self) -> None:
        if self.site not in ("local", "remote"):
            raise ConfigError(f"site must be 'local' or 'remote', got {self.site!r}")
        if self.mapping not in MAPPINGS:
            raise ConfigError(f"--mapping {self.mapping!r}: choose one of {', '.join(MAPPINGS)}")
        if self.duration_s is not None and not (0.0 < self.duration_s < 1e7):
            raise ConfigError(f"--duration must be positive, got {self.duration_s} s")
        if not (10.0 <= self.rate_hz <= 10_000.0):
            raise ConfigError(f"--rate must be in [10, 10000] Hz, got {self.rate_hz}")
        if not (2.0 / self.rate_hz <= self.watchdog_s <= 10.0):
            raise ConfigError(
                f"--watchdog must be in [2 ticks, 10 s], got {self.watchdog_s * 1e3:.1f} ms"
            )
        if not (0.0 < self.threshold_m < 1.0):
            raise ConfigError(f"--threshold must be in (0, 1) m, got {self.threshold_m}")
        if self.neighbors is not None and self.neighbors < 4:
            raise ConfigError(f"--neighbors must be at least 4, got {self.neighbors}")
        if self.sample_every < 1:
            raise ConfigError(f"--sample-every must be at least 1, got {self.sample_every}")
        if self.operator not in ("virtual", "viewer", "none"):
            raise ConfigError(f"--operator {self.operator!r}: choose virtual, viewer or none")
        if self.spawn_viewer:
            require_viewer_display("--connect-viewer URL")
        if self.stop_after_task_s is not None and not (0.0 <= self.stop_after_task_s < 1e7):
            raise ConfigError(f"--stop-after-task must be >= 0, got {self.stop_after_task_s} s")

    @property
    def dt_s(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate_hz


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
            default="virtual",
            choices=("virtual", "viewer", "none"),
            help="who moves the local arm: a virtual operator, you in MuJoCo's "
            "viewer (needs a display), or nobody",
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
    """Build validated :class:`SiteOptions` from parsed command-line arguments."""
    duration = None if args.duration is None else parse_duration_s(args.duration, name="--duration")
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
        watchdog_s=parse_duration_s(args.watchdog, default_unit="ms", name="--watchdog"),
        session=args.session,
        run_dir=args.run_dir,
        run_id=args.run_id or uuid.uuid4().hex,
        record_path=record,
        connect_viewer=args.connect_viewer,
        spawn_viewer=args.spawn_viewer,
        threshold_m=parse_length_m(args.threshold, name="--threshold"),
        neighbors=args.neighbors,
        sample_every=args.sample_every,
        operator=getattr(args, "operator", "none"),
        stop_after_task_s=(
            None
            if getattr(args, "stop_after_task", None) is None
            else parse_duration_s(args.stop_after_task, name="--stop-after-task")
        ),
    )


def log(site: str, text: str) -> None:
    """One clear line on stderr, prefixed with the site."""
    print(f"telemap {site}: {text}", file=sys.stderr, flush=True)


def monotonic_ns() -> int:
    """The clock of every duration and message stamp in telemap."""
    return time.monotonic_ns()
