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

from telemap.robot import native
from telemap.robot.errors import RobotError
from telemap.robot.rotations import matrix_from_quat, quat_from_matrix

__all__ = [
    "N_JOINTS",
    "CartesianState",
    "CartesianTarget",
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
_EXT = native.ext
#: Size of CartesianState's packed buffer: x (3), R row-major (9), quaternion (4), ẋ, ω (6).
EE_SIZE = 22


def _is_vec3(a: object) -> bool:
    return isinstance(a, np.ndarray) and a.shape == (3,) and a.dtype == np.float64


def _array_or_none(value: object) -> FloatArray | None:
    return None if value is None else np.asarray(value, dtype=float)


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
        """Build from a backend's own float64 (7,) buffers (copied, not re-validated: cheap)."""
        buf = np.concatenate((q, dq))
        buf.flags.writeable = False
        self = object.__new__(cls)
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
    ) -> CartesianState:
        """Build from model outputs known to be valid (copies, no re-validation: cheap).

        Args:
            position_m: TCP position [m] (3,).
            rotation: A proper rotation matrix (3x3), e.g. from Pinocchio.
            twist: [ẋ; ω] [m/s, rad/s] (6,).
            time_s: Measurement time [s].
        """
        return _cartesian_from_model(position_m, rotation, twist, time_s)[0]


def _cartesian_from_model(
    position_m: FloatArray, rotation: FloatArray, twist: FloatArray, time_s: float
) -> tuple[CartesianState, float]:
    """:meth:`CartesianState.from_model` and the TCP speed ‖ẋ‖ [m/s]."""
    buf = np.empty(EE_SIZE)
    buf[0:3] = position_m
    buf[3:12] = rotation.reshape(9)
    buf[12:16] = quat_from_matrix(rotation)
    buf[16:22] = twist
    vx, vy, vz = buf[16:19].tolist()
    return _state_on(buf, time_s), math.sqrt(vx * vx + vy * vy + vz * vz)


def _cartesian_from_pose(
    H: FloatArray, J: FloatArray, dq: FloatArray, time_s: float
) -> tuple[CartesianState, float, FloatArray]:
    """The TCP state from the pose H (4x4), J (6x7) and q̇ (one pass in C when built).

    Returns:
        (state, ‖ẋ‖ [m/s], the state's packed read-only buffer: x, R, quaternion, J q̇).
    """
    if _EXT is None:
        state, speed = _cartesian_from_model(H[:3, 3], H[:3, :3], J @ dq, time_s)
        return state, speed, state.position_m.base  # type: ignore[return-value]
    buf = np.empty(EE_SIZE)
    ext_speed: float = _EXT.observe(H, J, dq, buf)
    return _state_on(buf, time_s), ext_speed, buf


def _state_on(buf: FloatArray, time_s: float) -> CartesianState:
    """A CartesianState whose fields are read-only views of the packed ``buf`` (22,)."""
    buf.flags.writeable = False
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


@dataclass(frozen=True)
class CartesianTarget:
    """Desired end-effector motion (x_d, ẋ_d, R_d, ω_d of paper eq. 2), workspace frame.

    Give the orientation either as ``rotation`` (3x3) or as ``quat_wxyz``; the other one is
    derived. With neither, the orientation is free: no rotational stiffness, only damping
    toward ``angular_velocity``.

    Attributes:
        position_m: Desired TCP position x_d [m], shape (3,).
        linear_velocity: Desired TCP velocity ẋ_d [m/s] (default zero).
        rotation: Desired hand orientation R_d (3x3) or None.
        angular_velocity: Desired angular velocity ω_d [rad/s] (default zero).
        quat_wxyz: Desired orientation as a unit quaternion (w, x, y, z) or None.
    """

    position_m: FloatArray
    linear_velocity: FloatArray | None = None
    rotation: FloatArray | None = None
    angular_velocity: FloatArray | None = None
    quat_wxyz: FloatArray | None = None

    def __post_init__(self) -> None:
        o = "CartesianTarget"
        p, lin, ang = self.position_m, self.linear_velocity, self.angular_velocity
        lin = _ZERO3 if lin is None else lin
        ang = _ZERO3 if ang is None else ang
        if _is_vec3(p) and _is_vec3(lin) and _is_vec3(ang):
            # fast path (one copy, one finiteness check) for the 1 kHz loop
            buf = np.concatenate((p, lin, ang))
            if not math.isfinite(float(buf @ buf)):
                raise RobotError(f"{o}: values must be finite, got {buf.tolist()}")
            buf.flags.writeable = False
            fields = {"position_m": buf[0:3], "linear_velocity": buf[3:6]}
            fields["angular_velocity"] = buf[6:9]
        else:
            fields = {
                "position_m": _vector("position_m", p, 3, o),
                "linear_velocity": _vector("linear_velocity", lin, 3, o),
                "angular_velocity": _vector("angular_velocity", ang, 3, o),
            }
        if self.rotation is not None and self.quat_wxyz is not None:
            raise RobotError(f"{o}: give rotation or quat_wxyz, not both")
        if self.quat_wxyz is not None:
            q = _quat("quat_wxyz", self.quat_wxyz, o)
            R = matrix_from_quat(q)
            R.flags.writeable = False
            fields["quat_wxyz"] = q
            fields["rotation"] = R
        elif self.rotation is not None:
            R = _rotation("rotation", self.rotation, o)
            q = quat_from_matrix(R)
            q.flags.writeable = False
            fields["rotation"] = R
            fields["quat_wxyz"] = q
        self.__dict__.update(fields)  # frozen: one dict update instead of setattr per field

    @classmethod
    def build(
        cls,
        position_m: object,
        linear_velocity: object = None,
        quat_wxyz: object = None,
        angular_velocity: object = None,
    ) -> CartesianTarget:
        """The 1 kHz constructor: the same target and checks, without the dataclass cost.

        Vectors may be float64 arrays, tuples or lists (a decoded message's fields); the
        orientation is a quaternion or None (free). With the C extension the validation
        and R_d = R(q) take one call.

        Raises:
            RobotError: A non-finite value, a wrong length, or a quaternion norm not ≈ 1.
        """
        if _EXT is None:
            return cls(
                np.asarray(position_m, dtype=float),
                _array_or_none(linear_velocity),
                None,
                _array_or_none(angular_velocity),
                _array_or_none(quat_wxyz),
            )
        buf = np.empty(22)
        try:
            has_q = _EXT.target(position_m, linear_velocity, quat_wxyz, angular_velocity, buf)
        except (TypeError, ValueError) as exc:
            raise RobotError(f"CartesianTarget.{exc}") from None
        buf.flags.writeable = False
        self = object.__new__(cls)
        self.__dict__.update(
            position_m=buf[0:3],
            linear_velocity=buf[3:6],
            angular_velocity=buf[6:9],
            quat_wxyz=buf[9:13] if has_q else None,
            rotation=buf[13:22].reshape(3, 3) if has_q else None,
        )
        return self


class ControlMode(enum.Enum):
    """What the impedance controller does this tick.

    TRACK: follow the given :class:`CartesianTarget` (paper eq. 1-2).
    HOLD: hold the pose captured when HOLD was entered, with damping (watchdog, startup).
    FREE: gravity and Coriolis compensation only; the arm is moved by hand.
    """

    TRACK = "track"
    HOLD = "hold"
    FREE = "free"
