"""Opening a real Franka: its configuration, the address check, the FCI probe, :func:`connect`.

Everything before the first state packet: :class:`FrankaConfig` validates how to open the
robot (address, realtime mode, collision thresholds, payload, gripper) when it is built;
:func:`check_host` checks an address's form only (the command line calls it, without
pylibfranka); :func:`probe_fci` checks, bounded, that the robot's control interface
answers; :func:`connect` does both, opens the robot with pylibfranka, sets its collision
behaviour and load, and hands it over as the backend that drives it,
:class:`telemap.robot.franka.FrankaBackend`. The gripper's process is started here too
(:mod:`telemap.robot.franka_gripper`).
"""

from __future__ import annotations

import ipaddress
import math
import re
import socket
from dataclasses import dataclass, field
from typing import Any

from telemap.robot.errors import RobotError
from telemap.robot.franka import FrankaBackend, _one_line, _pylibfranka
from telemap.robot.franka_gripper import GripperClient, GripperParameters
from telemap.robot.types import N_JOINTS

__all__ = [
    "CONNECT_TIMEOUT_S",
    "FCI_PORT",
    "FrankaConfig",
    "RobotConnectionError",
    "check_host",
    "connect",
    "probe_fci",
]

FCI_PORT = 1337
"""The TCP port of the Franka Control Interface (libfranka's command connection)."""
CONNECT_TIMEOUT_S = 3.0
"""Default bound on reaching the FCI port [s]."""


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
