"""Two-view triangulation: vectorised linear (DLT) and optimal (Hartley & Sturm 1997, the paper's [31]).

All pixel arrays are in *ideal* (undistorted) pixels, matching the 3x4 projection matrices; undistort
measured centroids first (`CameraIntrinsics.undistort`). Points come out in the frame the projection
matrices map from (``ee`` for `StereoRig.P_left` / `StereoRig.P_right`).

The optimal method first moves each correspondence to the nearest pair (in image distance) that
satisfies the epipolar constraint exactly (``cv2.correctMatches``), then intersects the two rays; it is
the maximum-likelihood estimate under isotropic Gaussian pixel noise. DLT minimises an algebraic error
instead, which weights the two images unequally when the depths differ.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimation.checks import as_array, as_float, as_points
from estimation.errors import DegenerateGeometry, InvalidInput

Method = Literal["optimal", "dlt"]

# A homogeneous solution whose last coordinate is below this fraction of its norm is a point at infinity
# (parallel rays, zero disparity): at 5 mm baseline it would lie beyond ~5e9 m, so it is never a marker.
_INFINITY_RATIO = 1e-12


def fundamental_from_projections(P_left: ArrayLike, P_right: ArrayLike) -> NDArray[np.float64]:
    """Fundamental matrix (unit Frobenius norm) with ``x_r^T F x_l = 0``, from two 3x4 projections.

    ``F = [e_r]x P_r P_l^+``, with ``e_r = P_r C_l`` the epipole and ``C_l`` the left camera centre.
    """
    P1 = as_array(P_left, (3, 4), "P_left")
    P2 = as_array(P_right, (3, 4), "P_right")
    _, _, Vt = np.linalg.svd(P1)
    C = Vt[-1]
    e = P2 @ C
    E = np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
    F = E @ P2 @ np.linalg.pinv(P1)
    norm = np.linalg.norm(F)
    if norm == 0.0:
        raise DegenerateGeometry("the two projections share their centre: no epipolar geometry")
    return F / norm


def correct_matches(F: NDArray[np.float64], uv_left: NDArray[np.float64],
                    uv_right: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The pairs nearest to (`uv_left`, `uv_right`) (N, 2) [px] that satisfy ``x_r^T F x_l = 0`` exactly."""
    if uv_left.shape[0] == 0:
        return uv_left.copy(), uv_right.copy()
    a, b = cv2.correctMatches(F, uv_left.reshape(1, -1, 2), uv_right.reshape(1, -1, 2))
    return a.reshape(-1, 2), b.reshape(-1, 2)


def _dlt(P1: NDArray[np.float64], P2: NDArray[np.float64], uv1: NDArray[np.float64],
         uv2: NDArray[np.float64]) -> NDArray[np.float64]:
    """Homogeneous DLT for N correspondences at once: one batched 4x4 SVD."""
    A = np.empty((uv1.shape[0], 4, 4))
    A[:, 0] = uv1[:, 0:1] * P1[2] - P1[0]
    A[:, 1] = uv1[:, 1:2] * P1[2] - P1[1]
    A[:, 2] = uv2[:, 0:1] * P2[2] - P2[0]
    A[:, 3] = uv2[:, 1:2] * P2[2] - P2[1]
    # Unit rows: each equation is then a scaled image residual of comparable size (conditioning).
    A /= np.linalg.norm(A, axis=2, keepdims=True)
    _, _, Vt = np.linalg.svd(A)
    X = Vt[:, -1, :]
    w = X[:, 3]
    bad = np.abs(w) <= _INFINITY_RATIO * np.linalg.norm(X, axis=1)
    if np.any(bad):
        raise DegenerateGeometry(
            f"correspondences {np.flatnonzero(bad).tolist()} triangulate to infinity (parallel rays)"
        )
    return X[:, :3] / w[:, None]


def triangulate(P_left: ArrayLike, P_right: ArrayLike, uv_left: ArrayLike, uv_right: ArrayLike, *,
                method: Method = "optimal", F: ArrayLike | None = None) -> NDArray[np.float64]:
    """3-D points (N, 3) from N correspondences of ideal pixels `uv_left`, `uv_right` (N, 2) [px].

    Args:
        P_left, P_right: 3x4 projection matrices of the two cameras [px].
        uv_left, uv_right: matching ideal pixel coordinates, one row per point [px].
        method: ``"optimal"`` (Hartley-Sturm correction, then DLT; the default) or ``"dlt"``.
        F: the pair's fundamental matrix, if the caller has it (e.g. `StereoRig.fundamental`); by default
            it is computed from the projections.

    Returns:
        The points in the frame that the projection matrices map from [m] (units of P's translation).
    """
    P1 = as_array(P_left, (3, 4), "P_left")
    P2 = as_array(P_right, (3, 4), "P_right")
    u1 = as_points(uv_left, 2, "uv_left", min_count=0)
    u2 = as_points(uv_right, 2, "uv_right", min_count=0)
    if u1.shape != u2.shape:
        raise InvalidInput(f"uv_left and uv_right must have the same shape, got {u1.shape} and {u2.shape}")
    if method not in ("optimal", "dlt"):
        raise InvalidInput(f"method must be 'optimal' or 'dlt', got {method!r}")
    if u1.shape[0] == 0:
        return np.zeros((0, 3))
    if method == "optimal":
        Fm = fundamental_from_projections(P1, P2) if F is None else as_array(F, (3, 3), "F")
        u1, u2 = correct_matches(Fm, u1, u2)
    return _dlt(P1, P2, u1, u2)


def project(P: NDArray[np.float64], X: NDArray[np.float64]) -> NDArray[np.float64]:
    """Pixels (N, 2) of points X (N, 3) under the 3x4 projection P (no checks, no distortion)."""
    x = X @ P[:, :3].T + P[:, 3]
    return x[:, :2] / x[:, 2:3]


def triangulation_covariance(P_left: ArrayLike, P_right: ArrayLike, X: ArrayLike,
                             sigma_px: float) -> NDArray[np.float64]:
    """First-order covariance (N, 3, 3) [m^2] of the optimal triangulation of points X (N, 3) [m].

    With isotropic pixel noise `sigma_px` [px] on all four coordinates, ``Sigma = sigma^2 (J^T J)^-1``
    where J (4x3) stacks the Jacobians of both projections at X. For a parallel rig this reduces to the
    textbook depth standard deviation ``Z^2 sigma_d / (f b)``, with ``sigma_d = sqrt(2) sigma``.
    """
    P1 = as_array(P_left, (3, 4), "P_left")
    P2 = as_array(P_right, (3, 4), "P_right")
    Xp = as_points(X, 3, "X")
    s = as_float(sigma_px, "sigma_px", 0.0, np.inf, lower_open=True)
    J = np.concatenate([_projection_jacobian(P1, Xp), _projection_jacobian(P2, Xp)], axis=1)
    return s * s * np.linalg.inv(np.einsum("nki,nkj->nij", J, J))


def _projection_jacobian(P: NDArray[np.float64], X: NDArray[np.float64]) -> NDArray[np.float64]:
    """d(pixel)/dX (N, 2, 3) of the projection P at points X (N, 3)."""
    x = X @ P[:, :3].T + P[:, 3]
    w = x[:, 2:3]
    uv = x[:, :2] / w
    return (P[None, :2, :3] - uv[:, :, None] * P[None, 2:3, :3]) / w[:, :, None]
