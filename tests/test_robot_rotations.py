"""Rotation helpers: round trips and the SO(3) log at its hard points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from telemap.robot.rotations import log_so3, matrix_from_quat, quat_from_matrix, rotation_about_z


def _exp(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th == 0:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        R = matrix_from_quat(q)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(quat_from_matrix(R), q, atol=1e-10)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-3, 1.0, 3.0, math.pi - 1e-6, math.pi])
def test_log_inverts_exp_including_near_zero_and_pi(angle: float) -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        w = angle * axis
        v = log_so3(_exp(w))
        assert np.isfinite(v).all()
        np.testing.assert_allclose(_exp(v), _exp(w), atol=1e-6)
        assert np.linalg.norm(v) <= math.pi + 1e-9


def test_rotation_about_z_matches_quaternion() -> None:
    a = 0.7
    q = np.array([math.cos(a / 2), 0, 0, math.sin(a / 2)])
    np.testing.assert_allclose(rotation_about_z(a), matrix_from_quat(q), atol=1e-12)
