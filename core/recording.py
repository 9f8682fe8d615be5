"""Rerun recording for the sites, built so that recording never costs the control loop.

A single ``rr.log`` call costs ~50–100 µs and a ``send_columns`` call a few hundred, far
too much for a 1 kHz loop that also controls a robot. So the loop only writes numbers into
preallocated column buffers (:meth:`Recorder.sample`, a few array stores); every
``flush_period_s`` the filled rows are queued, and a sender thread pipes them to a writer
**process** (nice +10) that owns the Rerun stream and sends them with ``send_columns``
(one call per entity, all rows at once). Rare things (events, object sets) take the same
way. Rerun's Python work thus takes neither the loop's GIL nor, on a contended CPU, its
core.

Both sites log into **one** recording: they share the recording id (the run id), each
writes its own ``<site>.rrd``, and the viewer merges files with the same id.

Entity layout (``<site>`` is ``local`` or ``remote``; 3D entities are in the world frame of
that site's workspace):

- ``<site>/world/ee/trajectory``: the end-effector path, as line-strip segments, one per
  flush; the blueprint shows them over all time, so the strip grows.
- ``<site>/world/ee/pose``: the current end-effector pose (Transform3D with axes).
- ``<site>/world/target``: the mapped peer state this site tracks.
- ``<site>/world/objects``: the object set of the workspace (points with labels).
- ``<site>/world/grid``: the mapping's reshaped grid (static).
- ``plots/<name>/<site>``: time series (tracking error, coupling force, latency, …).
- ``events/<site>``: link and safety events as text logs.

Timelines: ``sim_time`` (the site's simulated or robot time) and ``wall_time``.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import queue
import select
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from telemap.errors import ConfigError

SITES = ("local", "remote")
READY_TIMEOUT_S = 60.0
"""How long a site waits for its recording writer process to start [s]."""
WRITER_NICE = 10
"""Nice increment of the writer process: the scheduler favours the control loop."""
SITE_COLORS = {"local": (66, 135, 245), "remote": (245, 120, 66)}


@dataclass(frozen=True)
class RecordingConfig:
    """Where a site's recording goes.

    Attributes:
        run_id: Recording id shared by both sites of one run.
        path: ``.rrd`` file to write, or None.
        connect_url: gRPC URL of a running viewer to stream to, or None.
        spawn_viewer: Start a native viewer (needs a display; refused without one).
        flush_period_s: How often buffered samples are sent, in [s].
        capacity: Rows a buffer holds before it is flushed early.
    """

    run_id: str
    path: Path | None = None
    connect_url: str | None = None
    spawn_viewer: bool = False
    flush_period_s: float = 0.5
    capacity: int = 512

    def __post_init__(self) -> None:
        if not self.run_id:
            raise ConfigError("recording: run_id must not be empty")
        if not (0.0 < self.flush_period_s <= 10.0):
            raise ConfigError(f"recording: flush period {self.flush_period_s} s not in (0, 10]")
        if self.capacity < 2:
            raise ConfigError(f"recording: capacity {self.capacity} must be at least 2")

    @property
    def enabled(self) -> bool:
        """Whether anything will be recorded."""
        return self.path is not None or self.connect_url is not None or self.spawn_viewer


def has_display() -> bool:
    """True when a graphical display is reachable (X11 or Wayland)."""
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class _Columns:
    """Preallocated column buffers for one flush period."""

    def __init__(self, capacity: int, n_scalars: int, n_vectors: int) -> None:
        self.sim_s = np.zeros(capacity)
        self.wall_ns = np.zeros(capacity, dtype=np.int64)
        self.scalars = np.zeros((capacity, n_scalars))
        self.vectors = np.zeros((capacity, n_vectors, 3))
        self.quat_xyzw = np.zeros((capacity, 4))
        self.n = 0

    def rows(self) -> tuple[np.ndarray, ...]:
        """Copies of the filled rows (what is sent to the writer)."""
        n = self.n
        return (
            self.sim_s[:n].copy(), self.wall_ns[:n].copy(), self.scalars[:n].copy(),
            self.vectors[:n].copy(), self.quat_xyzw[:n].copy(),
        )  # fmt: skip


class Recorder:
    """Buffered Rerun logging for one site.

    The loop's side (:meth:`sample`, :meth:`event`, ...) only stores numbers or queues a
    tuple. A sender thread pickles full buffers into a pipe to a **writer process**, which
    owns the Rerun recording stream and runs at a lower priority (nice +10): all of Rerun's
    Python work (Arrow conversion in ``send_columns``) happens outside the control loop's
    process, so it takes neither the loop's GIL nor, when the CPU is contended, its core.

    Args:
        config: Where to record.
        site: ``"local"`` or ``"remote"``.
        scalars: Names of the time series sampled by :meth:`sample`, each logged at
            ``plots/<name>/<site>``.
        vectors: Names of the 3-vectors sampled by :meth:`sample`; ``"ee"`` is the
            end-effector position (drawn as the trajectory and the pose), any other is
            drawn as a point at ``<site>/world/<name>``.
    """

    def __init__(
        self,
        config: RecordingConfig,
        site: str,
        scalars: Sequence[str],
        vectors: Sequence[str] = ("ee", "target"),
    ) -> None:
        if site not in SITES:
            raise ConfigError(f"recording: site must be one of {SITES}, got {site!r}")
        if "ee" not in vectors:
            raise ConfigError("recording: the vectors must include 'ee'")
        if config.spawn_viewer and not has_display():
            raise ConfigError(
                "--spawn-viewer needs a display; stream to a viewer elsewhere with a "
                "gRPC URL (--connect), or open the .rrd later with telemap view"
            )
        self.config = config
        self.site = site
        self.scalar_names = tuple(scalars)
        self.vector_names = tuple(vectors)
        n_s, n_v = len(self.scalar_names), len(self.vector_names)
        self._cols = _Columns(config.capacity, n_s, n_v)
        self._flush_ns = round(config.flush_period_s * 1e9)
        self._next_flush_ns = time.monotonic_ns() + self._flush_ns
        self._queue: queue.Queue[tuple[Any, ...] | None] = queue.Queue()
        self.rows_sent = 0
        self.errors = 0
        self._closed = False
        if config.path is not None:
            Path(config.path).parent.mkdir(parents=True, exist_ok=True)
        # The writer is a fresh interpreter (no Zenoh threads, no copy of the site) started
        # with `python -m telemap.core.recording`, talking over two pipes of its own: not
        # multiprocessing, which re-imports the caller's main module in the child.
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "telemap.core.recording", str(to_child_r), str(from_child_w)],
            pass_fds=(to_child_r, from_child_w),
            stdin=subprocess.DEVNULL,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        self._conn = FramedPipe(from_child_r, to_child_w)
        anchor = time.time_ns() - time.monotonic_ns()
        self._conn.send((config, site, self.scalar_names, self.vector_names, anchor))
        # Wait until the writer has imported Rerun and opened its sinks, so that this cost
        # is paid before the control loop starts, not during its first seconds.
        try:
            ready = self._conn.poll(READY_TIMEOUT_S) and self._conn.recv() == "ready"
        except (EOFError, OSError):
            ready = False
        if not ready:
            self._proc.kill()
            self._conn.close()
            raise ConfigError(f"recording: the writer process did not start ({config.path})")
        self._thread = threading.Thread(target=self._pump, name=f"rerun-{site}", daemon=True)
        self._thread.start()

    # -- the loop's side: cheap ------------------------------------------------------------
    def sample(
        self,
        sim_time_s: float,
        scalars: npt.NDArray[np.float64] | Sequence[float],
        vectors: npt.NDArray[np.float64],
        quat_wxyz: npt.NDArray[np.float64],
    ) -> None:
        """Buffer one row: the scalars, the vectors (len(vectors), 3) and the EE orientation."""
        c = self._cols
        i = c.n
        c.sim_s[i] = sim_time_s
        c.wall_ns[i] = time.monotonic_ns()
        c.scalars[i] = scalars
        c.vectors[i] = vectors
        c.quat_xyzw[i, :3] = quat_wxyz[1:]
        c.quat_xyzw[i, 3] = quat_wxyz[0]
        c.n = i + 1
        if c.n == len(c.sim_s) or c.wall_ns[i] >= self._next_flush_ns:
            self._hand_over()

    def event(self, sim_time_s: float, text: str, level: str = "INFO") -> None:
        """Log a text event (link or safety) at ``events/<site>``."""
        self._queue.put(("event", float(sim_time_s), str(text), str(level)))

    def objects(
        self,
        sim_time_s: float,
        positions_m: npt.NDArray[np.float64],
        labels: Sequence[str],
        workspace: str | None = None,
    ) -> None:
        """Log an object set at ``<workspace>/world/objects`` (default: this site's)."""
        pos = np.array(positions_m, dtype=float)
        self._queue.put(("objects", float(sim_time_s), pos, list(labels), workspace or self.site))

    def static_lines(self, path: str, strips: Sequence[npt.NDArray[np.float64]]) -> None:
        """Log static line strips (e.g. the mapping's reshaped grid) at ``path``."""
        self._queue.put(("lines", path, [np.array(s, dtype=float) for s in strips]))

    def static_axes(self, length_m: float = 0.08) -> None:
        """Draw the end-effector pose as axes of ``length_m`` [m] (static)."""
        self._queue.put(("axes", float(length_m)))

    def close(self) -> None:
        """Send what is buffered, stop the writer (it flushes the sinks) and wait for it."""
        if self._closed:
            return
        self._closed = True
        self._hand_over()
        self._queue.put(None)
        self._thread.join(timeout=40.0)
        try:
            self._proc.wait(timeout=30.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
            self.errors += 1

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- hand-over to the writer process ----------------------------------------------------
    def _hand_over(self) -> None:
        self._next_flush_ns = time.monotonic_ns() + self._flush_ns
        c = self._cols
        if c.n == 0:
            return
        self._queue.put(("columns", *c.rows()))
        c.n = 0

    def _pump(self) -> None:
        """Sender thread: pickle queued items into the pipe; at the end, read the tally."""
        conn = self._conn
        while True:
            item = self._queue.get()
            try:
                conn.send(item)
            except (OSError, ValueError, pickle.PicklingError):  # writer gone: count it,
                self.errors += 1  # never raise into the loop
            if item is None:
                break
        try:
            if conn.poll(30.0):
                self.rows_sent, errors = conn.recv()
                self.errors += errors
        except (OSError, EOFError):
            self.errors += 1
        conn.close()


class FramedPipe:
    """Length-prefixed pickle frames over a pair of pipe file descriptors (both ends ours)."""

    def __init__(self, fd_in: int, fd_out: int) -> None:
        self._fd_in = fd_in
        self._fd_out = fd_out

    def send(self, obj: Any) -> None:
        data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        view = memoryview(len(data).to_bytes(8, "little") + data)
        while view:
            view = view[os.write(self._fd_out, view) :]

    def _read(self, n: int) -> bytes:
        chunks = []
        while n:
            chunk = os.read(self._fd_in, min(n, 1 << 20))
            if not chunk:
                raise EOFError("the other end closed the pipe")
            chunks.append(chunk)
            n -= len(chunk)
        return b"".join(chunks)

    def recv(self) -> Any:
        size = int.from_bytes(self._read(8), "little")
        return pickle.loads(self._read(size))

    def poll(self, timeout_s: float) -> bool:
        """Whether a frame (or EOF) can be read within ``timeout_s`` [s]."""
        return bool(select.select([self._fd_in], [], [], timeout_s)[0])

    def close(self) -> None:
        for fd in (self._fd_in, self._fd_out):
            with contextlib.suppress(OSError):
                os.close(fd)


def _writer_main(
    conn: Any,
    config: RecordingConfig,
    site: str,
    scalar_names: tuple[str, ...],
    vector_names: tuple[str, ...],
    wall_anchor_ns: int,
) -> None:
    """The writer process: owns the Rerun stream, logs what the pipe brings, then flushes."""
    with contextlib.suppress(OSError):
        os.nice(WRITER_NICE)
    import rerun as rr

    stream = rr.RecordingStream("telemap", recording_id=config.run_id)
    sinks: list[Any] = []
    if config.path is not None:
        sinks.append(rr.FileSink(str(config.path)))
    if config.spawn_viewer:
        rr.spawn(connect=False)
    if config.connect_url is not None or config.spawn_viewer:
        sinks.append(rr.GrpcSink(config.connect_url or "rerun+http://127.0.0.1:9876/proxy"))
    if sinks:
        stream.set_sinks(*sinks, default_blueprint=blueprint())
    writer = _Writer(rr, stream, site, scalar_names, vector_names, wall_anchor_ns)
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
    stream.flush()
    stream.disconnect()  # closes the file sink, which writes the footer
    with contextlib.suppress(OSError):
        conn.send((writer.rows_sent, writer.errors))
    conn.close()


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
        self.rows_sent = 0
        self.errors = 0

    def handle(self, item: tuple[Any, ...]) -> None:
        rr, stream, kind = self.rr, self.stream, item[0]
        if kind == "columns":
            self.columns(*item[1:])
        elif kind == "event":
            _, t, text, level = item
            stream.set_time("sim_time", duration=t)
            stream.log(f"events/{self.site}", rr.TextLog(text, level=level))
        elif kind == "objects":
            _, t, pos, labels, ws = item
            stream.set_time("sim_time", duration=t)
            stream.log(
                f"{ws}/world/objects",
                rr.Points3D(pos, labels=labels, radii=0.02, colors=(40, 180, 90)),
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
        # One strip segment per flush, joined to the previous one: a growing line.
        seg = ee if self.last_point is None else np.vstack([self.last_point, ee])
        self.last_point = ee[-1].copy()
        stream.set_time("sim_time", duration=float(sim_s[n - 1]))
        stream.log(
            f"{site}/world/ee/trajectory",
            rr.LineStrips3D([seg], radii=0.002, colors=SITE_COLORS[site]),
        )
        self.rows_sent += n


def log_static_setup(recorder: Recorder) -> None:
    """Log the static parts every site has (the end-effector pose axes)."""
    recorder.static_axes()


PLOTS: tuple[tuple[str, str], ...] = (
    ("tracking_error_m", "tracking error [m]"),
    ("coupling_force_n", "coupling force [N]"),
    ("latency_ms", "one-way latency [ms]"),
    ("rtt_ms", "round trip [ms]"),
    ("age_ms", "message age [ms]"),
    ("drops", "dropped messages"),
    ("slack_ms", "loop slack [ms]"),
)


def blueprint() -> Any:
    """The layout: both workspaces side by side in 3D, time series below, events last."""
    import rerun.blueprint as rrb

    trail = rrb.VisibleTimeRange(
        "sim_time",
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    views_3d = [
        rrb.Spatial3DView(origin=f"/{site}/world", name=f"{site} workspace", time_ranges=[trail])
        for site in SITES
    ]
    plots = [rrb.TimeSeriesView(origin=f"/plots/{name}", name=title) for name, title in PLOTS]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*views_3d),
            rrb.Grid(*plots),
            rrb.Horizontal(
                rrb.TextLogView(origin="/events", name="events"),
            ),
            row_shares=[3, 2, 1],
        ),
        collapse_panels=True,
    )


def read_entities(path: str | Path) -> dict[str, int]:
    """Read a ``.rrd`` back with Rerun's own reader: rows per entity path (static included).

    Uses ``rerun.chunk.RrdReader`` (rerun 0.41 has no ``rerun.dataframe``).
    """
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).store().stream():
        entity = chunk.entity_path.lstrip("/")
        rows[entity] = rows.get(entity, 0) + chunk.num_rows
    return rows


def read_series(
    path: str | Path, entity: str, component: str, timeline: str = "sim_time"
) -> tuple[np.ndarray, np.ndarray]:
    """Read one component of an entity back: (time, values), sorted by time.

    Args:
        path: The ``.rrd`` file.
        entity: Entity path, e.g. ``plots/latency_ms/local`` or ``remote/world/target``.
        component: Column name or its end, e.g. ``Scalars:scalars``, ``Points3D:positions``,
            ``Transform3D:translation``.
        timeline: ``sim_time`` (returned in [s]) or ``wall_time`` (returned in [ns]).

    Returns:
        Times (M,) and values (M, ...) with one row per logged instance.
    """
    from rerun.chunk import RrdReader

    times: list[np.ndarray] = []
    values: list[np.ndarray] = []
    for chunk in RrdReader(str(path)).store().stream():
        if chunk.entity_path.lstrip("/") != entity.lstrip("/"):
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        vcols = [n for n in names if n.endswith(component)]
        if timeline not in names or not vcols:
            continue
        t = batch.column(timeline).cast("int64").to_numpy(zero_copy_only=False)
        rows = batch.column(vcols[0]).to_pylist()
        for ti, row in zip(t, rows, strict=True):
            if row is None:
                continue
            for instance in row:
                times.append(np.asarray(ti))
                values.append(np.asarray(instance, dtype=float))
    if not times:
        raise ConfigError(f"recording {path}: no {component!r} of entity {entity!r}")
    t_all = np.array(times, dtype=np.int64)
    v_all = np.array(values)
    order = np.argsort(t_all, kind="stable")
    t_sorted = t_all[order]
    return (t_sorted * 1e-9 if timeline == "sim_time" else t_sorted), v_all[order]


def read_scalars(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a scalar series back: (sim_time [s], values), sorted by time."""
    return read_series(path, entity, "Scalars:scalars")


if __name__ == "__main__":  # the writer process: python -m telemap.core.recording FD_IN FD_OUT
    _pipe = FramedPipe(int(sys.argv[1]), int(sys.argv[2]))
    _writer_main(_pipe, *_pipe.recv())
