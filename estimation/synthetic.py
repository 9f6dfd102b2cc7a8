"""Synthetic stereo frames with known ground truth, for tests and benchmarks (no simulator needed).

- `render_stereo`: a marked needle (grey wire, three green bands) over a tissue-like texture, with
  optional tool shafts (grey capsules that occlude) and spurious green blobs, plus sensor noise.
- `render_chessboard`: a chessboard seen by a camera with lens distortion, rendered analytically with
  supersampling (for calibration tests).

Images are BGR uint8, as OpenCV captures them. Everything is drawn at sub-pixel precision (``cv2``
anti-aliased drawing with 4 fractional bits), so centroids of the drawn bands match the projections of
the model's marker points to a small fraction of a pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from estimation.calibration import ChessboardSpec
from estimation.camera import CameraIntrinsics, StereoRig
from estimation.needle import NeedleModel
from estimation.state import MarkerDetection
from planner import frames

# cv2 drawing takes integer coordinates with this many fractional bits (1/16 px).
_SHIFT = 4
_SCALE = float(1 << _SHIFT)

# Colours (BGR). Green band: hue 60 (OpenCV units), saturation ~200, value ~190, like the paper's painted
# markers under the endoscope's light; wire: unsaturated steel grey; tool: darker grey.
MARKER_BGR = (40, 190, 40)
WIRE_BGR = (175, 175, 180)
TOOL_BGR = (110, 110, 115)


@dataclass(frozen=True)
class Capsule:
    """A tool shaft: the segment `p0`-`p1` in ``ee`` [m] with `radius` [m], drawn in front of the needle."""

    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    radius: float
    colour: tuple[int, int, int] = TOOL_BGR


@dataclass(frozen=True)
class Blob:
    """A spurious green sphere at `p` in ``ee`` [m] with `radius` [m]; drawn behind the needle, in the
    images selected by `left` / `right` (a reflection may appear in one image only)."""

    p: tuple[float, float, float]
    radius: float
    left: bool = True
    right: bool = True
    colour: tuple[int, int, int] = MARKER_BGR


def tissue_background(width: int, height: int, rng: np.random.Generator) -> NDArray[np.uint8]:
    """A reddish, blotchy, slightly speckled texture (no green), like tissue under endoscope light."""
    coarse = rng.random((height // 16 + 2, width // 16 + 2)).astype(np.float32)
    low = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.random((height, width)).astype(np.float32), (0, 0), 1.5)
    t = np.clip(0.7 * low + 0.3 * fine, 0.0, 1.0)
    img = np.empty((height, width, 3), dtype=np.float32)
    img[:, :, 0] = 55.0 + 35.0 * t  # B
    img[:, :, 1] = 50.0 + 40.0 * t  # G
    img[:, :, 2] = 120.0 + 90.0 * t  # R
    return np.clip(img, 0, 255).astype(np.uint8)


def _pts(uv: NDArray[np.float64]) -> NDArray[np.int32]:
    return np.round(uv * _SCALE).astype(np.int32).reshape(-1, 1, 2)


def _draw_needle(img: NDArray[np.uint8], camera: CameraIntrinsics, T_cam_needle: NDArray[np.float64],
                 model: NeedleModel, n_arc: int, markers: bool = True) -> None:
    p_arc = frames.apply(T_cam_needle, model.arc_points(n_arc))
    uv = camera.project(p_arc)
    thick = max(1, round(camera.fx * model.wire_diameter / float(np.mean(p_arc[:, 2]))))
    cv2.polylines(img, [_pts(uv)], False, WIRE_BGR, thick, cv2.LINE_AA, _SHIFT)
    for m in range(3 if markers else 0):  # markers False: a plain wire (the markerless mode)
        a0, a1 = model.band_angles(m)
        if model.band_diameter > 0.0:
            # A sleeve: a straight tube centred on the arc at the marker (its ends just outside the arc),
            # drawn as its silhouette seen side-on, a rectangle of the band's width.
            half = 0.5 * (a1 - a0)
            p = frames.apply(T_cam_needle, model.points_at(np.array([a0, a1])) / np.cos(half))
        else:
            # Painted on the wire: the projected centre line of the band offset to either side, in the
            # image, by the projected band radius, with square ends.
            p = frames.apply(T_cam_needle, model.points_at(np.linspace(a0, a1, 24)))
        uvc = camera.project(p)
        tan = np.gradient(uvc, axis=0)
        nrm = np.stack([-tan[:, 1], tan[:, 0]], axis=1) / np.linalg.norm(tan, axis=1, keepdims=True)
        off = nrm * (0.5 * camera.fx * model.band_width / p[:, 2:3])
        uvb = np.vstack([uvc + off, (uvc - off)[::-1]])
        cv2.fillPoly(img, [_pts(uvb)], MARKER_BGR, cv2.LINE_AA, _SHIFT)


def _draw_capsule(img: NDArray[np.uint8], camera: CameraIntrinsics, c: Capsule, T_cam_ee: NDArray[np.float64]) -> None:
    p = frames.apply(T_cam_ee, np.array([c.p0, c.p1], dtype=np.float64))
    uv = camera.project(p)
    d = uv[1] - uv[0]
    n = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-9)
    r0, r1 = camera.fx * c.radius / p[0, 2], camera.fx * c.radius / p[1, 2]
    poly = np.array([uv[0] + r0 * n, uv[1] + r1 * n, uv[1] - r1 * n, uv[0] - r0 * n])
    cv2.fillConvexPoly(img, _pts(poly), c.colour, cv2.LINE_AA, _SHIFT)
    for q, r in ((uv[0], r0), (uv[1], r1)):
        cv2.circle(img, tuple(int(v) for v in np.round(q * _SCALE)), round(r * _SCALE), c.colour, -1, cv2.LINE_AA,
                   _SHIFT)


def _draw_blob(img: NDArray[np.uint8], camera: CameraIntrinsics, b: Blob, T_cam_ee: NDArray[np.float64]) -> None:
    p = frames.apply(T_cam_ee, np.array([b.p], dtype=np.float64))
    uv = camera.project(p)[0]
    r = camera.fx * b.radius / p[0, 2]
    cv2.circle(img, tuple(int(v) for v in np.round(uv * _SCALE)), round(r * _SCALE), b.colour, -1, cv2.LINE_AA,
               _SHIFT)


def render_view(camera: CameraIntrinsics, T_cam_ee: NDArray[np.float64], model: NeedleModel,
                T_ee_needle: NDArray[np.float64], background: NDArray[np.uint8], *,
                occluders: tuple[Capsule, ...] = (), blobs: tuple[Blob, ...] = (), right: bool = False,
                noise_sigma: float = 2.0, rng: np.random.Generator | None = None,
                n_arc: int = 120, markers: bool = True) -> NDArray[np.uint8]:
    """One camera's image: background, blobs, needle, tools, then Gaussian noise `noise_sigma` [grey levels]."""
    img = background.copy()
    for b in blobs:
        if (b.right if right else b.left):
            _draw_blob(img, camera, b, T_cam_ee)
    _draw_needle(img, camera, T_cam_ee @ T_ee_needle, model, n_arc, markers)
    for c in occluders:
        _draw_capsule(img, camera, c, T_cam_ee)
    if noise_sigma > 0.0:
        g = rng if rng is not None else np.random.default_rng()
        noisy = img.astype(np.float32) + g.normal(0.0, noise_sigma, img.shape).astype(np.float32)
        img = np.clip(noisy + 0.5, 0, 255).astype(np.uint8)
    return img


def render_stereo(rig: StereoRig, model: NeedleModel, T_ee_needle: NDArray[np.float64],
                  backgrounds: tuple[NDArray[np.uint8], NDArray[np.uint8]], *, occluders: tuple[Capsule, ...] = (),
                  blobs: tuple[Blob, ...] = (), noise_sigma: float = 2.0,
                  rng: np.random.Generator | None = None,
                  markers: bool = True) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Left and right images of the needle at `T_ee_needle` seen by `rig` (BGR uint8); `markers` False
    draws the plain wire (no bands)."""
    g = rng if rng is not None else np.random.default_rng()
    left = render_view(rig.left, np.eye(4), model, T_ee_needle, backgrounds[0], occluders=occluders, blobs=blobs,
                       noise_sigma=noise_sigma, rng=g, markers=markers)
    right = render_view(rig.right, np.asarray(rig.T_er_ee), model, T_ee_needle, backgrounds[1], occluders=occluders,
                        blobs=blobs, right=True, noise_sigma=noise_sigma, rng=g, markers=markers)
    return left, right


def render_chessboard(camera: CameraIntrinsics, board: ChessboardSpec, T_cam_board: NDArray[np.float64], *,
                      supersample: int = 3, noise_sigma: float = 1.0, rng: np.random.Generator | None = None,
                      undistort_map: NDArray[np.float64] | None = None) -> NDArray[np.uint8]:
    """A chessboard (white margin of one square) seen by `camera` at `T_cam_board`, distortion included.

    Each pixel averages ``supersample^2`` samples; each sample's ray is undistorted (pass
    `undistort_map` from `chessboard_undistort_map` to reuse it across views) and intersected with the
    board plane, and the board's colour there is evaluated exactly.
    """
    xy_all = chessboard_undistort_map(camera, supersample) if undistort_map is None else undistort_map
    n = supersample
    H, W = camera.height * n, camera.width * n
    # Only the board's neighbourhood needs evaluating: its margin corners, projected, bound it.
    edge = np.array([[-2, -2, 0], [board.cols, -2, 0], [-2, board.rows, 0], [board.cols, board.rows, 0]],
                    dtype=np.float64) * board.square
    p = frames.apply(T_cam_board, edge)
    val_img = np.full((H, W), 110.0, dtype=np.float32)
    if np.all(p[:, 2] > 0.0):
        uv = camera.project(p)
        x0 = max(0, int(np.floor((uv[:, 0].min() - 3.0) * n)))
        x1 = min(W, int(np.ceil((uv[:, 0].max() + 4.0) * n)))
        y0 = max(0, int(np.floor((uv[:, 1].min() - 3.0) * n)))
        y1 = min(H, int(np.ceil((uv[:, 1].max() + 4.0) * n)))
    else:
        x0, x1, y0, y1 = 0, W, 0, H
    if x1 > x0 and y1 > y0:
        xy = xy_all.reshape(H, W, 2)[y0:y1, x0:x1].reshape(-1, 2)
        val_img[y0:y1, x0:x1] = _board_values(xy, board, T_cam_board).reshape(y1 - y0, x1 - x0)
    img = val_img.reshape(camera.height, n, camera.width, n).mean(axis=(1, 3))
    if noise_sigma > 0.0:
        g = rng if rng is not None else np.random.default_rng()
        img = img + g.normal(0.0, noise_sigma, img.shape)
    gray = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)


def _board_values(xy: NDArray[np.float64], board: ChessboardSpec,
                  T_cam_board: NDArray[np.float64]) -> NDArray[np.float32]:
    """Grey value of the board (or the grey surround) seen along normalised rays `xy` (N, 2)."""
    R, t = T_cam_board[:3, :3], T_cam_board[:3, 3]
    o = -R.T @ t  # camera centre in the board frame
    x, y = xy[:, 0], xy[:, 1]
    # Ray direction in the board frame: R^T (x, y, 1); intersect with the board plane z = 0.
    dz = R[0, 2] * x + R[1, 2] * y + R[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -o[2] / dz
        bx = o[0] + s * (R[0, 0] * x + R[1, 0] * y + R[2, 0])
        by = o[1] + s * (R[0, 1] * x + R[1, 1] * y + R[2, 1])
    sq = board.square
    i = np.floor(np.nan_to_num(bx / sq, nan=-1e6, posinf=1e6, neginf=-1e6)).astype(np.int64)
    j = np.floor(np.nan_to_num(by / sq, nan=-1e6, posinf=1e6, neginf=-1e6)).astype(np.int64)
    front = s > 0
    on_squares = front & (i >= -1) & (i <= board.cols - 1) & (j >= -1) & (j <= board.rows - 1)
    on_margin = front & (i >= -2) & (i <= board.cols) & (j >= -2) & (j <= board.rows)
    black = on_squares & (((i + j) & 1) == 0)
    val = np.full(xy.shape[0], 110.0, dtype=np.float32)
    val[on_margin] = 225.0
    val[black] = 25.0
    return val


def chessboard_undistort_map(camera: CameraIntrinsics, supersample: int = 3) -> NDArray[np.float64]:
    """Normalised ray coordinates (H*n*W*n, 2) of every supersample of `camera`'s image, distortion removed."""
    n = supersample
    # Sample centres: pixel (u, v) covers [u - 0.5, u + 0.5]; sub-sample k sits at u - 0.5 + (k + 0.5) / n.
    off = (np.arange(n) + 0.5) / n - 0.5
    us = (np.arange(camera.width)[:, None] + off[None, :]).ravel()
    vs = (np.arange(camera.height)[:, None] + off[None, :]).ravel()
    uu, vv = np.meshgrid(us, vs)
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
    if camera.is_distorted:
        return cv2.undistortPoints(uv.reshape(-1, 1, 2), camera.K, camera.dist,
                                   criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-10)).reshape(-1, 2)
    return camera.normalised(uv)


def project_detections(rig: StereoRig, model: NeedleModel, T_ee_needle: NDArray[np.float64], *,
                       sigma_px: float = 0.3, rng: np.random.Generator | None = None,
                       hide: tuple[tuple[int, int], ...] = (),
                       extra: tuple[tuple[int, float, float], ...] = ()) -> tuple[list[MarkerDetection],
                                                                                   list[MarkerDetection]]:
    """Marker detections as a perfect detector with Gaussian centroid noise would report them.

    Args:
        sigma_px: centroid noise per coordinate [px].
        hide: views to leave out, as (camera 0 = left / 1 = right, marker 0 tail / 1 middle / 2 tip).
        extra: spurious blobs to add, as (camera, u, v) [px], with the area of a marker.
    Returns:
        (left, right) detection lists; areas are the projected band length times the band's width.
    """
    g = rng if rng is not None else np.random.default_rng()
    pm = frames.apply(T_ee_needle, model.marker_points)
    ends = frames.apply(T_ee_needle, model.points_at(np.array([model.band_angles(i) for i in range(3)]).ravel()))
    out: tuple[list[MarkerDetection], list[MarkerDetection]] = ([], [])
    for ci, (cam, T) in enumerate(((rig.left, np.eye(4)), (rig.right, np.asarray(rig.T_er_ee)))):
        p = frames.apply(T, pm)
        uv = cam.project(p) + g.normal(0.0, sigma_px, (3, 2))
        e = cam.project(frames.apply(T, ends)).reshape(3, 2, 2)
        width = cam.fx * model.band_width / p[:, 2]
        area = np.maximum(np.linalg.norm(e[:, 1] - e[:, 0], axis=1), width) * width
        for i in range(3):
            if (ci, i) in hide:
                continue
            if not (0.0 <= uv[i, 0] <= cam.width - 1 and 0.0 <= uv[i, 1] <= cam.height - 1):
                continue
            out[ci].append(MarkerDetection(float(uv[i, 0]), float(uv[i, 1]), round(area[i]),
                                           (int(uv[i, 0]) - 5, int(uv[i, 1]) - 5, 10, 10)))
        for c, u, v in extra:
            if c == ci:
                out[ci].append(MarkerDetection(float(u), float(v), round(float(area.mean())),
                                               (int(u) - 5, int(v) - 5, 10, 10)))
    return out
