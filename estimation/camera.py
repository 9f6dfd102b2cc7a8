"""Pinhole camera with lens distortion, and the calibrated stereo rig of the endoscope.

Frames (see `planner.frames`): ``ee`` is the left camera's optical frame, ``er`` the right one's.
The rig stores ``T_er_ee`` (maps left-camera points into the right camera; OpenCV's stereo ``R, T``).

Distortion follows OpenCV (and ROS ``plumb_bob`` / ``rational_polynomial``): coefficients
``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``. Pixel coordinates are [px] with the origin at the centre of
the top-left pixel (OpenCV's convention). "Ideal" pixels are those of the distortion-free pinhole camera
with the same camera matrix ``K``; triangulation and the projection matrices work in ideal pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimation.checks import as_array, as_points, as_transform, frozen_copy
from estimation.errors import InvalidInput
from planner import frames

# Distortion vector lengths OpenCV and ROS both understand: plumb_bob (4 or 5), rational_polynomial (8).
DISTORTION_LENGTHS = (4, 5, 8)

# Stop rule of the iterative undistortion: OpenCV's default is a fixed 5 iterations, which leaves ~0.01 px
# at the corners of a k1 = -0.2 lens; 30 iterations or a 1e-12 step (in normalised units, ~1e-9 px at
# f = 800 px) reaches double precision for any lens a calibration would accept.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-12)


@dataclass(frozen=True, eq=False)
class CameraIntrinsics:
    """One camera: image size [px], camera matrix ``K`` [px] and distortion coefficients (OpenCV order).

    Attributes:
        width, height: image size [px].
        K: 3x3 camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` [px].
        dist: distortion ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``, length 4, 5 or 8 (dimensionless).
        name: a label written to files (``camera_name`` in ROS).
    """

    width: int
    height: int
    K: NDArray[np.float64]
    dist: NDArray[np.float64] = field(default_factory=lambda: np.zeros(5))
    name: str = "camera"

    def __post_init__(self) -> None:
        for attr in ("width", "height"):
            v = getattr(self, attr)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v <= 0:
                raise InvalidInput(f"camera {attr} must be a positive integer [px], got {v!r}")
        K = as_array(self.K, (3, 3), "K")
        if not np.array_equal(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0:
            raise InvalidInput(f"K must be upper triangular with last row [0, 0, 1], got {K.tolist()}")
        if K[0, 0] <= 0.0 or K[1, 1] <= 0.0:
            raise InvalidInput(f"K focal lengths must be > 0 [px], got fx={K[0, 0]}, fy={K[1, 1]}")
        dist = as_array(np.ravel(np.asarray(self.dist, dtype=np.float64)), (None,), "dist")
        if dist.shape[0] not in DISTORTION_LENGTHS:
            raise InvalidInput(f"dist must have length in {DISTORTION_LENGTHS}, got {dist.shape[0]}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "K", frozen_copy(K))
        object.__setattr__(self, "dist", frozen_copy(dist))

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) [px], in OpenCV's ``imageSize`` order."""
        return (self.width, self.height)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def is_distorted(self) -> bool:
        return bool(np.any(self.dist != 0.0))

    def project(self, p_cam: ArrayLike) -> NDArray[np.float64]:
        """Pixels (N, 2) [px] of points `p_cam` (N, 3) [m] in this camera's frame, with distortion.

        Raises `InvalidInput` if a point is not in front of the camera (z <= 0).
        """
        p = as_points(p_cam, 3, "p_cam")
        if np.any(p[:, 2] <= 0.0):
            raise InvalidInput(f"p_cam must lie in front of the camera (z > 0 m); min z = {p[:, 2].min():.6g}")
        return self.distort_normalised(p[:, :2] / p[:, 2:3])

    def distort_normalised(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Pixels (N, 2) [px] of normalised image coordinates `xy` (N, 2) (x/z, y/z), with distortion."""
        K = self.K
        if self.is_distorted:
            d = np.zeros(8)
            d[: self.dist.shape[0]] = self.dist
            k1, k2, p1, p2, k3, k4, k5, k6 = d
            x, y = xy[:, 0], xy[:, 1]
            r2 = x * x + y * y
            radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            xy = np.stack([xd, yd], axis=1)
        uv = np.empty_like(xy)
        uv[:, 0] = K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2]
        uv[:, 1] = K[1, 1] * xy[:, 1] + K[1, 2]
        return uv

    def undistort(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Ideal pixels (N, 2) [px] (distortion removed, same ``K``) of measured pixels `uv` (N, 2) [px]."""
        pts = as_points(uv, 2, "uv", min_count=0)
        if not self.is_distorted or pts.shape[0] == 0:
            return pts.copy()
        out = cv2.undistortPoints(
            pts.reshape(-1, 1, 2), self.K, self.dist, P=self.K, criteria=_UNDISTORT_CRITERIA
        )
        return out.reshape(-1, 2).astype(np.float64)

    def normalised(self, uv_ideal: NDArray[np.float64]) -> NDArray[np.float64]:
        """Normalised coordinates (x/z, y/z) (N, 2) of ideal pixels (N, 2) [px]."""
        K = self.K
        y = (uv_ideal[:, 1] - K[1, 2]) / K[1, 1]
        x = (uv_ideal[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return np.stack([x, y], axis=1)

    def scaled(self, factor: float, name: str | None = None) -> CameraIntrinsics:
        """The same lens at an image size scaled by `factor` (e.g. 2 for 640x480 -> 1280x960)."""
        if not (math.isfinite(factor) and factor > 0.0):
            raise InvalidInput(f"factor must be finite and > 0, got {factor!r}")
        S = np.diag([factor, factor, 1.0])
        # Pixel centres: u' + 0.5 = factor (u + 0.5), so the principal point shifts by (factor - 1) / 2.
        K = S @ self.K
        K[0, 2] += 0.5 * (factor - 1.0)
        K[1, 2] += 0.5 * (factor - 1.0)
        return CameraIntrinsics(
            round(self.width * factor), round(self.height * factor), K, self.dist.copy(), name or self.name
        )


@dataclass(frozen=True, eq=False)
class Rectification:
    """Rectifying rotations and projections of a stereo rig (OpenCV ``stereoRectify`` outputs).

    Attributes:
        R_left, R_right: rotations from ``ee`` / ``er`` into the rectified left / right frames.
        P_left, P_right: 3x4 projections of the rectified cameras [px]; ``P_right[0, 3] = -f * baseline``.
        Q: 4x4 disparity-to-depth matrix.
    """

    R_left: NDArray[np.float64]
    R_right: NDArray[np.float64]
    P_left: NDArray[np.float64]
    P_right: NDArray[np.float64]
    Q: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class StereoRig:
    """The stereo endoscope: left camera (frame ``ee``), right camera (frame ``er``) and ``T_er_ee``."""

    left: CameraIntrinsics
    right: CameraIntrinsics
    T_er_ee: NDArray[np.float64]
    _P_left: NDArray[np.float64] = field(init=False, repr=False)
    _P_right: NDArray[np.float64] = field(init=False, repr=False)
    _F: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        T = as_transform(self.T_er_ee, "T_er_ee")
        if np.linalg.norm(T[:3, 3]) <= 0.0:
            raise InvalidInput("T_er_ee must have a nonzero baseline (translation) [m]")
        if self.left.size != self.right.size:
            raise InvalidInput(f"left and right image sizes differ: {self.left.size} vs {self.right.size}")
        object.__setattr__(self, "T_er_ee", frozen_copy(T))
        R, t = T[:3, :3], T[:3, 3]
        P_left = self.left.K @ np.hstack([np.eye(3), np.zeros((3, 1))])
        P_right = self.right.K @ np.hstack([R, t[:, None]])
        E = frames.skew(t) @ R
        F = np.linalg.inv(self.right.K).T @ E @ np.linalg.inv(self.left.K)
        object.__setattr__(self, "_P_left", frozen_copy(P_left))
        object.__setattr__(self, "_P_right", frozen_copy(P_right))
        object.__setattr__(self, "_F", frozen_copy(F / np.linalg.norm(F)))

    @classmethod
    def parallel(cls, width: int, height: int, focal_px: float, baseline: float) -> StereoRig:
        """Two identical distortion-free cameras, the right one `baseline` [m] along the left one's +x."""
        K = np.array([[focal_px, 0.0, (width - 1) / 2.0], [0.0, focal_px, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
        T = np.eye(4)
        T[0, 3] = -baseline  # p_er = p_ee - (b, 0, 0): the right camera sits at +b on the left's x axis
        return cls(CameraIntrinsics(width, height, K, name="left"), CameraIntrinsics(width, height, K, name="right"), T)

    @property
    def size(self) -> tuple[int, int]:
        return self.left.size

    @property
    def baseline(self) -> float:
        """Distance between the optical centres [m]."""
        return float(np.linalg.norm(self.T_er_ee[:3, 3]))

    @property
    def P_left(self) -> NDArray[np.float64]:
        """3x4 projection ``K_l [I | 0]`` of the left camera, from ``ee`` points to ideal pixels."""
        return self._P_left

    @property
    def P_right(self) -> NDArray[np.float64]:
        """3x4 projection ``K_r [R | t]`` of the right camera, from ``ee`` points to ideal pixels."""
        return self._P_right

    @property
    def fundamental(self) -> NDArray[np.float64]:
        """Fundamental matrix (unit Frobenius norm) with ``uv_r^T F uv_l = 0`` in ideal pixels."""
        return self._F

    def project(self, p_ee: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Distorted pixels (N, 2) [px] in the left and right images of points `p_ee` (N, 3) [m]."""
        p = as_points(p_ee, 3, "p_ee")
        return self.left.project(p), self.right.project(frames.apply(self.T_er_ee, p))

    def project_ideal(self, p_ee: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Ideal (undistorted) pixels (N, 2) [px] of points `p_ee` (N, 3) [m] in front of both cameras."""
        p_er = frames.apply(self.T_er_ee, p_ee)
        return _pinhole(self.left.K, p_ee), _pinhole(self.right.K, p_er)

    def epipolar_distance(self, uv_left: NDArray[np.float64], uv_right: NDArray[np.float64]) -> NDArray[np.float64]:
        """Symmetric epipolar distance (N,) [px] of ideal-pixel pairs: RMS of each point's distance to
        the other's epipolar line. Zero for a noise-free correspondence."""
        F = self.fundamental
        xl = np.hstack([uv_left, np.ones((uv_left.shape[0], 1))])
        xr = np.hstack([uv_right, np.ones((uv_right.shape[0], 1))])
        lr = xl @ F.T  # epipolar lines in the right image
        ll = xr @ F  # epipolar lines in the left image
        e = np.einsum("ij,ij->i", xr, lr)
        d_r = e / np.hypot(lr[:, 0], lr[:, 1])
        d_l = e / np.hypot(ll[:, 0], ll[:, 1])
        return np.sqrt(0.5 * (d_r * d_r + d_l * d_l))

    def rectify(self, alpha: float = 0.0) -> Rectification:
        """Rectification of the rig (``cv2.stereoRectify`` with CALIB_ZERO_DISPARITY; `alpha` in [0, 1]
        chooses between keeping only valid pixels (0) and keeping all source pixels (1))."""
        if not 0.0 <= alpha <= 1.0:
            raise InvalidInput(f"alpha must lie in [0, 1], got {alpha!r}")
        R, t = self.T_er_ee[:3, :3], self.T_er_ee[:3, 3]
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            self.left.K, self.left.dist, self.right.K, self.right.dist, self.size, R, t.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha,
        )
        return Rectification(*(frozen_copy(m) for m in (R1, R2, P1, P2, Q)))

    def rectification_maps(self, rect: Rectification) -> tuple[NDArray[np.float32], ...]:
        """``(map_left_x, map_left_y, map_right_x, map_right_y)`` for ``cv2.remap`` of each image."""
        w, h = self.size
        m1x, m1y = cv2.initUndistortRectifyMap(self.left.K, self.left.dist, rect.R_left, rect.P_left, (w, h),
                                               cv2.CV_32FC1)
        m2x, m2y = cv2.initUndistortRectifyMap(self.right.K, self.right.dist, rect.R_right, rect.P_right, (w, h),
                                               cv2.CV_32FC1)
        return m1x, m1y, m2x, m2y


def _pinhole(K: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Ideal pixels (N, 2) of points p (N, 3) in the camera frame, without checks (hot path)."""
    x = p[:, 0] / p[:, 2]
    y = p[:, 1] / p[:, 2]
    return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=1)


def pinhole_jacobian(K: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    """d(ideal pixel)/d(point) (N, 2, 3) [px/m] of the pinhole projection at points p (N, 3) [m]."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    iz = 1.0 / z
    J = np.zeros((p.shape[0], 2, 3))
    J[:, 0, 0] = K[0, 0] * iz
    J[:, 0, 1] = K[0, 1] * iz
    J[:, 0, 2] = -(K[0, 0] * x + K[0, 1] * y) * iz * iz
    J[:, 1, 1] = K[1, 1] * iz
    J[:, 1, 2] = -K[1, 1] * y * iz * iz
    return J
