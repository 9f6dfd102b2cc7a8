"""Camera calibration from chessboard views (Zhang 1999, through OpenCV), as in the paper's §III-B.

- `calibrate_camera` / `calibrate_stereo`: intrinsics, distortion and the left-right extrinsics from
  several views of a board (the paper: 3 mm squares for the stereo calibration).
- `calibrate_extrinsics`: the pose of the left camera in the workspace frame, ``T_ws_ee`` (the paper's
  ^{ws}T_{ee}), from one view of the workspace board (the paper: 6x8 cm, 10 mm squares).
- `absolute_orientation`: re-exported from `estimation.registration` (the issue's public API).

Every result carries its RMS reprojection error [px]. The board frame is the workspace frame ``ws``:
origin at the first inner corner, x along a row of inner corners, y along a column, z = x cross y
(into the board, away from a camera that sees its front).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimation.camera import CameraIntrinsics, StereoRig
from estimation.checks import as_image, as_points
from estimation.errors import CalibrationError, InvalidInput
from estimation.registration import absolute_orientation
from planner import frames

__all__ = [
    "ChessboardSpec",
    "ExtrinsicCalibration",
    "MonoCalibration",
    "StereoCalibration",
    "absolute_orientation",
    "calibrate_camera",
    "calibrate_extrinsics",
    "calibrate_stereo",
    "find_corners",
]

# Zhang's method needs >= 3 views of a plane for a full camera matrix (each view gives 2 constraints on
# the 5 intrinsics, and the distortion needs more); below that OpenCV's answer is not a calibration.
MIN_VIEWS = 3

# cornerSubPix: an 11x11 search window (half-size 5 px) fits a 3 mm square seen at ~100 mm with f = 800 px
# (~24 px per square) without reaching the neighbouring corners; stop at 1e-3 px or 50 iterations.
SUBPIX_HALF_WINDOW = 5
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)

# Levenberg-Marquardt stop rule of the calibrations: OpenCV's default (30 iterations, DBL_EPSILON) can
# stop short on 8-coefficient models; 200 iterations / 1e-12 converges for the views used here.
LM_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)


@dataclass(frozen=True)
class ChessboardSpec:
    """A chessboard target: `cols` x `rows` inner corners, `square` side [m]."""

    cols: int
    rows: int
    square: float

    def __post_init__(self) -> None:
        if not (isinstance(self.cols, int) and isinstance(self.rows, int) and self.cols >= 2 and self.rows >= 2):
            raise InvalidInput(f"chessboard needs >= 2 x 2 inner corners, got {self.cols!r} x {self.rows!r}")
        if not (isinstance(self.square, float | int) and 0.0 < self.square < 1.0):
            raise InvalidInput(f"chessboard square must lie in (0, 1) m, got {self.square!r}")

    @property
    def pattern_size(self) -> tuple[int, int]:
        """(cols, rows) inner corners, OpenCV's ``patternSize``."""
        return (self.cols, self.rows)

    def object_points(self) -> NDArray[np.float64]:
        """Inner-corner positions (cols*rows, 3) [m] in the board frame, in OpenCV's row-major order."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        p = np.zeros((self.rows * self.cols, 3))
        p[:, 0] = i.ravel() * self.square
        p[:, 1] = j.ravel() * self.square
        return p


def find_corners(image: NDArray[np.uint8], board: ChessboardSpec) -> NDArray[np.float64] | None:
    """Inner corners (cols*rows, 2) [px] of `board` in a BGR `image`, refined to sub-pixel; None if absent."""
    img = as_image(image, "image")
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    found, corners = cv2.findChessboardCorners(
        gray, board.pattern_size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if not found:
        return None
    corners = cv2.cornerSubPix(gray, corners.astype(np.float32), (SUBPIX_HALF_WINDOW, SUBPIX_HALF_WINDOW),
                               (-1, -1), SUBPIX_CRITERIA)
    return corners.reshape(-1, 2).astype(np.float64)


@dataclass(frozen=True, eq=False)
class MonoCalibration:
    """One camera's calibration.

    Attributes:
        camera: the recovered intrinsics and distortion.
        rms: RMS reprojection error over all corners of all views [px].
        per_view_rms: RMS reprojection error of each view [px].
        T_cam_board: the board's pose in the camera frame, one 4x4 per view.
    """

    camera: CameraIntrinsics
    rms: float
    per_view_rms: NDArray[np.float64]
    T_cam_board: tuple[NDArray[np.float64], ...]


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """The stereo rig's calibration: both cameras, then the extrinsics with the intrinsics held fixed.

    Attributes:
        rig: cameras and ``T_er_ee``.
        rms: RMS reprojection error of the joint stereo fit over both images [px].
        left, right: the per-camera calibrations the stereo fit started from.
    """

    rig: StereoRig
    rms: float
    left: MonoCalibration
    right: MonoCalibration


@dataclass(frozen=True, eq=False)
class ExtrinsicCalibration:
    """The left camera's pose in the workspace, from one view of the workspace board.

    Attributes:
        T_ws_ee: the left camera's pose in ``ws`` (maps ``ee`` points into ``ws``).
        T_ee_ws: its inverse, the board's pose in the camera frame.
        rms: RMS reprojection error of the board corners [px].
        residuals: per-corner reprojection error (N,) [px].
    """

    T_ws_ee: NDArray[np.float64]
    T_ee_ws: NDArray[np.float64]
    rms: float
    residuals: NDArray[np.float64]


def _views(points: Sequence[ArrayLike], board: ChessboardSpec, name: str) -> list[NDArray[np.float32]]:
    n = board.cols * board.rows
    out = []
    for k, v in enumerate(points):
        a = as_points(v, 2, f"{name}[{k}]")
        if a.shape[0] != n:
            raise InvalidInput(f"{name}[{k}] has {a.shape[0]} corners, the board has {n}")
        out.append(a.astype(np.float32).reshape(-1, 1, 2))
    if len(out) < MIN_VIEWS:
        raise CalibrationError(f"{name}: {len(out)} board views given, calibration needs >= {MIN_VIEWS}")
    return out


def _pose(rvec: NDArray[np.float64], tvec: NDArray[np.float64]) -> NDArray[np.float64]:
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    return frames.transform(R, np.asarray(tvec, dtype=np.float64).ravel())


def _per_view_rms(obj: NDArray[np.float32], views: list[NDArray[np.float32]], rvecs: Sequence[NDArray[np.float64]],
                  tvecs: Sequence[NDArray[np.float64]], K: NDArray[np.float64],
                  dist: NDArray[np.float64]) -> NDArray[np.float64]:
    out = []
    for v, r, t in zip(views, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(obj, r, t, K, dist)
        out.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - v.reshape(-1, 2)) ** 2, axis=1)))))
    return np.asarray(out)


def calibrate_camera(image_points: Sequence[ArrayLike], board: ChessboardSpec, image_size: tuple[int, int], *,
                     flags: int = 0, name: str = "camera") -> MonoCalibration:
    """Zhang calibration of one camera from >= 3 views of `board`.

    Args:
        image_points: per view, the board's inner corners (cols*rows, 2) [px] (see `find_corners`).
        board: the chessboard.
        image_size: (width, height) [px].
        flags: OpenCV calibration flags (default: 5-coefficient plumb_bob model, all free).
        name: the camera's label.
    """
    views = _views(image_points, board, "image_points")
    obj = board.object_points().astype(np.float32)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        [obj] * len(views), views, tuple(image_size), None, None, flags=flags, criteria=LM_CRITERIA
    )
    if not np.isfinite(rms) or not np.isfinite(K).all():
        raise CalibrationError(f"calibration of {name!r} diverged (rms = {rms})")
    dist = np.asarray(dist, dtype=np.float64).ravel()
    per_view = _per_view_rms(obj, views, rvecs, tvecs, K, dist)
    cam = CameraIntrinsics(int(image_size[0]), int(image_size[1]), K, dist, name)
    return MonoCalibration(cam, float(rms), per_view, tuple(_pose(r, t) for r, t in zip(rvecs, tvecs, strict=True)))


def calibrate_stereo(left_points: Sequence[ArrayLike], right_points: Sequence[ArrayLike], board: ChessboardSpec,
                     image_size: tuple[int, int], *, flags: int = 0) -> StereoCalibration:
    """Stereo calibration: each camera by `calibrate_camera`, then ``T_er_ee`` by ``cv2.stereoCalibrate``
    with the intrinsics fixed (CALIB_FIX_INTRINSIC), from views where the board is seen in both images."""
    lv = _views(left_points, board, "left_points")
    rv = _views(right_points, board, "right_points")
    if len(lv) != len(rv):
        raise InvalidInput(f"left_points and right_points must pair up, got {len(lv)} and {len(rv)} views")
    left = calibrate_camera(left_points, board, image_size, flags=flags, name="left")
    right = calibrate_camera(right_points, board, image_size, flags=flags, name="right")
    obj = board.object_points().astype(np.float32)
    out = cv2.stereoCalibrate(
        [obj] * len(lv), lv, rv, left.camera.K.copy(), left.camera.dist.copy(), right.camera.K.copy(),
        right.camera.dist.copy(), tuple(image_size), flags=cv2.CALIB_FIX_INTRINSIC, criteria=LM_CRITERIA,
    )
    rms, R, T = out[0], out[5], out[6]
    if not np.isfinite(rms):
        raise CalibrationError(f"stereo calibration diverged (rms = {rms})")
    rig = StereoRig(left.camera, right.camera, frames.transform(frames.orthonormalise(R), np.ravel(T)))
    return StereoCalibration(rig, float(rms), left, right)


def calibrate_extrinsics(image_points: ArrayLike, board: ChessboardSpec,
                         camera: CameraIntrinsics) -> ExtrinsicCalibration:
    """``T_ws_ee`` of a calibrated camera from one view of the workspace board (iterative PnP, LM-refined)."""
    uv = as_points(image_points, 2, "image_points")
    obj = board.object_points()
    if uv.shape[0] != obj.shape[0]:
        raise InvalidInput(f"image_points has {uv.shape[0]} corners, the board has {obj.shape[0]}")
    ok, rvec, tvec = cv2.solvePnP(obj, uv, camera.K, camera.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationError("solvePnP found no board pose")
    rvec, tvec = cv2.solvePnPRefineLM(obj, uv, camera.K, camera.dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.K, camera.dist)
    res = np.linalg.norm(proj.reshape(-1, 2) - uv, axis=1)
    T_ee_ws = _pose(rvec, tvec)
    return ExtrinsicCalibration(frames.inverse(T_ee_ws), T_ee_ws, float(np.sqrt(np.mean(res * res))), res)
