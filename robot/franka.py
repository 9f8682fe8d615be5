"""A real Franka Panda behind :class:`telemap.robot.backend.RobotBackend` (pylibfranka).

``pip install 'telemap[franka]'`` brings Franka's official bindings (``pylibfranka``).
:func:`telemap.robot.franka_connect.connect` opens the robot; the sites use the backend
exactly like the simulator:

- **Clock.** :attr:`FrankaBackend.clock` paces the loop: its ``wait()`` blocks in
  libfranka's ``readOnce`` until the robot's next 1 kHz state packet (the robot's clock,
  not the wall clock), and keeps that state for the next :meth:`FrankaBackend.read`.
- **Torques.** libfranka adds gravity compensation itself, so the law sends
  τ = Jᵀf + τ_null + c only (:attr:`FrankaBackend.robot_adds_gravity`; the model is
  :func:`telemap.robot.franka_model.without_gravity` or
  :class:`telemap.robot.franka_model.FrankaModel`). telemap's saturation and torque-rate
  limit still apply (in the controller); libfranka's collision thresholds are set from
  :class:`telemap.robot.franka_connect.FrankaConfig` with ``set_collision_behavior``.
- **Faults.** A reflex or a ``ControlException`` (from ``readOnce``/``writeOnce``) ends the
  torque control: :attr:`FrankaBackend.fault` then holds the reason, nothing more is sent
  (the robot has stopped itself), the clock keeps ticking on ``Robot.read_once``, and the
  site loop reports the hold. Recovery is an operator's command, never automatic:
  :meth:`FrankaBackend.request_recovery` (the site runner maps SIGUSR1 to it) runs
  ``automatic_error_recovery`` at the next tick, and the next write restarts the control.
- **Gripper.** ``Gripper.grasp``/``move`` block: they run in a process of their own
  (:mod:`telemap.robot.franka_gripper`).

Torque control starts at the first :meth:`FrankaBackend.write` (libfranka wants a command
within a millisecond of every ``readOnce``, and the site may take seconds to start).
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telemap.rate import LoopTiming
from telemap.robot.errors import RobotError
from telemap.robot.franka_gripper import GripperClient
from telemap.robot.types import N_JOINTS, JointState

__all__ = ["FrankaBackend", "FrankaClock"]

FloatArray = NDArray[np.float64]
PERIOD_NS = 1_000_000
"""The robot's control period [ns]: its state packets come at 1 kHz."""


class FrankaClock:
    """The robot's clock as a :class:`telemap.rate.TickSource` (see the module docstring).

    A state packet that came more than 1.5 periods after the previous one counts as an
    overrun (libfranka's ``Duration`` says how long it has been); ``slack_ns`` is the time
    ``wait`` spent blocked until the packet came (negative: the lateness of the packet).
    """

    def __init__(self, backend: FrankaBackend) -> None:
        self._backend = backend
        self.overruns = 0
        self.ticks = 0

    def wait(self) -> LoopTiming:
        """Block until the robot's next state; it becomes what :meth:`FrankaBackend.read` gives."""
        t0 = time.perf_counter_ns()
        period_ns = self._backend._next_state()
        blocked = time.perf_counter_ns() - t0
        slack = blocked
        if period_ns > PERIOD_NS * 3 // 2:
            self.overruns += 1
            slack = PERIOD_NS - period_ns
        self.ticks += 1
        return LoopTiming(period_ns, slack, self.overruns, self.ticks)


class FrankaBackend:
    """A Franka Panda driven by joint torques through libfranka (a :class:`RobotBackend`).

    Args:
        robot: A connected ``pylibfranka.Robot`` (see :func:`connect`).
        model: Its ``pylibfranka.Model`` (``robot.load_model()``).
        gripper: A :class:`GripperClient`, or None for no hand.
        errors: The exception classes that mean "the control stopped" (default: the
            installed pylibfranka's ``ControlException`` and ``CommandException``); any other
            ``RuntimeError`` from libfranka (``RealtimeException``, ``NetworkException``)
            ends the run as a :class:`RobotError` with its message.
        torques: The command type (default: ``pylibfranka.Torques``).

    Attributes:
        last_state: The libfranka ``RobotState`` of the last :meth:`read` (its time, errors).
        fault: Why torque control stopped (a reflex, a ``ControlException``), or None.
        faults: Faults so far; recoveries: recoveries the operator asked for that succeeded.
    """

    dt_s = PERIOD_NS * 1e-9
    robot_adds_gravity = True

    def __init__(
        self,
        robot: Any,
        model: Any,
        gripper: GripperClient | None = None,
        *,
        errors: tuple[type[BaseException], ...] | None = None,
        torques: Any = None,
    ) -> None:
        if errors is None or torques is None:
            franka = _pylibfranka()
            errors = errors or (franka.ControlException, franka.CommandException)
            torques = torques or franka.Torques
        self.robot = robot
        self.model = model
        self.gripper = gripper
        self._errors = errors
        self._torques = torques
        self._control: Any = None
        self._recover = False
        self._closed = False
        self.fault: str | None = None
        self.faults = 0
        self.recoveries = 0
        self.last_state = robot.read_once()
        self._last_time_ns = _time_ns(self.last_state)
        self.clock = FrankaClock(self)

    # -- RobotBackend --------------------------------------------------------------------
    def read(self) -> JointState:
        """The state the clock's last ``wait`` received (the robot's time in ``time_s``)."""
        s = self.last_state
        width = self.gripper.width_m if self.gripper is not None else 0.0
        return JointState.from_backend(
            np.asarray(s.q, dtype=float),
            np.asarray(s.dq, dtype=float),
            self._last_time_ns * 1e-9,
            width if math.isfinite(width) else 0.0,
        )

    def write(self, tau_nm: FloatArray) -> None:
        """Send τ (gravity excluded: libfranka adds it) [N m] (7,); nothing while faulted."""
        tau = np.asarray(tau_nm, dtype=float)
        if tau.shape != (N_JOINTS,) or not math.isfinite(float(tau @ tau)):
            raise RobotError(f"write: torques must be 7 finite numbers, got {tau!r}")
        if self.fault is not None or self._closed:
            return
        try:
            if self._control is None:
                # start_torque_control wants a command right after its first readOnce
                self._control = self.robot.start_torque_control()
                self._take(*self._control.readOnce())
            self._control.writeOnce(self._torques(tau.tolist()))
        except self._errors as exc:
            self._stop(exc)
        except RuntimeError as exc:
            raise _fatal(exc) from None

    def step(self) -> None:
        """Nothing: the robot moves by itself; the clock's ``wait`` reads its next state."""

    def set_gripper(self, closed: bool) -> None:
        """Grasp (True) or open (False) in the gripper process; returns at once."""
        if self.gripper is not None:
            self.gripper.command(closed)

    def close(self) -> None:
        """Finish the torque control (zero torques, ``motion_finished``), stop the gripper."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._control is not None and self.fault is None:
                last = self._torques([0.0] * N_JOINTS)
                last.motion_finished = True
                self._control.writeOnce(last)
        except self._errors:
            pass
        finally:
            self._control = None
            if self.gripper is not None:
                self.gripper.close()

    # -- faults --------------------------------------------------------------------------
    def request_recovery(self) -> None:
        """The operator's command: run ``automatic_error_recovery`` at the next tick.

        Safe from a signal handler (it only sets a flag).
        """
        self._recover = True

    def _stop(self, exc: BaseException) -> None:
        self._control = None
        self.faults += 1
        errors = getattr(self.last_state, "last_motion_errors", None)
        detail = f" [{errors}]" if errors else ""
        self.fault = (
            f"{type(exc).__name__}: {exc}{detail}; torque control stopped; once the robot "
            f"is clear, `kill -USR1 {os.getpid()}` runs libfranka's automatic_error_recovery"
        )

    def _try_recovery(self) -> None:
        self._recover = False
        try:
            self.robot.automatic_error_recovery()
        except self._errors as exc:
            self.fault = f"recovery failed ({type(exc).__name__}: {exc}); still holding"
            return
        self.fault = None
        self.recoveries += 1

    # -- the clock's side ----------------------------------------------------------------
    def _take(self, state: Any, _duration: Any = None) -> int:
        """Keep ``state``; returns the time since the previous one [ns]."""
        t = _time_ns(state)
        dt = t - self._last_time_ns
        self.last_state, self._last_time_ns = state, t
        return dt

    def _next_state(self) -> int:
        """Block for the next state (active control, or plain reads while not controlling)."""
        if self._recover and self.fault is not None:
            self._try_recovery()
        if self._control is not None:
            try:
                state, duration = self._control.readOnce()
                self._take(state)
                return round(duration.to_sec() * 1e9)
            except self._errors as exc:
                self._stop(exc)
            except RuntimeError as exc:
                raise _fatal(exc) from None
        try:
            return self._take(self.robot.read_once())
        except RuntimeError as exc:
            raise _fatal(exc) from None


def _one_line(exc: BaseException) -> str:
    """libfranka's message on one line, without its own ``libfranka:`` prefix."""
    text = " ".join(str(exc).split())
    return text.removeprefix("libfranka: ") or type(exc).__name__


def _fatal(exc: BaseException) -> RobotError:
    """libfranka's error as one line (a realtime kernel missing, the network lost)."""
    return RobotError(f"libfranka: {type(exc).__name__}: {_one_line(exc)}")


def _time_ns(state: Any) -> int:
    return round(state.time.to_sec() * 1e9)


def _pylibfranka() -> Any:
    try:
        import pylibfranka
    except ImportError as exc:
        raise RobotError(
            f"--robot franka needs pylibfranka: pip install 'telemap[franka]' ({exc})"
        ) from None
    return pylibfranka
