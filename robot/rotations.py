"""Rotation helpers (numpy only): quaternions (w, x, y, z), rotation matrices, SO(3) log.

All quaternions are unit quaternions in (w, x, y, z) order, the MuJoCo convention.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "log_so3",
    "log_so3_rows",
    "log_so3_tuple",
    "matrix_from_quat",
    "quat_from_matrix",
    "rotation_about_z",
]

FloatArray = NDArray[np.float64]


def matrix_from_quat(quat_wxyz: FloatArray) -> FloatArray:
    """Rotation matrix of a quaternion (w, x, y, z); the quaternion is normalised first."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_matrix(R: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    m = R.tolist()
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s]
    elif m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = 2.0 * math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2])
        q = [(m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s]
    elif m[1][1] > m[2][2]:
        s = 2.0 * math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2])
        q = [(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1])
        q = [(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0:
        n = -n
    return np.array([q[0] / n, q[1] / n, q[2] / n, q[3] / n])


def log_so3(R: FloatArray) -> FloatArray:
    """Rotation vector ω θ = log(R)ᵛ in [rad], with ‖ω θ‖ in [0, π].

    Robust near θ = 0 (first-order series) and near θ = π (axis from the diagonal), so it
    never returns NaN for a rotation matrix.
    """
    return np.array(log_so3_tuple(R))


def log_so3_tuple(R: FloatArray) -> tuple[float, float, float]:
    """:func:`log_so3` as three Python floats (scalar arithmetic: cheap in a 1 kHz loop)."""
    return log_so3_rows(R.tolist())


def log_so3_rows(rows: list[list[float]]) -> tuple[float, float, float]:
    """:func:`log_so3` of a rotation given as three rows of Python floats."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rows
    cos_t = (r00 + r11 + r22 - 1.0) * 0.5
    cos_t = 1.0 if cos_t > 1.0 else (-1.0 if cos_t < -1.0 else cos_t)
    theta = math.acos(cos_t)
    vx, vy, vz = r21 - r12, r02 - r20, r10 - r01
    if theta < 1e-6:
        return 0.5 * vx, 0.5 * vy, 0.5 * vz
    if math.pi - theta < 1e-4:
        # R ≈ 2 a aᵀ - I: take the axis from the largest diagonal entry, sign from vee.
        d = (r00, r11, r22)
        k = max(range(3), key=lambda i: d[i])
        col = [(r00, r10, r20), (r01, r11, r21), (r02, r12, r22)][k]
        a = [col[0], col[1], col[2]]
        a[k] += 1.0
        n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        ax, ay, az = a[0] / n, a[1] / n, a[2] / n
        if ax * vx + ay * vy + az * vz < 0:
            ax, ay, az = -ax, -ay, -az
        return theta * ax, theta * ay, theta * az
    s = theta / (2.0 * math.sin(theta))
    return s * vx, s * vy, s * vz


def rotation_about_z(angle_rad: float) -> FloatArray:
    """Rotation matrix about the z axis by ``angle_rad`` [rad]."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
