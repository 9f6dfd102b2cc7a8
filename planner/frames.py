"""Rigid-transform maths on numpy arrays: the project's one SE(3) module, built on Pinocchio.

Every package takes its frame maths from here (estimation and sim_bridge included: this module is pure
maths, with no kinematics and no simulator). The exponential and logarithm maps and the quaternion
conversions are Pinocchio's (`exp3`, `log3`, `Quaternion`), one well-kept C++ implementation.

Convention (docs/frames.md): ``T_a_b`` maps points in frame b to frame a, ``p_a = T_a_b @ p_b``; 4x4
homogeneous matrices [m]; rotations 3x3; MuJoCo quaternions are ordered (w, x, y, z).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

# Below these norms a direction is treated as undefined (frame_from_z_x, look_at return None).
_MIN_AXIS_NORM = 1e-9
_MIN_HINT_NORM = 1e-6


def transform(R: ArrayLike, p: ArrayLike) -> Array:
    """The 4x4 homogeneous transform with rotation `R` (3x3) and translation `p` (3,) [m]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def inverse(T_a_b: Array) -> Array:
    """``T_b_a`` from ``T_a_b``, using the rotation's transpose (no general matrix inverse)."""
    R = T_a_b[:3, :3]
    return transform(R.T, -R.T @ T_a_b[:3, 3])


def apply(T_a_b: Array, p_b: Array) -> Array:
    """Points `p_b` (N, 3) or (3,) [m] in frame b, expressed in frame a."""
    return p_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def skew(w: ArrayLike) -> Array:
    """The 3x3 cross-product matrix ``[w]x`` with ``[w]x @ v == cross(w, v)``."""
    w = np.asarray(w, dtype=np.float64)
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(w: ArrayLike) -> Array:
    """The rotation of rotation vector `w` (axis * angle [rad]): Pinocchio's `exp3` (Rodrigues)."""
    return pin.exp3(np.ascontiguousarray(w, dtype=np.float64))


def so3_log(R: ArrayLike) -> Array:
    """Rotation vector (axis * angle [rad]) of the rotation `R`, accurate near 0 and near pi (`log3`)."""
    return pin.log3(np.ascontiguousarray(R, dtype=np.float64))


def rot_axis_angle(axis: ArrayLike, angle: float) -> Array:
    """Rotation by `angle` [rad] about `axis` (normalised here)."""
    k = np.asarray(axis, dtype=np.float64)
    return so3_exp(k * (angle / float(np.linalg.norm(k))))


def rot_x(angle: float) -> Array:
    """Rotation about x by `angle` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> Array:
    """Rotation about y by `angle` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> Array:
    """Rotation about z by `angle` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_angle(R: ArrayLike) -> float:
    """The angle [rad] of the rotation `R`, in [0, pi]; of ``R_a.T @ R_b`` for the distance of two."""
    return float(np.linalg.norm(so3_log(R)))


def angle_between(u: ArrayLike, v: ArrayLike) -> float:
    """The angle [rad] between two nonzero 3-vectors, accurate for small angles (atan2 form)."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    return math.atan2(float(np.linalg.norm(np.cross(u, v))), float(u @ v))


def orthonormalise(R: ArrayLike) -> Array:
    """The rotation nearest to `R` in the Frobenius norm (polar decomposition by SVD)."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    return U @ D @ Vt


def pose_error(T_target: Array, T_current: Array) -> Array:
    """6-vector ``[p_target - p_current; log(R_target R_current^T)]`` [m, rad], in the common base frame.

    This is the error that the geometric Jacobian (linear velocity of the tip point, angular velocity,
    both in the base frame) maps joint increments to, to first order.
    """
    e = np.empty(6)
    e[:3] = T_target[:3, 3] - T_current[:3, 3]
    e[3:] = so3_log(T_target[:3, :3] @ T_current[:3, :3].T)
    return e


def quat_wxyz(R: ArrayLike) -> Array:
    """The unit quaternion (w, x, y, z), MuJoCo's order, of the rotation `R`."""
    q = pin.Quaternion(np.ascontiguousarray(R, dtype=np.float64))
    return np.array([q.w, q.x, q.y, q.z])


def rot_from_quat(q_wxyz: ArrayLike) -> Array:
    """The rotation of a quaternion in MuJoCo's (w, x, y, z) order (normalised here)."""
    w, x, y, z = np.asarray(q_wxyz, dtype=np.float64)
    q = pin.Quaternion(w, x, y, z)
    q.normalize()
    return q.toRotationMatrix()


def frame_from_z_x(z_axis: ArrayLike, x_hint: ArrayLike) -> Array | None:
    """Rotation whose z column is `z_axis` and whose x column is `x_hint` made orthogonal to it.

    Returns None when `x_hint` is (nearly) parallel to `z_axis` or either is (nearly) zero.
    """
    z = np.asarray(z_axis, dtype=np.float64)
    nz = np.linalg.norm(z)
    if nz < _MIN_AXIS_NORM:
        return None
    z = z / nz
    x = np.asarray(x_hint, dtype=np.float64)
    x = x - (x @ z) * z
    nx = np.linalg.norm(x)
    if nx < _MIN_HINT_NORM:
        return None
    x = x / nx
    return np.column_stack([x, np.cross(z, x), z])


def look_at(position: ArrayLike, target: ArrayLike, up: ArrayLike) -> Array | None:
    """``T_world_optical`` of a camera at `position` looking at `target`: z forward, x right, y down.

    Returns None when the view direction is zero or parallel to `up`.
    """
    p = np.asarray(position, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - p
    n = float(np.linalg.norm(forward))
    if n < _MIN_AXIS_NORM:
        return None
    forward = forward / n
    R = frame_from_z_x(forward, np.cross(forward, np.asarray(up, dtype=np.float64)))  # right = forward x up
    return None if R is None else transform(R, p)
