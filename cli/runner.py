"""Build a site from its options and run it: the body of ``telemap local`` / ``telemap remote``.

Order of construction, and of teardown in reverse (every step in a ``with`` or
``finally``, so that a failing step never leaves a Zenoh session open — a zenoh-python
process with an open session and a callback subscriber does not exit):

1. signal handlers (SIGINT/SIGTERM set a flag the loop polls),
2. scenario, simulated robot, model and controller (everything the tick needs),
3. the Zenoh session, then the link (publishers, subscribers, liveliness token),
4. the recorder (its writer thread), then the site object, then the loop.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from telemap.core.options import SiteOptions, log
from telemap.core.site_args import options_from_args
from telemap.core.summary import write_summary
from telemap.errors import TelemapError
from telemap.signals import stop_on_signals

if TYPE_CHECKING:
    from telemap.protocol import InjectionConfig, Lockstep

TARGET_SPEED_MAX_MPS = 1.0
"""Fastest a site's target may move [m/s]; faster target motion is slewed."""


def build_robot(opts: SiteOptions) -> tuple[Any, Any, Any, Any]:
    """Scenario, workspace, robot (``--robot``) and controller of the site.

    ``--robot sim``: :class:`telemap.robot.world.SimulatedWorkspace`; ``--robot franka``: a real
    Panda (:func:`telemap.robot.franka_site.open_franka`, its model checked against the
    robot's). Anything that implements :class:`telemap.robot.RobotBackend` (and, on the remote
    side, a perception source with ``perceive()``) works with the sites unchanged.
    """
    from telemap.robot import ImpedanceController, PandaModel, SafetyLimits
    from telemap.robot.scene import load_scenario
    from telemap.robot.world import SimulatedWorkspace

    scenario = load_scenario(opts.scenario)
    ws = scenario.workspace(opts.site)
    sim: Any
    if opts.robot == "franka":
        from telemap.robot.franka_site import open_franka

        sim, model = open_franka(ws.base, opts.robot_host or "", opts.robot_model)
    else:
        sim, model = SimulatedWorkspace(ws, dt_s=opts.dt_s, seed=opts.seed), PandaModel(ws.base)
    limits = SafetyLimits(
        workspace_min_m=ws.workspace_min_m,
        workspace_max_m=ws.workspace_max_m,
        # A moving object can switch the locally linear mapping to another chart, and
        # far from the objects Φ(x) may then jump: the arm never sees the step.
        target_speed_max_mps=TARGET_SPEED_MAX_MPS,
    )
    try:
        ctl = ImpedanceController(model, limits=limits, dt_s=opts.dt_s)
    except BaseException:
        sim.close()
        raise
    return scenario, ws, sim, ctl


def perception_of(opts: SiteOptions, ws: Any, robot: Any) -> Any:
    """The remote's object source: the simulator's camera, or the scene file's positions."""
    if opts.robot == "sim":
        return robot
    from telemap.robot.franka_site import SceneObjects

    return SceneObjects(ws.object_ids, ws.positions_m)


def operator_factory(opts: SiteOptions, scenario: Any) -> Any:
    """Builds the operator of the local arm at its start time: the virtual one, or None."""
    if opts.operator != "virtual":
        return None
    from telemap.robot.operator import Aim, VirtualOperator

    # the direct mapping shows the remote objects through an offset: aim there, clutching
    aim = Aim.REMOTE_VIEW if opts.mapping == "direct" else Aim.LOCAL_OBJECTS

    def make(start_s: float) -> Any:
        if scenario.task.kind == "free-space":  # one reach, then the hand lets go
            from telemap.robot.operator_free import FreeSpaceOperator

            return FreeSpaceOperator(scenario, seed=opts.seed, start_s=start_s)
        return VirtualOperator(scenario, seed=opts.seed, aim=aim, start_s=start_s)

    return make


def task_done_stopper(core: Any, settle_s: float) -> Any:
    """An ``on_tick`` that stops the remote's loop ``settle_s`` [s] after its task completed.

    Checked every 100th tick; the peer sees the farewell and uncouples (``telemap
    experiment`` then stops the local site).
    """

    def on_tick(ticks: int) -> bool:
        if ticks % 100 or core.monitor is None:
            return True
        st = core.monitor.status
        return not (st.completed and core.time_s >= st.completed_at_s + settle_s)

    return on_tick


def plan_done_stopper(core: Any, rest_s: float) -> Any:
    """An ``on_tick`` that stops the local's loop ``rest_s`` [s] after its operator's plan
    ended (:attr:`~telemap.local_site.site.LocalSite.operator_done_at_s`).

    Checked every 100th tick; the remote sees the farewell and stops after it (in lockstep
    at the tick the local's last frame decides).
    """

    def on_tick(ticks: int) -> bool:
        if ticks % 100:
            return True
        done = core.operator_done_at_s
        return done is None or core.time_s < done + rest_s

    return on_tick


def build_site(
    opts: SiteOptions, scenario: Any, ws: Any, robot: Any, ctl: Any, link: Any, recorder: Any
) -> Any:
    """The site core of ``opts.site``: a :class:`~telemap.local_site.site.LocalSite` (the
    virtual operator, if any) or a :class:`~telemap.remote_site.site.RemoteSite` (perception,
    and the task monitor in simulation), as ``telemap local``/``remote`` run it."""
    from telemap.local_site.site import LocalSite
    from telemap.remote_site.site import RemoteSite
    from telemap.robot.monitor import TaskMonitor

    common: dict[str, Any] = {
        "opts": opts, "robot": robot, "controller": ctl, "link": link, "recorder": recorder,
        "object_ids": ws.object_ids,
        "grid_box_local_m": (scenario.local.workspace_min_m, scenario.local.workspace_max_m),
    }  # fmt: skip
    if opts.site == "local":
        return LocalSite(
            operator_factory=operator_factory(opts, scenario),
            object_positions_m=ws.positions_m,
            **common,
        )
    return RemoteSite(
        perception=perception_of(opts, ws, robot),
        monitor=TaskMonitor(scenario, robot) if opts.robot == "sim" else None,
        initial_objects_m=ws.positions_m,
        **common,
    )


def lockstep_of(
    opts: SiteOptions, injection: InjectionConfig, *, low_latency: bool = False
) -> Lockstep | None:
    """The site's :class:`~telemap.protocol.Lockstep` with ``--clock lockstep``, else None
    (``low_latency``: its frames must fit the low-latency transport's one batch)."""
    from telemap.protocol import Lockstep
    from telemap.protocol.lockstep import LOW_LATENCY_FRAME_BYTES, MAX_FRAME_BYTES

    if opts.clock != "lockstep":
        return None
    return Lockstep(
        injection,
        round(1e9 / opts.rate_hz),
        timeout_s=opts.lockstep_timeout_s,
        max_frame_bytes=LOW_LATENCY_FRAME_BYTES if low_latency else MAX_FRAME_BYTES,
    )


@contextlib.contextmanager
def site_in_process(
    argv: list[str], prepare_robot: Callable[[Any], None] | None = None
) -> Iterator[Any]:
    """The site ``telemap ARGV`` would run (``argv[0]`` is ``local`` or ``remote``), built in
    this process with its robot, session and link (a lockstep link with ``--clock
    lockstep``: the caller paces it with a :class:`~telemap.core.clock.LockstepClock`), but
    no loop and no recording: for tools and tests that tick it themselves.
    ``prepare_robot(robot)`` runs before the site is built (e.g. to give the simulator a
    Franka's ``fault`` attribute)."""
    from telemap.cli import build_parser
    from telemap.protocol import Link, open_session

    site = argv[0]
    opts, session_cfg, injection = prepare_site(build_parser(argv).parse_args(argv), site)
    scenario, ws, robot, ctl = build_robot(opts)
    if prepare_robot is not None:
        prepare_robot(robot)
    peer = "remote" if site == "local" else "local"
    try:
        with (
            open_session(session_cfg) as zs,
            Link(
                zs,
                opts.session,
                site,
                peer,
                injection,
                lockstep=lockstep_of(opts, injection, low_latency=session_cfg.low_latency),
            ) as link,
        ):
            yield build_site(opts, scenario, ws, robot, ctl, link, None)
    finally:
        robot.close()


def run_site(opts: SiteOptions, session_cfg: Any, injection: Any) -> int:
    """Run one site until ``--duration`` is over or a signal arrives; returns 0 on a clean stop."""
    from telemap.core.loop import run_loop
    from telemap.core.recording import Recorder, RecordingConfig, SceneSpec, log_static_setup
    from telemap.core.site_base import SCALARS, VECTORS
    from telemap.protocol import Link, open_session

    # A 1 kHz loop shares the GIL with Zenoh's callbacks and the recorder thread: hand the
    # GIL over often, so no other Python thread can hold the loop up for the default 5 ms.
    sys.setswitchinterval(2e-4)
    summary: dict[str, Any] = {}
    core: Any = None
    with stop_on_signals() as stop:
        scenario, ws, sim, ctl = build_robot(opts)
        if opts.robot == "franka":
            from telemap.robot.franka_site import install_recovery_signal

            install_recovery_signal(sim)  # SIGUSR1: the operator's recovery command
        viewer: Any = None
        on_tick = None
        if opts.site == "local" and opts.operator == "viewer":
            try:
                from telemap.robot.viewer import ViewerWindow

                viewer = ViewerWindow(sim)  # refuses at once without a display
            except BaseException:
                sim.close()
                raise

            def on_tick(ticks: int) -> bool:
                if ticks % 16 == 0:  # ~60 Hz is enough to drag the arm
                    viewer.sync()
                return bool(viewer.is_running())

        rec_cfg = RecordingConfig(
            run_id=opts.run_id,
            path=opts.record_path,
            connect_url=opts.connect_viewer,
            spawn_viewer=opts.spawn_viewer,
        )
        try:
            with (
                open_session(session_cfg) as session,
                Link(
                    session,
                    opts.session,
                    opts.site,
                    "remote" if opts.site == "local" else "local",
                    injection,
                    lockstep=lockstep_of(opts, injection, low_latency=session_cfg.low_latency),
                ) as link,
            ):
                # the robot (its URDF) and the objects are drawn too; see core/recording/scene
                recorder = (
                    Recorder(
                        rec_cfg, opts.site, SCALARS, VECTORS, scene=SceneSpec.of(ws), backend=sim
                    )
                    if rec_cfg.enabled
                    else None
                )
                try:
                    core = build_site(opts, scenario, ws, sim, ctl, link, recorder)
                    if recorder is not None:
                        log_static_setup(recorder)
                        recorder.objects(0.0, ws.positions_m, list(ws.object_ids))
                    log(
                        opts.site,
                        f"running {opts.scenario} with the {opts.mapping} mapping "
                        f"at {opts.rate_hz:.0f} Hz (session {opts.session!r})",
                    )
                    if opts.stop_after_task_s is not None and opts.site == "remote":
                        on_tick = task_done_stopper(core, opts.stop_after_task_s)
                    if opts.stop_after_plan_s is not None and opts.site == "local":
                        on_tick = plan_done_stopper(core, opts.stop_after_plan_s)
                    timing = run_loop(core, stop, on_tick)
                    with contextlib.suppress(TelemapError):  # the peer may be gone already
                        core.farewell("stopped by signal" if stop.stop else "duration reached")
                    summary = core.summary()
                    summary["timing"] = timing
                    summary["link"] = link.snapshot()
                finally:
                    if recorder is not None:
                        recorder.close()
        finally:
            if viewer is not None:
                viewer.close()
            sim.close()
    if opts.run_dir is not None:
        write_summary(Path(opts.run_dir) / f"{opts.site}.json", summary)
    stopped_by = summary.get("timing", {}).get("stopped_by", "signal" if stop.stop else "duration")
    log(opts.site, f"stopped after {summary.get('duration_s', 0.0):.2f} s ({stopped_by})")
    if viewer is not None:
        # MuJoCo's passive viewer can hang or crash in interpreter teardown (its GLFW
        # context is destroyed from another thread). Everything is written and closed.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    if stopped_by == "lockstep_timeout":
        log(opts.site, "error: the lockstep peer stopped answering (see the last event)")
        return 1
    if stopped_by == "lockstep_frame_too_large":
        log(opts.site, "error: a lockstep frame did not fit the transport (see the last event)")
        return 1
    return 0


def prepare_site(args: argparse.Namespace, site: str) -> tuple[SiteOptions, Any, Any]:
    """Validate a site's whole command line, starting nothing: options, session, injection
    and the scene's mapping. The demo runs it on both sites' command lines first.

    Raises:
        TelemapError: One line naming the bad option, its value and what is accepted.
    """
    from telemap.core.options import check_scenario
    from telemap.protocol import injection_config_from_args, session_config_from_args

    opts = options_from_args(args, site)
    session_cfg = session_config_from_args(args)
    injection = injection_config_from_args(args)
    check_scenario(opts)
    return opts, session_cfg, injection


def command(site: str) -> Any:
    """``telemap local`` / ``telemap remote``: their ``add_arguments`` and ``run``."""
    from types import SimpleNamespace

    from telemap.core.site_args import add_site_arguments

    def add_arguments(parser: argparse.ArgumentParser) -> None:
        add_site_arguments(parser, site)

    def run(args: argparse.Namespace) -> int:
        from telemap.core.options import check_writable, make_dir

        opts, session_cfg, injection = prepare_site(args, site)
        if opts.robot == "franka":  # an unreachable robot is refused before any directory
            from telemap.robot.franka_connect import probe_fci

            probe_fci(opts.robot_host or "")
        run_dir = None if opts.run_dir is None else Path(opts.run_dir)
        if run_dir is not None and run_dir.exists() and not run_dir.is_dir():
            make_dir(run_dir, "--run-dir")  # refused: a file, not a directory
        if opts.record_path is not None:  # before the run dir: a refused file leaves none
            make_dir(Path(opts.record_path).parent, "--record", Path(opts.record_path))
            check_writable(Path(opts.record_path), "--record")
        if run_dir is not None:
            make_dir(run_dir, "--run-dir")
        return run_site(opts, session_cfg, injection)

    return SimpleNamespace(add_arguments=add_arguments, run=run)
