"""Rigid-transform helpers on numpy arrays: the only place the project writes SE(3) math.

Convention (../shared/notes/design.md): ``T_a_b`` maps points in frame b to frame a, ``p_a = T_a_b @ p_b``.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray


def transform(R: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 4x4 homogeneous transform with rotation `R` (3x3) and translation `p` (3,) [m]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def inverse(T_a_b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``T_b_a`` from ``T_a_b``, using the rotation's transpose (no general matrix inverse)."""
    R = T_a_b[:3, :3]
    return transform(R.T, -R.T @ T_a_b[:3, 3])


def rot_x(angle: float) -> NDArray[np.float64]:
    """Rotation about x by `angle` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> NDArray[np.float64]:
    """Rotation about y by `angle` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> NDArray[np.float64]:
    """Rotation about z by `angle` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def so3_log(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vector (axis * angle [rad]) of the rotation `R`, accurate near 0 and near pi.

    Pinocchio's `log3` (C++): one well-kept implementation, shared with the other packages that need it,
    instead of a hand-written copy in each.
    """
    return pin.log3(np.ascontiguousarray(R, dtype=np.float64))


def so3_exp(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation of rotation vector `w` (axis * angle [rad]); the inverse of `so3_log` (Pinocchio's
    `exp3`)."""
    return pin.exp3(np.ascontiguousarray(w, dtype=np.float64))


def pose_error(T_target: NDArray[np.float64], T_current: NDArray[np.float64]) -> NDArray[np.float64]:
    """6-vector ``[p_target - p_current; log(R_target R_current^T)]`` [m, rad], in the common base frame.

    This is the error that the geometric Jacobian (linear velocity of the tip point, angular velocity,
    both in the base frame) maps joint increments to, to first order.
    """
    e = np.empty(6)
    e[:3] = T_target[:3, 3] - T_current[:3, 3]
    e[3:] = so3_log(T_target[:3, :3] @ T_current[:3, :3].T)
    return e
