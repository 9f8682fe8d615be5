"""Interactive mode: the MuJoCo viewer on a simulated workspace, where a display exists.

MuJoCo's viewer kills the whole process when GLFW cannot start, so nothing here imports
``mujoco.viewer`` before :func:`display_available` says a display is there
(``DISPLAY`` or ``WAYLAND_DISPLAY`` set). In the viewer a person drags the arm with the
mouse (double-click a link, Ctrl + right drag): the viewer's perturbation force acts on the
arm while the controller runs in FREE mode (gravity compensation), like an operator
moving a Panda by hand.
"""

from __future__ import annotations

import time
from types import TracebackType
from typing import Any

from telemap.display import has_display as display_available
from telemap.robot.controller import ImpedanceController
from telemap.robot.errors import RobotError
from telemap.robot.model import PandaModel
from telemap.robot.types import ControlMode
from telemap.robot.world import SimulatedWorkspace

__all__ = ["ViewerWindow", "display_available", "run_interactive"]


def _require_display() -> None:
    if not display_available():
        raise RobotError(
            "no display (DISPLAY and WAYLAND_DISPLAY are unset): the MuJoCo viewer cannot "
            "open here; run headless with the virtual operator instead"
        )


class ViewerWindow:
    """A passive MuJoCo viewer on a simulated workspace (use as a context manager).

    Call :meth:`sync` from the control loop (every ~16 ms is enough).

    Raises:
        RobotError: No display.
    """

    def __init__(self, sim: SimulatedWorkspace) -> None:
        _require_display()
        import mujoco.viewer  # only now: GLFW would abort the process without a display

        self.sim = sim
        self._handle: Any = mujoco.viewer.launch_passive(sim.model, sim.data)

    def is_running(self) -> bool:
        """False once the window was closed."""
        return bool(self._handle.is_running())

    def sync(self) -> None:
        """Draw the current simulation state (and read the mouse perturbation)."""
        self._handle.sync()

    def close(self) -> None:
        """Close the window."""
        self._handle.close()

    def __enter__(self) -> ViewerWindow:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def run_interactive(sim: SimulatedWorkspace, duration_s: float | None = None) -> float:
    """Let a person move the arm of ``sim`` by hand in the viewer, in real time.

    Args:
        sim: The workspace to show (usually the local one).
        duration_s: Stop after this much simulated time [s] (None: until the window closes).

    Returns:
        The simulated time reached [s].

    Raises:
        RobotError: No display.
    """
    _require_display()
    ctl = ImpedanceController(PandaModel(sim.ws.base), dt_s=sim.dt_s)
    with ViewerWindow(sim) as window:
        t0 = time.monotonic()
        start = sim.time_s
        ticks = 0
        while window.is_running():
            if duration_s is not None and sim.time_s - start >= duration_s:
                break
            ctl.observe(sim.read())
            sim.write(ctl.compute(None, ControlMode.FREE))
            sim.step()
            ticks += 1
            if ticks % 16 == 0:
                window.sync()
                ahead = (sim.time_s - start) - (time.monotonic() - t0)
                if ahead > 0:
                    time.sleep(ahead)
    return sim.time_s
