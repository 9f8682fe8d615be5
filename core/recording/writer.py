"""The recording's writer process: it owns the Rerun stream and logs what the site pipes to it.

Started by :class:`telemap.core.recording.recorder.Recorder` as
``python -m telemap.core.recording.writer FD`` (FD: its end of the duplex pipe), it runs
under ``SCHED_BATCH`` at nice +10: the scheduler favours the control loop, and the
writer never preempts a loop when the pipe wakes it up (``SCHED_IDLE`` would, on a
machine kept busy by something else, starve it for minutes: the recording could not
finish). It reads the configuration first, opens the sinks, answers ``"ready"``, then
turns every item (columns of samples, events, object sets, static lines and axes) into
Rerun calls until the site sends None or goes away; last it flushes the sinks (the file
sink writes its footer) and sends back its tally (rows sent, errors).
The entity layout is in :mod:`telemap.core.recording`.
"""

from __future__ import annotations

import contextlib
import sys
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

import numpy as np

from telemap.core.recording.config import RecordingConfig
from telemap.core.recording.scene import SceneSpec
from telemap.protocol import SITES
from telemap.realtime import enter_batch

if TYPE_CHECKING:
    from telemap.core.recording.draw import SceneDrawing

WRITER_NICE = 10
"""Nice increment of the writer process: the scheduler favours the control loop."""
SITE_COLORS = {"local": (66, 135, 245), "remote": (245, 120, 66)}
OBJECT_COLOR = (40, 180, 90)
"""Colour of the perceived object positions (``<workspace>/world/objects``)."""
OBJECT_RADIUS_M = 0.006
FILE_BLOCK_S = 10.0
"""Recording to a file only, the writer sends the site's column blocks to Rerun in blocks
of this much simulated time [s] (live, to a viewer, each block as it comes). Every
``send_columns`` call becomes one chunk of the ``.rrd`` file (one per plotted series,
about thirty a block), and the file sink keeps an index entry per chunk in memory until
it writes the footer: with the site's 0.5 s blocks the writer grew by about 6 MB a minute
(``benchmarks.bench_soak``; rerun-sdk alone: ``tools/rerun_memory.py``, 14.8 MB per
57 600 chunks against 1.3 MB per 2 880). Larger blocks were tried (with the writer's
:data:`~telemap.core.recording.recorder.WRITER_ENV`, ``benchmarks.bench_writer
--objects-hz 0``, one run each): at 20× real speed for 40 simulated minutes 30 s blocks
grew by 8.3 MB and 60 s blocks held about 20 MB more from the start, against 12.2–13.2 MB
for 10 s; at real speed for 10 minutes 30 s blocks grew by 4.7 MB after the first minute
(0.45 MB a minute over the second half) against 2.7 MB (0.31) for 10 s, which reach their
working set sooner. A site that dies loses none of a block: the writer flushes what it
holds when the pipe closes. The object sets (the remote's, at the perception's 30 Hz
while a board moves, as in ``moving-balls``) go with the next block too, as one more
column, and Rerun's batcher gathers what is still logged item by item (events, the
trajectory) every ``FILE_BLOCK_S`` rather than every 200 ms: a writer fed a site's rows
and 30 object sets a second at real speed grew by 2.2 MB a minute logging each set, 0.9
with the sets as columns, 1.0 when it drops them unread (minutes 1–5, two busy processes
beside it; ``benchmarks.bench_writer``)."""


def _writer_main(
    conn: Connection,
    config: RecordingConfig,
    site: str,
    scalar_names: tuple[str, ...],
    vector_names: tuple[str, ...],
    wall_anchor_ns: int,
    scene: SceneSpec | None,
) -> None:
    """The writer process: owns the Rerun stream, logs what the pipe brings, then flushes.

    The robot and the static scene are logged before it answers ``"ready"``; if Rerun
    cannot load the URDF it answers ``("error", why)`` instead and stops.
    """
    _lowest_priority()
    import rerun as rr  # its threads, started below, inherit the policy

    file_only = config.connect_url is None and not config.spawn_viewer
    stream = rr.RecordingStream(
        "telemap",
        recording_id=config.run_id,
        # nobody watches live: Rerun's batcher gathers the logged items (objects, events,
        # the trajectory) into chunks of FILE_BLOCK_S too, not of its default 200 ms
        batcher_config=rr.ChunkBatcherConfig(flush_tick=FILE_BLOCK_S) if file_only else None,
    )
    sinks: list[Any] = []
    if config.path is not None:
        sinks.append(rr.FileSink(str(config.path)))
    if config.spawn_viewer:
        rr.spawn(connect=False)
    if config.connect_url is not None or config.spawn_viewer:
        sinks.append(rr.GrpcSink(config.connect_url or "rerun+http://127.0.0.1:9876/proxy"))
    if sinks:
        try:
            stream.set_sinks(*sinks, default_blueprint=blueprint())
        except Exception as exc:  # e.g. a file Rerun cannot create: one line, no traceback
            conn.send(("error", f"cannot open the recording's sinks: {exc}"))
            return
    writer = _Writer(rr, stream, site, scalar_names, vector_names, wall_anchor_ns)
    if file_only:
        writer.block_s = FILE_BLOCK_S  # nobody watches live: fewer, larger chunks
    if scene is not None:
        from telemap.core.recording.draw import SceneDrawing

        try:
            writer.scene = SceneDrawing(rr, stream, site, scene)
        except Exception as exc:
            conn.send(("error", f"cannot load the robot URDF {scene.urdf_path}: {exc}"))
            conn.close()
            return
    conn.send("ready")
    while True:
        try:
            item = conn.recv()
        except (EOFError, OSError):  # the site process is gone: flush what we have
            item = None
        if item is None:
            break
        try:
            writer.handle(item)
        except Exception:  # one bad item must not lose the rest of the recording
            writer.errors += 1
    try:
        writer.send_pending()
    except Exception:
        writer.errors += 1
    stream.flush()
    stream.disconnect()  # closes the file sink, which writes the footer
    with contextlib.suppress(OSError):
        conn.send((writer.rows_sent, writer.errors))
    conn.close()


def _lowest_priority() -> None:
    """Put the writer (its threads, and those it starts later) under SCHED_BATCH at nice +10.

    Measured with ``benchmarks.bench_sites`` (router and both sites on 2 cores at 1 kHz,
    back to back on one VM): p99 period jitter with recording 1.28–1.71 ms at nice +10
    alone, 0.69–0.79 ms with SCHED_BATCH added, 0.58–0.82 ms without recording. A batch
    task is not allowed to preempt a running one when it wakes up, which is what the
    writer did each time a column block arrived.
    """
    enter_batch(WRITER_NICE)


class _Writer:
    """Turns the pipe's items into Rerun calls (in the writer process)."""

    def __init__(
        self,
        rr: Any,
        stream: Any,
        site: str,
        scalar_names: tuple[str, ...],
        vector_names: tuple[str, ...],
        wall_anchor_ns: int,
    ) -> None:
        self.rr, self.stream, self.site = rr, stream, site
        self.scalar_names, self.vector_names = scalar_names, vector_names
        self.ee = vector_names.index("ee")
        self.wall_anchor_ns = wall_anchor_ns
        self.last_point: np.ndarray | None = None
        self.scene: SceneDrawing | None = None
        self.rows_sent = 0
        self.errors = 0
        self.block_s = 0.0
        self._pending: list[tuple[np.ndarray, ...]] = []
        self._objects: dict[str, list[tuple[float, np.ndarray, list[str]]]] = {}

    def send_pending(self) -> None:
        """Send the column blocks and object sets held back (see :data:`FILE_BLOCK_S`), each
        as one block."""
        objects, self._objects = self._objects, {}
        for ws, sets in objects.items():
            self.object_columns(ws, sets)
        if not self._pending:
            return
        blocks, self._pending = self._pending, []
        if len(blocks) == 1:
            self.columns(*blocks[0])
        else:
            self.columns(*(np.concatenate(parts) for parts in zip(*blocks, strict=True)))

    def object_columns(self, ws: str, sets: list[tuple[float, np.ndarray, list[str]]]) -> None:
        """Log object sets of one workspace as one column block (one row per set)."""
        rr = self.rr
        pos = np.concatenate([p for _, p, _ in sets]).reshape(-1, 3)
        self.stream.send_columns(
            f"{ws}/world/objects",
            indexes=[rr.TimeColumn("sim_time", duration=np.array([t for t, _, _ in sets]))],
            columns=rr.Points3D.columns(
                positions=pos,
                labels=[label for _, _, labels in sets for label in labels],
                radii=np.full(len(pos), OBJECT_RADIUS_M),
                colors=np.tile(OBJECT_COLOR, (len(pos), 1)),
            ).partition([len(p) for _, p, _ in sets]),
            strict=True,
        )

    def handle(self, item: tuple[Any, ...]) -> None:
        rr, stream, kind = self.rr, self.stream, item[0]
        if kind == "columns":
            if self.block_s <= 0.0:
                self.columns(*item[1:])
                return
            self._pending.append(item[1:])
            first, last = self._pending[0][0], item[1]
            if len(first) and len(last) and last[-1] - first[0] >= self.block_s:
                self.send_pending()
        elif kind == "event":
            _, t, text, level = item
            stream.set_time("sim_time", duration=t)
            stream.log(f"events/{self.site}", rr.TextLog(text, level=level))
        elif kind == "objects":
            _, t, pos, labels, ws = item
            if self.block_s > 0.0:  # with the next block of columns, as one more column
                self._objects.setdefault(ws, []).append((t, pos, labels))
                return
            stream.set_time("sim_time", duration=t)
            stream.log(
                f"{ws}/world/objects",
                rr.Points3D(pos, labels=labels, radii=OBJECT_RADIUS_M, colors=OBJECT_COLOR),
            )
        elif kind == "lines":
            _, path, strips = item
            color = SITE_COLORS[self.site]
            stream.log(path, rr.LineStrips3D(strips, radii=0.001, colors=color), static=True)
        elif kind == "axes":
            stream.log(f"{self.site}/world/ee/pose", rr.TransformAxes3D(item[1]), static=True)
        else:
            self.errors += 1

    def columns(
        self,
        sim_s: np.ndarray,
        wall_ns: np.ndarray,
        scalars: np.ndarray,
        vectors: np.ndarray,
        quat_xyzw: np.ndarray,
        joints: np.ndarray,
        body_pos: np.ndarray,
        body_quat_wxyz: np.ndarray,
    ) -> None:
        rr, stream, site = self.rr, self.stream, self.site
        n = len(sim_s)
        times = [
            rr.TimeColumn("sim_time", duration=sim_s),
            rr.TimeColumn(
                "wall_time", timestamp=(wall_ns + self.wall_anchor_ns).astype("datetime64[ns]")
            ),
        ]
        for k, name in enumerate(self.scalar_names):
            stream.send_columns(
                f"plots/{name}/{site}", indexes=times,
                columns=rr.Scalars.columns(scalars=scalars[:, k].copy()), strict=True,
            )  # fmt: skip
        ee = vectors[:, self.ee].copy()
        stream.send_columns(
            f"{site}/world/ee/pose", indexes=times,
            columns=rr.Transform3D.columns(translation=ee, quaternion=quat_xyzw), strict=True,
        )  # fmt: skip
        for k, name in enumerate(self.vector_names):
            if k != self.ee:
                stream.send_columns(
                    f"{site}/world/{name}", indexes=times,
                    columns=rr.Points3D.columns(positions=vectors[:, k].copy()), strict=True,
                )  # fmt: skip
        if self.scene is not None:
            self.scene.columns(times, joints, body_pos, body_quat_wxyz)
        # One strip segment per flush, joined to the previous one: a growing line.
        seg = ee if self.last_point is None else np.vstack([self.last_point, ee])
        self.last_point = ee[-1].copy()
        stream.set_time("sim_time", duration=float(sim_s[n - 1]))
        stream.log(
            f"{site}/world/ee/trajectory",
            rr.LineStrips3D([seg], radii=0.002, colors=SITE_COLORS[site]),
        )
        self.rows_sent += n


PLOT_TABS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("tracking error [m]", ("tracking_error_m",)),
    ("coupling force [N]", ("coupling_force_n",)),
    ("link: latency, round trip, age [ms]", ("latency_ms", "rtt_ms", "age_ms")),
    ("dropped messages", ("drops",)),
    ("loop slack [ms]", ("slack_ms",)),
    ("gripper closed", ("gripper_closed",)),
    ("chart centre", ("chart_n1",)),
    (
        "passivity: port energy in, out, dissipated [J]",
        ("energy_in_j", "energy_out_j", "energy_dissipated_j"),
    ),
    ("passivity: damping [N s/m], drift [m]", ("damping_n_s_per_m", "drift_m")),
    (
        "passivity, rotation: energy in, out, dissipated [J], damping [N m s/rad]",
        (
            "energy_rot_in_j",
            "energy_rot_out_j",
            "energy_rot_dissipated_j",
            "damping_rot_n_m_s_per_rad",
        ),
    ),
)
"""The time-series tabs: a title and the ``plots/<name>`` series each shows (both sites)."""
CAMERA_POSITION_M = (1.55, -1.05, 0.95)
"""Where the 3-D views' camera starts, in each workspace's frame [m] (front right, above)."""
CAMERA_TARGET_M = (0.42, 0.0, 0.18)
"""What it looks at: the middle of the objects' area [m]."""


def blueprint() -> Any:
    """The layout: both workspaces large in 3-D on top; the time series in tabs and the
    events log below. The robots' collision geometry is hidden (the visual meshes show).
    """
    import rerun.blueprint as rrb

    trail = rrb.VisibleTimeRange(
        "sim_time",
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    eye = rrb.EyeControls3D(
        position=CAMERA_POSITION_M, look_target=CAMERA_TARGET_M, eye_up=(0.0, 0.0, 1.0)
    )
    views_3d = [
        rrb.Spatial3DView(
            origin=f"/{site}",
            contents=["$origin/**", "- $origin/panda/collision_geometries/**"],
            name=f"{site} workspace",
            time_ranges=[trail],
            eye_controls=eye,
        )
        for site in SITES
    ]
    tabs = [
        rrb.TimeSeriesView(origin="/plots", contents=[f"/plots/{n}/**" for n in names], name=title)
        for title, names in PLOT_TABS
    ]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*views_3d),
            rrb.Horizontal(
                rrb.Tabs(*tabs, active_tab=0),
                rrb.TextLogView(origin="/events", name="events"),
                column_shares=[3, 2],
            ),
            row_shares=[3, 1.4],
        ),
        # following: a live viewer shows the newest tick, a finished run opens at its end
        # (whole plots, the robots where they stopped), not at t = 0
        rrb.TimePanel(timeline="sim_time", state="collapsed", play_state="following"),
        collapse_panels=True,
    )


if __name__ == "__main__":  # python -m telemap.core.recording.writer FD
    _conn = Connection(int(sys.argv[1]))
    _writer_main(_conn, *_conn.recv())
