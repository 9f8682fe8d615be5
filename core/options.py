"""A site's options, validated once before the loop, its command line, log line and clock."""

from __future__ import annotations

import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from telemap.core.mappings import MAPPINGS
from telemap.core.passivity import MODES as PASSIVITY_MODES
from telemap.core.recording.config import require_viewer_display
from telemap.errors import ConfigError, TelemapError
from telemap.realtime import check_cpu
from telemap.units import format_duration

MAX_DURATION_S = 1e7
"""Longest ``--duration`` [s] (the loop's statistics are preallocated from it)."""
_VIEWER_URLS = ("rerun://", "rerun+http://", "rerun+https://")


ROBOTS = ("sim", "franka")
"""What ``--robot`` chooses: the MuJoCo simulator or a real Franka (pylibfranka)."""
ROBOT_MODELS = ("pinocchio", "franka")
"""What ``--robot-model`` chooses: the URDF's Pinocchio model or the robot's own."""
CLOCKS = ("realtime", "lockstep")
"""What ``--clock`` chooses: the wall clock (or the robot's) or control ticks in lockstep."""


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
        realtime: Run the loop under SCHED_FIFO with its memory locked
            (:func:`telemap.realtime.enter_realtime`), with a warning where refused.
        cpu: Pin every thread of the site's process to this CPU (``--cpu``; see
            :func:`telemap.realtime.pin_to_cpu`), or None to let the kernel place them.
        stop_after_task_s: Remote site only: stop this long [s] after the task completed
            (``--stop-after-task``), or None to run the whole duration.
        stop_after_plan_s: Local site only: stop this long [s] after the virtual operator's
            plan ended (``--stop-after-plan``), or None to run the whole duration.
        robot: ``sim`` (MuJoCo) or ``franka`` (a real Panda through pylibfranka).
        robot_host: The Franka's address (``--robot franka`` only).
        robot_model: The controller's model with a Franka: ``pinocchio`` (the URDF) or
            ``franka`` (the robot's own ``Model``).
        clock: ``realtime`` (the wall clock, or the robot's own) or ``lockstep`` (control
            ticks, both sites in conservative synchronisation: deterministic, as fast as
            the two processes go; :mod:`telemap.protocol.lockstep`).
        lockstep_timeout_s: In lockstep, wall-clock time [s] a tick may wait for the peer
            before the site stops with an error.
        passivity: ``none`` (the plain coupling), ``tdpa`` (the Time Domain Passivity
            layer, :mod:`telemap.core.passivity`: a damper at the local, position-drift
            compensation at the remote; both sites must use a tdpa layer) or
            ``tdpa-damper`` (a damper at the remote too).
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
    realtime: bool = False
    cpu: int | None = None
    stop_after_task_s: float | None = None
    stop_after_plan_s: float | None = None
    robot: str = "sim"
    robot_host: str | None = None
    robot_model: str = "pinocchio"
    clock: str = "realtime"
    lockstep_timeout_s: float = 10.0
    passivity: str = "none"

    def __post_init__(self) -> None:
        if self.site not in ("local", "remote"):
            raise ConfigError(f"site must be 'local' or 'remote', got {self.site!r}")
        if self.mapping not in MAPPINGS:
            raise ConfigError(f"--mapping {self.mapping!r}: choose one of {', '.join(MAPPINGS)}")
        if self.duration_s is not None and not (0.0 < self.duration_s < MAX_DURATION_S):
            raise ConfigError(
                f"--duration {format_duration(self.duration_s)}: must be more than 0 and "
                f"less than {MAX_DURATION_S:.0e} s (about 115 days)"
            )
        if not (10.0 <= self.rate_hz <= 10_000.0):
            raise ConfigError(f"--rate must be in [10, 10000] Hz, got {self.rate_hz}")
        if not (2.0 / self.rate_hz <= self.watchdog_s <= 10.0):
            raise ConfigError(
                f"--watchdog must be in [2 ticks ({format_duration(2.0 / self.rate_hz)}), "
                f"10 s], got {format_duration(self.watchdog_s)}"
            )
        if not (0.0 < self.threshold_m < 1.0):
            raise ConfigError(f"--threshold must be in (0, 1) m, got {self.threshold_m}")
        if self.neighbors is not None and self.neighbors < 4:
            raise ConfigError(f"--neighbors must be at least 4, got {self.neighbors}")
        if self.cpu is not None:
            check_cpu(self.cpu)
        if self.seed < 0:
            raise ConfigError(f"--seed {self.seed}: must be an integer >= 0")
        if self.sample_every < 1:
            raise ConfigError(f"--sample-every must be at least 1, got {self.sample_every}")
        if self.operator not in ("virtual", "viewer", "none"):
            raise ConfigError(f"--operator {self.operator!r}: choose virtual, viewer or none")
        if self.spawn_viewer:
            require_viewer_display("--connect-viewer URL")
        if self.connect_viewer is not None and not self.connect_viewer.startswith(_VIEWER_URLS):
            raise ConfigError(
                f"--connect-viewer {self.connect_viewer!r}: expected a Rerun gRPC URL such as "
                "rerun+http://127.0.0.1:9876/proxy"
            )
        if not self.run_id.strip():
            raise ConfigError("--run-id '': must not be empty (any text shared by both sites)")
        if self.stop_after_task_s is not None and not (0.0 <= self.stop_after_task_s < 1e7):
            raise ConfigError(f"--stop-after-task must be >= 0, got {self.stop_after_task_s} s")
        if self.stop_after_plan_s is not None and not (0.0 <= self.stop_after_plan_s < 1e7):
            raise ConfigError(f"--stop-after-plan must be >= 0, got {self.stop_after_plan_s} s")
        if self.stop_after_plan_s is not None and self.operator != "virtual":
            raise ConfigError(
                "--stop-after-plan needs the virtual operator's plan, not "
                f"--operator {self.operator}"
            )
        if self.clock not in CLOCKS:
            raise ConfigError(f"--clock {self.clock!r}: choose one of {', '.join(CLOCKS)}")
        if not (0.1 <= self.lockstep_timeout_s <= 3600.0):
            raise ConfigError(
                f"--lockstep-timeout {format_duration(self.lockstep_timeout_s)}: must be in "
                "[100ms, 3600s]"
            )
        if self.passivity not in PASSIVITY_MODES:
            raise ConfigError(
                f"--passivity {self.passivity!r}: choose one of {', '.join(PASSIVITY_MODES)}"
            )
        self._check_robot()

    def _check_robot(self) -> None:
        """``--robot``, ``--robot-host``, ``--robot-model`` and what a real robot rules out."""
        if self.robot not in ROBOTS:
            raise ConfigError(f"--robot {self.robot!r}: choose one of {', '.join(ROBOTS)}")
        if self.robot_model not in ROBOT_MODELS:
            raise ConfigError(
                f"--robot-model {self.robot_model!r}: choose one of {', '.join(ROBOT_MODELS)}"
            )
        if self.robot_host is not None:  # its form, whatever --robot (no pylibfranka needed)
            from telemap.robot.franka_connect import check_host

            try:
                check_host(self.robot_host)
            except TelemapError as exc:
                raise ConfigError(str(exc)) from None
        if self.robot == "sim":
            if self.robot_host is not None:
                raise ConfigError(
                    f"--robot-host {self.robot_host!r}: needs --robot franka (the simulator "
                    "has no host)"
                )
            if self.robot_model != "pinocchio":
                raise ConfigError("--robot-model franka needs --robot franka")
            return
        if self.robot_host is None:
            raise ConfigError("--robot franka needs --robot-host HOST (the robot's address)")
        if self.rate_hz != 1000.0:
            raise ConfigError(f"--rate {self.rate_hz:g}: a Franka runs at its own 1000 Hz")
        if self.clock != "realtime":
            raise ConfigError(
                f"--clock {self.clock}: a Franka runs in real time (--clock realtime)"
            )
        if self.operator != "none" and self.site == "local":
            raise ConfigError(
                f"--operator {self.operator}: with --robot franka the operator is a person at "
                "the robot (--operator none)"
            )

    @property
    def dt_s(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate_hz


def check_scenario(opts: SiteOptions) -> None:
    """Refuse at start a scene whose two object sets give no mapping of the chosen kind.

    The same construction the sites run on the objects' initial positions: a set the
    mapping refuses (e.g. collinear objects) would otherwise be refused at every
    perception update and the sites would never couple.

    Raises:
        ConfigError: The scene cannot be read, or the mapping refuses its objects (with
            the mapping's reason).
    """
    from telemap.core.mappings import build_mapping
    from telemap.mapping import MappingError
    from telemap.robot.scene import load_scenario

    try:
        scenario = load_scenario(opts.scenario)
    except TelemapError as exc:
        raise ConfigError(f"--scenario {opts.scenario!r}: {exc}") from None
    if opts.mapping == "direct":  # the relative mapping takes any objects
        return
    try:
        build_mapping(
            opts.mapping,
            scenario.workspace("local").positions_m,
            scenario.workspace("remote").positions_m,
            threshold_m=opts.threshold_m,
            neighbors=opts.neighbors,
        )
    except MappingError as exc:
        raise ConfigError(
            f"--scenario {opts.scenario!r}: its objects give no {opts.mapping} mapping: {exc}"
        ) from None


def make_dir(path: Path, option: str, value: Path | None = None) -> None:
    """Create directory ``path`` (and its parents) for ``option``, or refuse in one line.

    Args:
        path: The directory.
        option: The option it comes from, for the message.
        value: The option's value when ``path`` is only its folder (``--record x/y.rrd``).

    Raises:
        ConfigError: ``path`` is a file, or cannot be created (the reason from the OS).
    """
    shown = f"{option} {str(value if value is not None else path)!r}: "
    if value is not None:
        shown += f"its folder {str(path)!r} "
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{shown}exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{shown}cannot create the directory ({exc.strerror})") from None


def check_writable(path: Path, option: str) -> None:
    """Refuse a file ``path`` (of ``option``) that cannot be written, before anything starts.

    Root passes every permission check, so this tries it: the file is opened for appending
    and removed again if it was new (nothing is left behind).

    Raises:
        ConfigError: One line with the reason from the OS.
    """
    existed = path.exists()
    try:
        with open(path, "ab"):
            pass
    except OSError as exc:
        raise ConfigError(f"{option} {str(path)!r}: cannot write it ({exc.strerror})") from None
    if not existed:
        path.unlink()


def log(site: str, text: str) -> None:
    """One clear line on stderr, prefixed with the site."""
    print(f"telemap {site}: {text}", file=sys.stderr, flush=True)


def monotonic_ns() -> int:
    """The clock of every duration and message stamp in telemap."""
    return time.monotonic_ns()
