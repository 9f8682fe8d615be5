"""Value types shared by the controller, the backends and the sites.

Frames: every Cartesian quantity lives in the *world frame of its workspace* (the frame of
the scene file: z up, origin on the floor under the table corner). The robot base pose is
given in that frame. Velocities are world-aligned (linear velocity of the TCP point,
angular velocity of the hand, both expressed in the workspace frame).
Units: [m], [rad], [s], [m/s], [rad/s], [N], [N m].
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from telemap.robot.errors import RobotError
from telemap.robot.rotations import matrix_from_quat, quat_from_matrix

__all__ = [
    "EE_SIZE",
    "N_JOINTS",
    "CartesianState",
    "ControlMode",
    "JointState",
    "Pose",
]

FloatArray = NDArray[np.float64]
N_JOINTS = 7


def _vector(name: str, value: object, n: int, owner: str) -> FloatArray:
    """Copy ``value`` into a read-only float vector of length ``n``, or raise RobotError."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise RobotError(f"{owner}.{name}: cannot read {value!r} as {n} numbers") from None
    if arr.shape != (n,):
        raise RobotError(f"{owner}.{name}: expected shape ({n},), got {arr.shape}: {value!r}")
    # One dot product instead of isfinite().all(): NaN/inf (and absurd |x| > 1e150) fail.
    if not math.isfinite(float(arr @ arr)):
        raise RobotError(f"{owner}.{name}: values must be finite, got {arr.tolist()}")
    arr.flags.writeable = False
    return arr


def _rotation(name: str, value: object, owner: str) -> FloatArray:
    try:
        R = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise RobotError(f"{owner}.{name}: cannot read {value!r} as a 3x3 matrix") from None
    if R.shape != (3, 3) or not math.isfinite(float(np.vdot(R, R))):
        raise RobotError(f"{owner}.{name}: expected a finite 3x3 rotation, got {R.tolist()}")
    a, b, c = R.tolist()
    err = max(
        abs(a[0] * a[0] + a[1] * a[1] + a[2] * a[2] - 1.0),
        abs(b[0] * b[0] + b[1] * b[1] + b[2] * b[2] - 1.0),
        abs(c[0] * c[0] + c[1] * c[1] + c[2] * c[2] - 1.0),
        abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]),
        abs(a[0] * c[0] + a[1] * c[1] + a[2] * c[2]),
        abs(b[0] * c[0] + b[1] * c[1] + b[2] * c[2]),
    )
    det = (
        a[0] * (b[1] * c[2] - b[2] * c[1])
        - a[1] * (b[0] * c[2] - b[2] * c[0])
        + a[2] * (b[0] * c[1] - b[1] * c[0])
    )
    if err > 1e-6 or det < 0:
        raise RobotError(
            f"{owner}.{name}: not a rotation matrix (|R Rᵀ - I| = {err:.2e}, det = {det:.3f})"
        )
    R.flags.writeable = False
    return R


def _quat(name: str, value: object, owner: str) -> FloatArray:
    q = np.array(_vector(name, value, 4, owner))
    n = math.sqrt(float(q @ q))
    if not 0.5 < n < 1.5:
        raise RobotError(f"{owner}.{name}: quaternion (w, x, y, z) norm {n:.3f} is not ≈ 1")
    q /= n
    q.flags.writeable = False
    return q


_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False
_ZERO3_LIST = [0.0, 0.0, 0.0]
#: Size of CartesianState's packed buffer: x (3), R row-major (9), quaternion (4), ẋ, ω (6)
#: (the layout the law reads, :func:`telemap.robot.law.impedance_law_into`).
EE_SIZE = 22


def _is_vec3(a: object) -> bool:
    return isinstance(a, np.ndarray) and a.shape == (3,) and a.dtype == np.float64


def _frozen_copy(a: FloatArray) -> FloatArray:
    out = a.copy()
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class Pose:
    """A rigid pose in a workspace frame.

    Attributes:
        position_m: Origin [m], shape (3,).
        quat_wxyz: Orientation as a unit quaternion (w, x, y, z).
    """

    position_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    quat_wxyz: FloatArray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", _vector("position_m", self.position_m, 3, "Pose"))
        object.__setattr__(self, "quat_wxyz", _quat("quat_wxyz", self.quat_wxyz, "Pose"))

    @classmethod
    def from_xyz_yaw(cls, position_m: object, yaw_rad: float = 0.0) -> Pose:
        """Pose at ``position_m`` [m] rotated by ``yaw_rad`` [rad] about the vertical z."""
        h = 0.5 * float(yaw_rad)
        return cls(np.asarray(position_m, dtype=float), np.array([math.cos(h), 0, 0, math.sin(h)]))

    @property
    def rotation(self) -> FloatArray:
        """Rotation matrix of the pose (3x3)."""
        return matrix_from_quat(self.quat_wxyz)

    def transform_point(self, p_local_m: object) -> FloatArray:
        """Map a point from this pose's frame into the parent frame [m]."""
        return self.rotation @ np.asarray(p_local_m, dtype=float) + self.position_m


@dataclass(frozen=True)
class JointState:
    """Measured joint state of the 7-DoF arm.

    Attributes:
        q: Joint positions [rad], shape (7,).
        dq: Joint velocities [rad/s], shape (7,).
        time_s: Time of the measurement on the backend's clock [s].
        gripper_width_m: Opening between the fingers [m] (0 = closed).
    """

    q: FloatArray
    dq: FloatArray
    time_s: float = 0.0
    gripper_width_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "q", _vector("q", self.q, N_JOINTS, "JointState"))
        object.__setattr__(self, "dq", _vector("dq", self.dq, N_JOINTS, "JointState"))
        if not math.isfinite(self.time_s):
            raise RobotError(f"JointState.time_s must be finite, got {self.time_s!r}")

    @classmethod
    def from_backend(
        cls, q: FloatArray, dq: FloatArray, time_s: float, gripper_width_m: float = 0.0
    ) -> JointState:
        """Build from a backend's own float64 (7,) buffers: one copy, one finiteness check.

        Raises:
            RobotError: A value is not finite (e.g. a diverging simulation).
        """
        buf = np.concatenate((q, dq))
        # ndarray.dot and setflags: the same BLAS dot and flag as ``@`` and ``.flags``, at
        # half their dispatch cost (this runs every tick)
        if buf.shape != (2 * N_JOINTS,) or not math.isfinite(buf.dot(buf)):
            raise RobotError(f"JointState.from_backend: q, q̇ must be 7 finite numbers each: {buf}")
        buf.setflags(write=False)
        self = object.__new__(cls)  # frozen: fill the fields in one dict update
        self.__dict__.update(q=buf[:7], dq=buf[7:], time_s=time_s, gripper_width_m=gripper_width_m)
        return self


@dataclass(frozen=True)
class CartesianState:
    """End-effector (``panda_hand_tcp``) state in the workspace frame.

    Attributes:
        position_m: TCP position [m], shape (3,).
        rotation: Hand orientation R (3x3), columns = hand axes in the workspace frame.
        quat_wxyz: The same orientation as a unit quaternion (w, x, y, z), w >= 0.
        linear_velocity: TCP linear velocity ẋ [m/s], shape (3,).
        angular_velocity: Hand angular velocity ω [rad/s], shape (3,).
        time_s: Time of the underlying joint measurement [s].
    """

    position_m: FloatArray
    rotation: FloatArray
    quat_wxyz: FloatArray
    linear_velocity: FloatArray
    angular_velocity: FloatArray
    time_s: float = 0.0

    def __post_init__(self) -> None:
        o = "CartesianState"
        object.__setattr__(self, "position_m", _vector("position_m", self.position_m, 3, o))
        object.__setattr__(self, "rotation", _rotation("rotation", self.rotation, o))
        object.__setattr__(self, "quat_wxyz", _quat("quat_wxyz", self.quat_wxyz, o))
        object.__setattr__(
            self, "linear_velocity", _vector("linear_velocity", self.linear_velocity, 3, o)
        )
        object.__setattr__(
            self, "angular_velocity", _vector("angular_velocity", self.angular_velocity, 3, o)
        )

    @classmethod
    def from_model(
        cls,
        position_m: FloatArray,
        rotation: FloatArray,
        twist: FloatArray,
        time_s: float = 0.0,
        quat_wxyz: FloatArray | None = None,
    ) -> CartesianState:
        """Build from model outputs (one packed copy; the 1 kHz constructor of the controller).

        The rotation is trusted to be proper (Pinocchio's is, by construction); every value
        is checked to be finite, so a diverging simulation fails here, named.

        Args:
            position_m: TCP position [m] (3,).
            rotation: A proper rotation matrix (3x3), e.g. from Pinocchio.
            twist: [ẋ; ω] [m/s, rad/s] (6,).
            time_s: Measurement time [s].
            quat_wxyz: The same orientation as a unit quaternion (w, x, y, z), w >= 0, if
                the caller has it (else derived from ``rotation``).

        Raises:
            RobotError: A value is not finite, or an input has the wrong size.
        """
        q = quat_from_matrix(rotation) if quat_wxyz is None else quat_wxyz
        try:
            values = [*_as_list(position_m), *_as_list(rotation), *_as_list(q), *_as_list(twist)]
        except TypeError as exc:
            raise RobotError(f"CartesianState.from_model: {exc}") from None
        return cls.from_packed(values, time_s)

    @classmethod
    def from_packed(cls, values: list[float], time_s: float = 0.0) -> CartesianState:
        """Build from the 22 numbers of the packed layout (one copy, a finiteness check).

        The layout (:data:`EE_SIZE`): x (3), R row-major (9), the unit quaternion
        (w, x, y, z) with w >= 0 (4), ẋ (3), ω (3); the rotation and the quaternion are
        trusted to be proper and to agree (model outputs).

        Raises:
            RobotError: Not 22 numbers, or a value is not finite (a diverging simulation).
        """
        try:
            finite = len(values) == EE_SIZE and math.isfinite(sum(values))
        except TypeError:
            finite = False
        if not finite:
            raise RobotError(
                "CartesianState: expected x (3), R (3x3), a quaternion (4) and a twist (6), "
                f"all finite, got {values!r}"
            )
        return _state_on(np.array(values, dtype=np.float64), time_s)


def _as_list(value: object) -> list[float]:
    """A flat list of the numbers in an array (any shape), tuple or list."""
    if isinstance(value, np.ndarray):
        return value.ravel().tolist()
    return list(value)  # type: ignore[call-overload]


def _state_on(buf: FloatArray, time_s: float) -> CartesianState:
    """A CartesianState whose fields are read-only views of the packed ``buf`` (22,)."""
    buf.setflags(write=False)
    self = object.__new__(CartesianState)
    # frozen dataclass: fill the instance dict in one call (no per-field __setattr__)
    self.__dict__.update(
        position_m=buf[0:3],
        rotation=buf[3:12].reshape(3, 3),
        quat_wxyz=buf[12:16],
        linear_velocity=buf[16:19],
        angular_velocity=buf[19:22],
        time_s=float(time_s),
    )
    return self


class ControlMode(enum.Enum):
    """What the impedance controller does this tick.

    Each mode has its own gains in :class:`telemap.robot.ImpedanceController` (set once with
    ``set_gains``; by default all share the controller's gains).

    TRACK: follow the given :class:`~telemap.robot.target.CartesianTarget` (paper eq. 1-2).
    BRAKE: follow the given target like TRACK (usually the current pose, at rest), with the
        braking gains: bring a moving arm to rest by damping.
    HOLD: hold the pose captured when HOLD was entered, with damping (watchdog, startup).
    FREE: gravity and Coriolis compensation only; the arm is moved by hand.
    """

    TRACK = "track"
    BRAKE = "brake"
    HOLD = "hold"
    FREE = "free"
