"""Workspace registration: ``T_rc_ws`` from touched board corners, and the paper's plane-scan check.

The paper (§III-B) touches 10 board corners with the tool tip, getting each corner in ``ws`` (from the
board) and in ``rc`` (from the PSM's forward kinematics), and solves the absolute-orientation problem
(Horn 1987). We use the closed form of Umeyama (1991), which gives the same rotation as Horn's
quaternion method (both minimise the sum of squared residuals) via one 3x3 SVD, with the reflection case
handled. Its accuracy check (§IV-B, eq. (6)) scans three board planes with the tool tip and reports the
mean distance of the scanned points from their best-fit plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimation.checks import as_points
from estimation.errors import InvalidInput, RegistrationError
from estimation.plane import Plane, fit_plane
from planner import frames

# The points of a registration must span a plane: the second singular value of the centred points
# must exceed this fraction of the first. Below 1e-6 (a 20 mm spread with 20 nm off the line) the
# rotation about the line is set by noise alone.
MIN_SPREAD_RATIO = 1e-6


def absolute_orientation(points_a: ArrayLike, points_b: ArrayLike) -> NDArray[np.float64]:
    """The rigid transform T (4x4) minimising ``sum |points_b - T . points_a|^2`` (closed form).

    Args:
        points_a: (N, 3) points in frame a [m], N >= 3 and not collinear.
        points_b: the same N points in frame b [m].

    Returns:
        ``T_b_a`` with ``points_b ~ T_b_a . points_a`` (for the paper's registration, a = ws, b = rc).
    """
    a = as_points(points_a, 3, "points_a", min_count=3)
    b = as_points(points_b, 3, "points_b", min_count=3)
    if a.shape != b.shape:
        raise InvalidInput(f"points_a and points_b must have the same shape, got {a.shape} and {b.shape}")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    A, B = a - ca, b - cb
    s = np.linalg.svd(A, compute_uv=False)
    if s[1] <= MIN_SPREAD_RATIO * max(s[0], np.finfo(float).tiny):
        raise RegistrationError(
            f"points_a are collinear or coincident (singular values {np.round(s, 12).tolist()}): "
            "the rotation about their line is undetermined; use >= 3 points that span a plane"
        )
    H = B.T @ A  # cross-covariance (3x3); R maximises trace(R^T H)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)) or 1.0)])
    R = U @ D @ Vt
    return frames.transform(R, cb - R @ ca)


@dataclass(frozen=True, eq=False)
class PointRegistration:
    """A registration ``T_b_a`` and how well it fits its own point pairs.

    Attributes:
        T_b_a: the transform (for the workspace registration: ``T_rc_ws``).
        residuals: |points_b - T_b_a . points_a| per pair (N,) [m].
        rms: root-mean-square of the residuals [m].
        max: the largest residual [m].
    """

    T_b_a: NDArray[np.float64]
    residuals: NDArray[np.float64]
    rms: float
    max: float


def register_points(points_a: ArrayLike, points_b: ArrayLike) -> PointRegistration:
    """`absolute_orientation` plus per-pair residuals (e.g. ``points_a`` = corners in ws, ``_b`` in rc)."""
    T = absolute_orientation(points_a, points_b)
    a = np.asarray(points_a, dtype=np.float64)
    b = np.asarray(points_b, dtype=np.float64)
    r = np.linalg.norm(b - frames.apply(T, a), axis=1)
    return PointRegistration(T, r, float(np.sqrt(np.mean(r * r))), float(r.max()))


@dataclass(frozen=True, eq=False)
class PlaneScan:
    """The paper's plane-scan check of one scanned surface (eq. (6)).

    Attributes:
        plane: total-least-squares plane of the scanned points (in their frame).
        distances: unsigned point-to-plane distances (N,) [m].
        d_mean: eq. (6), the mean point-to-plane distance [m].
        d_rms, d_max: RMS and largest distance [m].
    """

    plane: Plane
    distances: NDArray[np.float64]
    d_mean: float
    d_rms: float
    d_max: float


def plane_scan_error(points: ArrayLike) -> PlaneScan:
    """Fit a plane to a scanned point cloud (N >= 3, 3) [m] and report the distances of eq. (6).

    Eq. (6) as printed sums the *signed* distances ``(n, d)^T p_i / |n|``; of a least-squares plane
    those sum to zero by construction, so (as the paper's 0.94 mm can only be) we average their
    absolute values.
    """
    plane = fit_plane(points)
    d = np.abs(plane.signed_distance(points))
    return PlaneScan(plane, d, float(d.mean()), float(np.sqrt(np.mean(d * d))), float(d.max()))
