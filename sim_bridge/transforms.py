"""Small rigid-transform helpers for the simulator (numpy; MuJoCo quaternions are w, x, y, z).

Convention (../shared/notes/design.md): ``T_a_b`` maps points in frame b to frame a, ``p_a = T_a_b @ p_b``.
`planner.frames` is not imported here on purpose: sim_bridge takes only the kinematic config from planner.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def transform(R: Array, p: Array) -> Array:
    """The 4x4 homogeneous transform with rotation `R` (3x3) and translation `p` (3,) [m]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def inverse(T_a_b: Array) -> Array:
    """``T_b_a`` from ``T_a_b``."""
    R = T_a_b[:3, :3]
    return transform(R.T, -R.T @ T_a_b[:3, 3])


def quat_wxyz(R: Array) -> Array:
    """MuJoCo quaternion (w, x, y, z) of the rotation matrix `R`."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


def rot_from_quat(q_wxyz: Array) -> Array:
    """Rotation matrix of a MuJoCo quaternion (w, x, y, z)."""
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, np.asarray(q_wxyz, dtype=np.float64))
    return m.reshape(3, 3)


def rot_axis_angle(axis: Array, angle: float) -> Array:
    """Rotation by `angle` [rad] about the unit vector `axis` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def frame_from_z_x(z_axis: Array, x_hint: Array) -> Array | None:
    """Rotation whose z column is `z_axis` and whose x column is `x_hint` made orthogonal to it.

    Returns None when `x_hint` is (nearly) parallel to `z_axis` or either is (nearly) zero.
    """
    z = np.asarray(z_axis, dtype=np.float64)
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        return None
    z = z / nz
    x = np.asarray(x_hint, dtype=np.float64)
    x = x - (x @ z) * z
    nx = np.linalg.norm(x)
    if nx < 1e-6:
        return None
    x = x / nx
    return np.column_stack([x, np.cross(z, x), z])


def look_at(position: Array, target: Array, up: Array) -> Array | None:
    """``T_world_optical`` of a camera at `position` looking at `target`: z forward, x right, y down.

    Returns None when the view direction is zero or parallel to `up`.
    """
    p = np.asarray(position, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - p
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        return None
    z = z / nz
    x = np.cross(z, np.asarray(up, dtype=np.float64))  # right = forward x up (y points down)
    nx = np.linalg.norm(x)
    if nx < 1e-6:
        return None
    x = x / nx
    return transform(np.column_stack([x, np.cross(z, x), z]), p)


def rotation_angle(R: Array) -> float:
    """Angle [rad] of the rotation `R` (0..pi)."""
    return math.acos(max(-1.0, min(1.0, 0.5 * (float(np.trace(R)) - 1.0))))
