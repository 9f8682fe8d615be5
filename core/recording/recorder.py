"""The loop's side of the recording: a few array stores per sample, a thread that pipes them.

:meth:`Recorder.sample` writes a row into preallocated column buffers; a full buffer, or one
older than the flush period, is queued for a sender thread that pickles it into a pipe to
the writer process (:mod:`telemap.core.recording.writer`). See :mod:`telemap.core.recording`.
"""

from __future__ import annotations

import os
import pickle
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from multiprocessing import Pipe
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from telemap.core.recording.config import RecordingConfig
from telemap.core.recording.scene import BodyProbe, SceneSpec
from telemap.errors import ConfigError
from telemap.protocol import SITES

READY_TIMEOUT_S = 60.0
"""How long a site waits for its recording writer process to start [s]."""
N_JOINT_COLUMNS = 8
"""Joint columns of a row: the 7 arm angles q [rad] and the gripper opening [m]."""


class _Columns:
    """Preallocated column buffers for one flush period."""

    def __init__(self, capacity: int, n_scalars: int, n_vectors: int, n_bodies: int) -> None:
        self.sim_s = np.zeros(capacity)
        self.wall_ns = np.zeros(capacity, dtype=np.int64)
        self.scalars = np.zeros((capacity, n_scalars))
        self.vectors = np.zeros((capacity, n_vectors, 3))
        self.quat_xyzw = np.zeros((capacity, 4))
        self.joints = np.zeros((capacity, N_JOINT_COLUMNS))
        self.body_pos = np.zeros((capacity, n_bodies, 3))
        self.body_quat_wxyz = np.zeros((capacity, n_bodies, 4))
        self.n = 0

    def rows(self) -> tuple[np.ndarray, ...]:
        """Copies of the filled rows (what is sent to the writer)."""
        n = self.n
        return (
            self.sim_s[:n].copy(), self.wall_ns[:n].copy(), self.scalars[:n].copy(),
            self.vectors[:n].copy(), self.quat_xyzw[:n].copy(), self.joints[:n].copy(),
            self.body_pos[:n].copy(), self.body_quat_wxyz[:n].copy(),
        )  # fmt: skip


WRITER_ENV = {"MIMALLOC_PURGE_DELAY": "0"}
"""Environment the recording writer starts with (a value already set in ours wins).

rerun-sdk's bindings allocate with mimalloc, which by default purges freed memory (gives
it back to the system) after a delay (its ``purge_delay``, 10 ms), and with 0 at once; in
a long recording the default kept about twice as much resident: a writer fed a
site's rows at 20× real speed (``benchmarks.bench_writer --pace 20 --minutes 40
--objects-hz 0``) grew by 26.6–27.8 MB in 40 simulated minutes by default and by
12.2–13.2 MB with ``MIMALLOC_PURGE_DELAY=0`` (two runs each)."""


def writer_env() -> dict[str, str]:
    """This process's environment with :data:`WRITER_ENV` added where not set."""
    return {**WRITER_ENV, **os.environ}


class Recorder:
    """Buffered Rerun logging for one site.

    The loop's side (:meth:`sample`, :meth:`event`, ...) only stores numbers or queues a
    tuple. A sender thread pickles full buffers into a pipe to a **writer process**, which
    owns the Rerun recording stream and runs at a lower priority (SCHED_BATCH, nice +10):
    all of Rerun's Python work (Arrow conversion in ``send_columns``) happens outside the
    control loop's process, so it takes neither the loop's GIL nor, when the CPU is
    contended, its core.

    Args:
        config: Where to record.
        site: ``"local"`` or ``"remote"``.
        scalars: Names of the time series sampled by :meth:`sample`, each logged at
            ``plots/<name>/<site>``.
        vectors: Names of the 3-vectors sampled by :meth:`sample`; ``"ee"`` is the
            end-effector position (drawn as the trajectory and the pose), any other is
            drawn as a point at ``<site>/world/<name>``.
        scene: The robot and the objects to draw (:class:`SceneSpec`), or None: then no
            robot is drawn and the joint columns are ignored. The writer loads its URDF
            before the loop starts, so a URDF it cannot read is an error here.
        backend: The simulator whose moving bodies (``scene.bodies``) are sampled with
            every row, or None (a real robot: objects stay where the scene puts them).

    Raises:
        ConfigError: Bad site or vectors; the writer did not start or cannot load the URDF.
    """

    def __init__(
        self,
        config: RecordingConfig,
        site: str,
        scalars: Sequence[str],
        vectors: Sequence[str] = ("ee", "target"),
        *,
        scene: SceneSpec | None = None,
        backend: Any = None,
    ) -> None:
        if site not in SITES:
            raise ConfigError(f"recording: site must be one of {SITES}, got {site!r}")
        if "ee" not in vectors:
            raise ConfigError("recording: the vectors must include 'ee'")
        self.config = config
        self.site = site
        self.scalar_names = tuple(scalars)
        self.vector_names = tuple(vectors)
        n_s, n_v = len(self.scalar_names), len(self.vector_names)
        self._probe = BodyProbe.of(backend, scene) if scene is not None else None
        if scene is not None and self._probe is None and scene.bodies:
            scene = replace(scene, bodies=())  # nothing samples them: draw them static
        n_b = self._probe.n if self._probe is not None else 0
        self._cols = _Columns(config.capacity, n_s, n_v, n_b)
        self._flush_ns = round(config.flush_period_s * 1e9)
        self._next_flush_ns = time.monotonic_ns() + self._flush_ns
        self._queue: queue.Queue[tuple[Any, ...] | None] = queue.Queue()
        self.rows_sent = 0
        self.errors = 0
        self._closed = False
        if config.path is not None:
            Path(config.path).parent.mkdir(parents=True, exist_ok=True)
        # The writer is a fresh interpreter (no Zenoh threads, no copy of the site) started
        # with `python -m telemap.core.recording.writer FD`: not multiprocessing's process
        # start, which re-imports the caller's main module in the child (spawn) or copies the
        # site's threads and sessions (fork). Only the pipe is multiprocessing's: a duplex
        # `Pipe()` (a socket pair with length-prefixed pickle frames), its child end passed
        # to the writer by file descriptor.
        self._conn, child = Pipe(duplex=True)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "telemap.core.recording.writer", str(child.fileno())],
                pass_fds=(child.fileno(),),
                stdin=subprocess.DEVNULL,
                env=writer_env(),
            )
        except OSError:
            self._conn.close()
            raise
        finally:
            child.close()
        anchor = time.time_ns() - time.monotonic_ns()
        self._conn.send((config, site, self.scalar_names, self.vector_names, anchor, scene))
        # Wait until the writer has imported Rerun and opened its sinks, so that this cost
        # is paid before the control loop starts, not during its first seconds.
        try:
            answer = self._conn.recv() if self._conn.poll(READY_TIMEOUT_S) else None
        except (EOFError, OSError):
            answer = None
        if answer != "ready":
            self._proc.kill()
            self._proc.wait()
            self._conn.close()
            if isinstance(answer, tuple) and answer[0] == "error":
                raise ConfigError(f"recording: {answer[1]}")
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
        q_rad: npt.NDArray[np.float64] | None = None,
        gripper_width_m: float = 0.0,
    ) -> None:
        """Buffer one row: the scalars, the vectors (len(vectors), 3), the EE orientation,
        the joint angles q (7,) [rad] with the gripper opening [m] (drawn as the robot), and
        the poses of the scene's moving bodies (read from the simulator here).
        """
        c = self._cols
        i = c.n
        c.sim_s[i] = sim_time_s
        c.wall_ns[i] = time.monotonic_ns()
        c.scalars[i] = scalars
        c.vectors[i] = vectors
        c.quat_xyzw[i, :3] = quat_wxyz[1:]
        c.quat_xyzw[i, 3] = quat_wxyz[0]
        if q_rad is not None:
            c.joints[i, :7] = q_rad
            c.joints[i, 7] = gripper_width_m
        if self._probe is not None:
            self._probe.fill(c.body_pos[i], c.body_quat_wxyz[i])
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

    @property
    def writer_pid(self) -> int:
        """The writer process's id (for its resident memory, scheduling, environment)."""
        return self._proc.pid

    @property
    def queued(self) -> int:
        """Items waiting for the thread that pipes them to the writer (how far it is behind)."""
        return self._queue.qsize()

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


def log_static_setup(recorder: Recorder) -> None:
    """Log the static parts every site has (the end-effector pose axes)."""
    recorder.static_axes()
