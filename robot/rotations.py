"""Unit quaternions (w, x, y, z) and rotation matrices: the conversions Pinocchio lacks.

Pinocchio does the SO(3) maps: ``pinocchio.log3`` (rotation vector, robust near 0 and π),
``pinocchio.exp3`` and ``pinocchio.Quaternion``; use them. What is here is only what the
project needs beyond them:

- :func:`quat_from_matrix`: Pinocchio's quaternion, in MuJoCo's and the messages' order
  (w, x, y, z) instead of Eigen's (x, y, z, w), with the sign fixed (w >= 0) so that one
  rotation always gives one quaternion.
- :func:`rotation_from_quat`: R(q) as nine Python floats. Every remote tick builds R_d from
  the received quaternion (:meth:`telemap.robot.target.CartesianTarget.build`): written
  into the caller's buffer, Pinocchio's ``Quaternion(w, x, y, z).normalized()
  .toRotationMatrix()`` costs 5.2 µs through its bindings, the scalar formula 3.6 µs
  (``timeit``, best of 7, on this shared 2-core machine).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

__all__ = ["matrix_from_quat", "quat_from_matrix", "rotation_from_quat"]

FloatArray = NDArray[np.float64]


def rotation_from_quat(
    w: float, x: float, y: float, z: float
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Rotation matrix (row-major, 9 floats) of the quaternion (w, x, y, z), normalised first.

    The caller checks the norm (a zero quaternion divides by zero).
    """
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return (
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    )  # fmt: skip


def matrix_from_quat(quat_wxyz: FloatArray) -> FloatArray:
    """Rotation matrix (3x3) of a quaternion (w, x, y, z); the quaternion is normalised first."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    return np.array(rotation_from_quat(w, x, y, z)).reshape(3, 3)


def quat_from_matrix(R: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Pinocchio's)."""
    x, y, z, w = pin.Quaternion(np.asarray(R, dtype=np.float64)).coeffs().tolist()
    if w < 0:
        return np.array([-w, -x, -y, -z])
    return np.array([w, x, y, z])
