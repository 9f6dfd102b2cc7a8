"""SE(3) helpers against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from planner.frames import inverse, pose_error, rot_x, rot_y, rot_z, so3_exp, so3_log, transform


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.5, 2.0, np.pi - 1e-4, np.pi - 1e-9, np.pi])
@pytest.mark.parametrize("axis", [np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([1.0, -2.0, 0.5])])
def test_so3_log_recovers_axis_angle(angle: float, axis: np.ndarray) -> None:
    u = axis / np.linalg.norm(axis)
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K  # Rodrigues
    w = so3_log(R)
    if angle > np.pi - 1e-6 and w @ u < 0:  # at pi, +u and -u are the same rotation
        w = -w
    np.testing.assert_allclose(w, angle * u, atol=1e-7)


def test_elementary_rotations_and_inverse() -> None:
    np.testing.assert_allclose(rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rot_x(np.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    T = transform(rot_x(0.3) @ rot_z(-1.1), np.array([0.01, -0.02, 0.1]))
    np.testing.assert_allclose(inverse(T) @ T, np.eye(4), atol=1e-15)
    np.testing.assert_allclose(pose_error(T, T), 0.0, atol=1e-15)


def test_so3_exp_is_rodrigues_and_inverts_log() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        w = rng.normal(size=3)
        w *= rng.uniform(0.01, 3.1) / np.linalg.norm(w)  # the log is the inverse for angles in (0, pi)
        theta = float(np.linalg.norm(w))
        k = w / theta
        K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        R = np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * K @ K  # Rodrigues' formula
        assert np.allclose(so3_exp(w), R, atol=1e-12)
        assert np.allclose(so3_log(so3_exp(w)), w, atol=1e-9)
