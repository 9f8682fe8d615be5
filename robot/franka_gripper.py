"""The Franka Hand off the 1 kHz loop: ``Gripper.grasp``/``move`` in a process of its own.

``Gripper.move`` and ``Gripper.grasp`` block until the fingers stop (up to a second or
two), and pylibfranka's bindings keep the GIL while they block (measured here on the
``Gripper`` and ``Robot`` constructors: another Python thread does not run meanwhile), so
a thread would stall the control loop. :class:`GripperClient` therefore runs
:func:`serve` in a spawned child process with its own connection to the gripper, and the
loop only sends it a boolean through a pipe. :func:`serve` takes the newest command
(older ones that queued up while the fingers moved are dropped) and reports the width.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import signal
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from telemap.robot.errors import RobotError

__all__ = ["GripperClient", "GripperParameters", "serve"]


@dataclass(frozen=True)
class GripperParameters:
    """How the hand closes and opens.

    Attributes:
        open_width_m: Width ``move`` opens to [m] (the Franka Hand's maximum is 0.08).
        speed_mps: Finger speed of both motions [m/s].
        force_n: Grasping force [N].
        epsilon_outer_m: ``grasp`` succeeds for any object narrower than this [m] (the
            grasp aims at width 0: whatever is between the fingers counts).
    """

    open_width_m: float = 0.08
    speed_mps: float = 0.1
    force_n: float = 20.0
    epsilon_outer_m: float = 0.08

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ("open_width_m", 0.0, 0.08),
            ("speed_mps", 1e-3, 0.2),
            ("force_n", 1.0, 70.0),
            ("epsilon_outer_m", 0.0, 0.08),
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise RobotError(f"GripperParameters.{name} must be in [{lo}, {hi}], got {v!r}")


def serve(gripper: Any, conn: Connection, params: GripperParameters) -> None:
    """Run commands from ``conn`` on ``gripper`` until ``None`` arrives or the pipe closes.

    Each command is a bool (True: ``grasp``, False: ``move`` to open); the newest pending
    one wins. After each, ``("done", closed, ok, width_m, error)`` goes back on ``conn``.
    """
    while True:
        try:
            cmd = conn.recv()
            while conn.poll():  # the fingers were busy: only the newest command matters
                cmd = conn.recv()
        except (EOFError, OSError):
            return
        if cmd is None:
            return
        closed = bool(cmd)
        error = ""
        try:
            if closed:
                ok = bool(
                    gripper.grasp(
                        0.0,
                        params.speed_mps,
                        params.force_n,
                        epsilon_inner=0.005,
                        epsilon_outer=params.epsilon_outer_m,
                    )
                )
            else:
                ok = bool(gripper.move(params.open_width_m, params.speed_mps))
            width = float(gripper.read_once().width)
        except Exception as exc:  # libfranka's CommandException / NetworkException
            ok, width, error = False, math.nan, f"{type(exc).__name__}: {exc}"
        try:
            conn.send(("done", closed, ok, width, error))
        except (BrokenPipeError, OSError):
            return


def _child(host: str, conn: Connection, params: GripperParameters) -> None:
    """Entry of the gripper process: connect, say so, serve."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the site stops us through the pipe
    try:
        import pylibfranka

        gripper = pylibfranka.Gripper(host)
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", float(gripper.read_once().width)))
    serve(gripper, conn, params)


class GripperClient:
    """The loop's end of the gripper process; :meth:`command` never blocks.

    Args:
        host: The robot's address (the gripper listens there too).
        params: How to close and open.
        connect_timeout_s: How long the child may take to connect [s].

    Raises:
        RobotError: The child could not connect within the timeout (its reason).
    """

    def __init__(
        self, host: str, params: GripperParameters | None = None, connect_timeout_s: float = 5.0
    ) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_child,
            args=(host, child, params or GripperParameters()),
            name="telemap-gripper",
            daemon=True,
        )
        self._proc.start()
        child.close()
        self.width_m = math.nan
        self.last_error = ""
        if not self._conn.poll(connect_timeout_s):
            self.close()
            raise RobotError(f"gripper at {host}: no answer within {connect_timeout_s:g} s")
        kind, value = self._conn.recv()
        if kind != "ready":
            self.close()
            raise RobotError(f"gripper at {host}: {value}")
        self.width_m = float(value)

    def command(self, closed: bool) -> None:
        """Ask for a grasp (True) or an opening (False); returns at once."""
        self.poll()
        self._conn.send(bool(closed))

    def poll(self) -> None:
        """Take the reports that arrived (width, last error) without blocking."""
        while self._conn.poll():
            _, _closed, ok, width, error = self._conn.recv()
            self.width_m = width
            if not ok:
                self.last_error = error or "the fingers did not reach their target"

    def close(self) -> None:
        """Stop the process (it finishes the motion under way). Safe to call twice."""
        if self._proc.is_alive():
            with contextlib.suppress(BrokenPipeError, OSError):
                self._conn.send(None)
            self._proc.join(3.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(1.0)
        self._conn.close()
