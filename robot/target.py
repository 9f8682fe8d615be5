"""The desired end-effector motion a controller tracks: :class:`CartesianTarget`.

Its one validator, :func:`_target_fields`, runs for the dataclass constructor and for
:meth:`CartesianTarget.build`, the constructor the sites call every tick from a received
state. Frames and units as in :mod:`telemap.robot.types`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from telemap.robot.errors import RobotError
from telemap.robot.rotations import quat_from_matrix, rotation_from_quat
from telemap.robot.types import _ZERO3_LIST, FloatArray, _rotation

__all__ = ["CartesianTarget"]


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
        self.__dict__.update(  # frozen: one dict update instead of setattr per field
            _target_fields(
                self.position_m,
                self.linear_velocity,
                self.rotation,
                self.angular_velocity,
                self.quat_wxyz,
            )
        )

    @classmethod
    def build(
        cls,
        position_m: object,
        linear_velocity: object = None,
        quat_wxyz: object = None,
        angular_velocity: object = None,
    ) -> CartesianTarget:
        """The constructor with the orientation as a quaternion, the way the sites call it.

        Vectors may be float64 arrays, tuples or lists (a decoded message's fields); the
        orientation is a quaternion or None (free). The constructor's checks (the same
        function), without the dataclass's per-field setattr: every remote tick builds one.

        Raises:
            RobotError: A non-finite value, a wrong length, or a quaternion norm not ≈ 1.
        """
        self = object.__new__(cls)
        self.__dict__.update(
            _target_fields(position_m, linear_velocity, None, angular_velocity, quat_wxyz)
        )
        return self


_NAMES = ("position_m", "linear_velocity", "angular_velocity", "quat_wxyz")


def _floats(name: str, value: object, n: int) -> Sequence[float]:
    """``value`` (array, tuple or list of ``n`` numbers) as a sequence, or RobotError naming it.

    A tuple or list comes back as it is (the caller only reads it): a decoded message's
    fields are tuples, and copying them is most of what this would cost.
    """
    # Any: what it is is checked here, at run time (and mypy versions narrow type() apart)
    seq: Any = value.tolist() if isinstance(value, np.ndarray) else value
    if type(seq) is not tuple and type(seq) is not list:
        try:
            seq = list(seq)
        except TypeError:
            raise RobotError(
                f"CartesianTarget.{name}: cannot read {value!r} as {n} numbers"
            ) from None
    if len(seq) != n:
        raise RobotError(f"CartesianTarget.{name}: expected {n} numbers, got {value!r}")
    return seq


def _target_fields(
    position_m: object,
    linear_velocity: object,
    rotation: object,
    angular_velocity: object,
    quat_wxyz: object,
) -> dict[str, FloatArray | None]:
    """The validated fields of a :class:`CartesianTarget` (its one validator).

    One buffer holds x_d, ẋ_d, ω_d (and the quaternion and R_d when given as a quaternion);
    the fields are read-only views of it. Scalar maths for the quaternion: the remote site
    builds a target from every received state.
    """
    o = "CartesianTarget"
    if rotation is not None and quat_wxyz is not None:
        raise RobotError(f"{o}: give rotation or quat_wxyz, not both")
    values = [*_floats("position_m", position_m, 3)]
    values += _ZERO3_LIST if linear_velocity is None else _floats(_NAMES[1], linear_velocity, 3)
    values += _ZERO3_LIST if angular_velocity is None else _floats(_NAMES[2], angular_velocity, 3)
    if quat_wxyz is not None:
        values += _floats("quat_wxyz", quat_wxyz, 4)
    try:  # plain floats: a sum is the cheapest finiteness check (NaN and inf propagate)
        finite = math.isfinite(sum(values))
    except TypeError:
        raise RobotError(f"{o}: cannot read {values!r} as numbers") from None
    if not finite:  # (without a quaternion, values[9:13] is empty: its sum is 0)
        spans = ((0, 3), (3, 6), (6, 9), (9, 13))
        bad = next(
            n
            for n, (a, b) in zip(_NAMES, spans, strict=True)
            if not math.isfinite(sum(values[a:b]))
        )
        raise RobotError(f"{o}.{bad}: values must be finite, got {values[:13]}")
    if quat_wxyz is not None:
        w, x, y, z = map(float, values[9:13])
        n = math.sqrt(w * w + x * x + y * y + z * z)
        if not 0.5 < n < 1.5:
            raise RobotError(f"{o}.quat_wxyz: quaternion (w, x, y, z) norm {n:.3f} is not ≈ 1")
        values[9:13] = (w / n, x / n, y / n, z / n)
        values += rotation_from_quat(w, x, y, z)
    buf = np.array(values, dtype=np.float64)
    buf.setflags(write=False)  # (cheaper than ``buf.flags.writeable = False``)
    R: FloatArray | None = None
    q: FloatArray | None = None
    if quat_wxyz is not None:
        q = buf[9:13]
        R = buf[13:22].reshape(3, 3)
    elif rotation is not None:
        R = _rotation("rotation", rotation, o)
        q = quat_from_matrix(R)
        q.setflags(write=False)
    return {
        "position_m": buf[0:3],
        "linear_velocity": buf[3:6],
        "angular_velocity": buf[6:9],
        "rotation": R,
        "quat_wxyz": q,
    }
