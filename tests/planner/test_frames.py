"""SE(3) helpers against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from planner import frames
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


def _random_rotations(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        w = rng.normal(size=3)
        out.append(so3_exp(w * rng.uniform(0.0, np.pi) / np.linalg.norm(w)))
    return out


def test_quaternions_agree_with_mujoco_and_round_trip() -> None:
    """MuJoCo's own conversion is the second implementation; q and -q are the same rotation."""
    import mujoco

    for R in _random_rotations(50, 5):
        q = frames.quat_wxyz(R)
        q_mj = np.empty(4)
        mujoco.mju_mat2Quat(q_mj, R.reshape(9))
        assert min(np.abs(q - q_mj).max(), np.abs(q + q_mj).max()) < 1e-12
        np.testing.assert_allclose(frames.rot_from_quat(q), R, atol=1e-12)
        np.testing.assert_allclose(frames.rot_from_quat(2.5 * q), R, atol=1e-12)  # normalised first


def test_rotation_angle_axis_angle_and_vector_angle() -> None:
    for angle in (0.0, 1e-8, 0.3, 2.0, np.pi - 1e-6):
        axis = np.array([1.0, -2.0, 0.5])
        R = frames.rot_axis_angle(axis, angle)
        np.testing.assert_allclose(R @ axis, axis, atol=1e-14)  # the axis is fixed
        assert frames.rotation_angle(R) == pytest.approx(angle, abs=1e-9)
        x = np.array([1.0, 0.0, 0.0])
        assert frames.angle_between(x, rot_z(angle) @ x) == pytest.approx(angle, abs=1e-12)


def test_apply_skew_and_orthonormalise() -> None:
    rng = np.random.default_rng(7)
    T = transform(so3_exp(rng.normal(size=3)), rng.normal(size=3))
    P = rng.normal(size=(5, 3))
    np.testing.assert_allclose(frames.apply(T, P), (T @ np.c_[P, np.ones(5)].T).T[:, :3], atol=1e-14)
    w, v = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(frames.skew(w) @ v, np.cross(w, v), atol=1e-14)
    R = T[:3, :3]
    R_noisy = R + 1e-3 * rng.normal(size=(3, 3))
    R_fixed = frames.orthonormalise(R_noisy)
    np.testing.assert_allclose(R_fixed @ R_fixed.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R_fixed) == pytest.approx(1.0)
    assert frames.rotation_angle(R_fixed.T @ R) < 3e-3


def test_frame_from_z_x_and_look_at() -> None:
    R = frames.frame_from_z_x(np.array([0.0, 0.0, 2.0]), np.array([1.0, 1.0, 5.0]))
    assert R is not None
    np.testing.assert_allclose(R, rot_z(np.pi / 4), atol=1e-15)  # x: the hint made orthogonal to z
    assert frames.frame_from_z_x(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 3.0])) is None
    assert frames.frame_from_z_x(np.zeros(3), np.array([1.0, 0.0, 0.0])) is None
    eye, target = np.array([0.1, 0.2, 0.3]), np.array([0.1, 0.2, 0.0])
    T = frames.look_at(eye, target, np.array([0.0, 1.0, 0.0]))
    assert T is not None
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-15)  # optical z looks at the target
    np.testing.assert_allclose(T[:3, 1], [0.0, -1.0, 0.0], atol=1e-15)  # y points down, against `up`
    np.testing.assert_allclose(T[:3, 3], eye)
    assert frames.look_at(eye, eye, np.array([0.0, 1.0, 0.0])) is None
    assert frames.look_at(eye, target, np.array([0.0, 0.0, 1.0])) is None  # up along the view
