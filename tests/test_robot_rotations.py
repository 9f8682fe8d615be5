"""The quaternion conversions Pinocchio lacks: (w, x, y, z) order, w >= 0, round trips."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from telemap.robot.rotations import matrix_from_quat, quat_from_matrix, rotation_from_quat


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        R = matrix_from_quat(q)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(quat_from_matrix(R), q, atol=1e-10)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1.0, 3.0, math.pi - 1e-6, math.pi])
def test_the_quaternion_is_pinocchios_in_wxyz_order_with_w_non_negative(angle: float) -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        axis = rng.normal(size=3)
        R = pin.exp3(angle * axis / np.linalg.norm(axis))
        w, x, y, z = quat_from_matrix(R)
        assert w >= 0.0
        np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), R, atol=1e-12)


def test_rotation_from_quat_normalises_and_matches_pinocchio() -> None:
    rng = np.random.default_rng(3)
    for _ in range(100):
        w, x, y, z = (rng.normal(size=4) * rng.uniform(0.5, 2.0)).tolist()
        expected = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
        np.testing.assert_allclose(np.reshape(rotation_from_quat(w, x, y, z), (3, 3)), expected,
                                   atol=1e-14)  # fmt: skip
