"""The TRUE pinhole model of the simulated stereo endoscope (ground truth, not what estimation may use).

MuJoCo renders a camera with a vertical field of view `fovy` and square pixels. In OpenCV's pixel
convention (pixel centres at integer coordinates, the image spanning [-0.5, W - 0.5]) this is
``fx = fy = (H / 2) / tan(fovy / 2)``, ``cx = (W - 1) / 2``, ``cy = (H - 1) / 2``, no distortion.
Camera frames are optical: z forward, x right, y down (docs/frames.md ``ee``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.frames import inverse, transform
from sim_bridge.config import CameraConfig

Array = NDArray[np.float64]

# MuJoCo's camera frame (x right, y up, looking along -z) from the optical frame (x right, y down, z fwd).
R_OPTICAL_MJCAM = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class PinholeIntrinsics:
    fx: float  # [px]
    fy: float  # [px]
    cx: float  # [px]
    cy: float  # [px]
    width: int  # [px]
    height: int  # [px]

    @classmethod
    def from_fovy(cls, fovy: float, width: int, height: int) -> PinholeIntrinsics:
        f = 0.5 * height / math.tan(0.5 * fovy)
        return cls(f, f, 0.5 * (width - 1), 0.5 * (height - 1), width, height)

    @property
    def K(self) -> Array:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, p_cam: Array) -> Array:
        """Pixel coordinates (N, 2) of points (N, 3) in the optical frame (z > 0 in front)."""
        p = np.atleast_2d(p_cam)
        return np.column_stack([self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy])


@dataclass(frozen=True)
class StereoRig:
    """The TRUE stereo endoscope: two identical parallel cameras, the right one `baseline` along left x."""

    intrinsics: PinholeIntrinsics
    T_world_left: Array  # [m] optical frame of the left camera
    baseline: float  # [m]

    @classmethod
    def from_config(cls, cfg: CameraConfig) -> StereoRig:
        return cls(PinholeIntrinsics.from_fovy(cfg.fovy, cfg.width, cfg.height), cfg.T_world_left, cfg.baseline)

    @property
    def T_left_right(self) -> Array:
        return transform(np.eye(3), np.array([self.baseline, 0.0, 0.0]))

    @property
    def T_world_right(self) -> Array:
        return self.T_world_left @ self.T_left_right

    def project(self, p_world: Array, side: str) -> tuple[Array, Array]:
        """Pixels (N, 2) and depths (N,) [m] of world points (N, 3) in the `side` ("left"/"right") camera."""
        T = self.T_world_left if side == "left" else self.T_world_right
        p = np.atleast_2d(p_world)
        p_cam = (inverse(T) @ np.c_[p, np.ones(len(p))].T).T[:, :3]
        return self.intrinsics.project(p_cam), p_cam[:, 2]

    def in_view(self, p_world: Array, margin_px: float = 0.0) -> bool:
        """True if every point is in front of both cameras and inside both images by `margin_px`."""
        w, h = self.intrinsics.width, self.intrinsics.height
        for side in ("left", "right"):
            uv, z = self.project(p_world, side)
            if (z <= 0.0).any():
                return False
            if (uv[:, 0] < margin_px).any() or (uv[:, 0] > w - 1 - margin_px).any():
                return False
            if (uv[:, 1] < margin_px).any() or (uv[:, 1] > h - 1 - margin_px).any():
                return False
        return True
