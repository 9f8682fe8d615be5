"""A real Franka Panda behind :class:`telemap.robot.backend.RobotBackend` (pylibfranka).

``pip install 'telemap[franka]'`` brings Franka's official bindings (``pylibfranka``).
:func:`connect` opens the robot; the sites use the backend exactly like the simulator:

- **Clock.** :attr:`FrankaBackend.clock` paces the loop: its ``wait()`` blocks in
  libfranka's ``readOnce`` until the robot's next 1 kHz state packet (the robot's clock,
  not the wall clock), and keeps that state for the next :meth:`FrankaBackend.read`.
- **Torques.** libfranka adds gravity compensation itself, so the law sends
  τ = Jᵀf + τ_null + c only (:attr:`FrankaBackend.robot_adds_gravity`; the model is
  :func:`telemap.robot.franka_model.without_gravity` or
  :class:`telemap.robot.franka_model.FrankaModel`). telemap's saturation and torque-rate
  limit still apply (in the controller); libfranka's collision thresholds are set from
  :class:`FrankaConfig` with ``set_collision_behavior``.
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

import ipaddress
import math
import os
import re
import socket
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telemap.rate import LoopTiming
from telemap.robot.errors import RobotError
from telemap.robot.franka_gripper import GripperClient, GripperParameters
from telemap.robot.types import N_JOINTS, JointState

__all__ = [
    "CONNECT_TIMEOUT_S",
    "FCI_PORT",
    "FrankaBackend",
    "FrankaClock",
    "FrankaConfig",
    "RobotConnectionError",
    "check_host",
    "connect",
    "probe_fci",
]

FloatArray = NDArray[np.float64]
FCI_PORT = 1337
"""The TCP port of the Franka Control Interface (libfranka's command connection)."""
CONNECT_TIMEOUT_S = 3.0
"""Default bound on reaching the FCI port [s]."""
PERIOD_NS = 1_000_000
"""The robot's control period [ns]: its state packets come at 1 kHz."""


class RobotConnectionError(RobotError):
    """The robot could not be reached (the message names the host and what to check)."""


_HOST_NAME = re.compile(  # RFC 1123 labels; "_" too, as /etc/hosts and resolvers allow
    r"^(?=.{1,253}$)[A-Za-z0-9_](?:[A-Za-z0-9_-]{0,61}[A-Za-z0-9_])?"
    r"(?:\.[A-Za-z0-9_](?:[A-Za-z0-9_-]{0,61}[A-Za-z0-9_])?)*\.?$"
)


def check_host(host: str, option: str = "--robot-host") -> str:
    """Return ``host`` if it can be a robot's address: an IPv4 address (four numbers
    0..255), an IPv6 address or a host name. Only its form: nothing is resolved or
    contacted (:func:`probe_fci` does that, at start), and pylibfranka is not needed.

    Raises:
        RobotError: One line naming ``option``, the value and what is accepted.
    """
    try:
        if not isinstance(host, str):
            raise ValueError(host)
        if re.fullmatch(r"[0-9.]+", host):  # looks like IPv4: must be one
            ipaddress.IPv4Address(host)
        elif ":" in host:
            ipaddress.IPv6Address(host.split("%", 1)[0])
        elif not _HOST_NAME.match(host):
            raise ValueError(host)
    except ValueError:
        raise RobotError(
            f"{option} {host!r}: not an IPv4 address, IPv6 address or host name "
            "(e.g. 172.16.0.2 or panda.local)"
        ) from None
    return host


def _seven(name: str, values: Any) -> tuple[float, ...]:
    v = tuple(float(x) for x in values)
    if len(v) != N_JOINTS or not all(math.isfinite(x) and x > 0 for x in v):
        raise RobotError(f"FrankaConfig.{name} must be 7 positive numbers, got {values!r}")
    return v


@dataclass(frozen=True)
class FrankaConfig:
    """How to open a Franka, validated on construction.

    Attributes:
        host: The robot's address (the FCI; set in Desk).
        realtime_enforce: libfranka's ``RealtimeConfig.kEnforce`` (refuse to control
            without a realtime kernel); False: ``kIgnore``, for bench tests only.
        connect_timeout_s: Bound on reaching the FCI port before libfranka connects [s].
        torque_thresholds_nm: Collision reflex thresholds per joint [N m] (lower = upper;
            the contact thresholds are 80 % of them).
        force_thresholds: Cartesian collision thresholds [N, N, N, N m, N m, N m].
        load_mass_kg: Payload beyond the hand set with ``set_load`` (0: none set here).
        load_com_m: Payload centre of mass in the flange frame [m].
        gripper: Connect the Franka Hand (a process of its own).
        gripper_params: How it grasps and opens.
    """

    host: str
    realtime_enforce: bool = True
    connect_timeout_s: float = CONNECT_TIMEOUT_S
    torque_thresholds_nm: tuple[float, ...] = (40.0, 40.0, 36.0, 36.0, 32.0, 28.0, 24.0)
    force_thresholds: tuple[float, ...] = (40.0, 40.0, 40.0, 30.0, 30.0, 30.0)
    load_mass_kg: float = 0.0
    load_com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gripper: bool = True
    gripper_params: GripperParameters = field(default_factory=GripperParameters)

    def __post_init__(self) -> None:
        check_host(self.host)
        if not (math.isfinite(self.connect_timeout_s) and 0 < self.connect_timeout_s <= 60):
            raise RobotError(f"connect_timeout_s must be in (0, 60] s: {self.connect_timeout_s}")
        object.__setattr__(
            self, "torque_thresholds_nm", _seven("torque_thresholds_nm", self.torque_thresholds_nm)
        )
        f = tuple(float(x) for x in self.force_thresholds)
        if len(f) != 6 or not all(math.isfinite(x) and x > 0 for x in f):
            raise RobotError(f"FrankaConfig.force_thresholds must be 6 positive numbers: {f}")
        object.__setattr__(self, "force_thresholds", f)
        if not (math.isfinite(self.load_mass_kg) and 0.0 <= self.load_mass_kg <= 3.0):
            raise RobotError(f"load_mass_kg must be in [0, 3] kg, got {self.load_mass_kg!r}")


def probe_fci(host: str, timeout_s: float = CONNECT_TIMEOUT_S, port: int = FCI_PORT) -> None:
    """Check that something accepts TCP on ``host:port`` within ``timeout_s``.

    libfranka's own connect waits for the kernel's TCP timeout on an unreachable host, and
    pylibfranka keeps the GIL while it waits (no Python thread can bound it), so the
    reachability is checked here first, bounded.

    Raises:
        RobotConnectionError: Refused, unreachable or no answer in time (one line).
    """
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        if isinstance(exc, TimeoutError):
            why = f"no answer within {timeout_s:g} s"
        else:
            why = (exc.strerror or str(exc)).lower()
        raise RobotConnectionError(
            f"--robot-host {host}: no Franka control interface at {host}:{port} ({why}); "
            "check the cable, the robot's address in Desk and that FCI is activated"
        ) from None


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


def connect(config: FrankaConfig) -> FrankaBackend:
    """Open the robot at ``config.host``: probe, connect, collision behaviour, load, model.

    Raises:
        RobotConnectionError: Nothing answers at the host (bounded by the probe timeout).
        RobotError: pylibfranka is missing, or libfranka refused (its message, one line).
    """
    franka = _pylibfranka()
    probe_fci(config.host, config.connect_timeout_s)
    modes = franka.RealtimeConfig
    rt = modes.kEnforce if config.realtime_enforce else modes.kIgnore
    errors = (franka.ControlException, franka.CommandException)
    robot: Any = None
    try:
        robot = franka.Robot(config.host, rt)
        lower = [0.8 * t for t in config.torque_thresholds_nm]
        flower = [0.8 * f for f in config.force_thresholds]
        robot.set_collision_behavior(
            lower, list(config.torque_thresholds_nm), flower, list(config.force_thresholds)
        )
        if config.load_mass_kg > 0.0:
            robot.set_load(config.load_mass_kg, list(config.load_com_m), [0.0] * 9)
        model = robot.load_model()
    except (franka.FrankaException, RuntimeError) as exc:
        raise RobotConnectionError(
            f"--robot-host {config.host}: libfranka: {_one_line(exc)}"
        ) from None
    gripper = None
    if config.gripper:
        gripper = GripperClient(config.host, config.gripper_params, config.connect_timeout_s)
    return FrankaBackend(robot, model, gripper, errors=errors, torques=franka.Torques)
