"""Rigid-transform helpers on numpy arrays, for `estimation` only (it imports nothing from `planner`).

Convention (shared/notes/design.md): ``T_a_b`` maps points in frame b to frame a, ``p_a = T_a_b @ p_b``.
Frames used in this package:

- ``ee``: left camera optical frame (z forward, x right, y down) [m];
- ``er``: right camera optical frame;
- ``ws``: workspace (calibration board) frame; ``rc``: PSM base frame at the remote centre of motion;
- ``needle``: origin at the circle centre, z along the plane normal, x toward the tail marker.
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


def apply(T_a_b: NDArray[np.float64], p_b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Points `p_b` (N, 3) or (3,) [m] in frame b, expressed in frame a."""
    return p_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def skew(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 3x3 cross-product matrix ``[w]x`` with ``[w]x @ v == cross(w, v)``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix of the rotation vector `w` (axis * angle [rad]): Pinocchio's `exp3` (Rodrigues)."""
    return pin.exp3(np.ascontiguousarray(w, dtype=np.float64))


def so3_log(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vector (axis * angle [rad]) of the rotation `R`, accurate near 0 and near pi.

    Pinocchio's `log3` (C++): one well-kept implementation, shared with the other packages that need it,
    instead of a hand-written copy in each.
    """
    return pin.log3(np.ascontiguousarray(R, dtype=np.float64))


def rotation_angle(R_a: NDArray[np.float64], R_b: NDArray[np.float64]) -> float:
    """The angle [rad] of the rotation that takes `R_b` to `R_a` (geodesic distance on SO(3))."""
    c = 0.5 * (float(np.trace(R_a @ R_b.T)) - 1.0)
    return math.acos(max(-1.0, min(1.0, c)))


def angle_between(u: NDArray[np.float64], v: NDArray[np.float64]) -> float:
    """The angle [rad] between two nonzero 3-vectors, accurate for small angles (atan2 form)."""
    return math.atan2(float(np.linalg.norm(np.cross(u, v))), float(u @ v))


def orthonormalise(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation nearest to `R` in the Frobenius norm (polar decomposition by SVD)."""
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    return U @ D @ Vt
