"""A trial's video: the left endoscope view with the estimate, the planned grasp and the task state drawn on it.

`TrialVideo` collects frames and writes an animated GIF with Pillow on `close` (no video encoder is
installed: imageio/ffmpeg are not dependencies). To keep the file small it keeps every k-th camera frame
so that at most `MAX_GIF_FPS` frames per second are written (every 2nd frame of the 25 fps endoscope),
and downscales each frame by `scale`. Frames are held in memory, palette-quantised (one byte per pixel),
until `close`; at most `MAX_FRAMES` are kept, the rest are counted in `VideoInfo.frames_over_limit`.

`Overlay` says what to draw, all in LEFT-IMAGE pixels of the full-size frame [px] (OpenCV convention:
origin at the centre of the top-left pixel). `overlay_from_estimate` builds one from a `NeedleEstimate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np
from numpy.typing import NDArray
from PIL import Image

from estimation.camera import CameraIntrinsics
from estimation.needle import NeedleModel
from estimation.state import NeedleEstimate, ViewStatus
from planner.errors import ConfigError, InvalidInput

# The written frame rate is at most this [Hz]: half the paper's 25 fps endoscope stream, smooth enough for
# a servo that settles in ~0.5 s, and a GIF frame delay of 80 ms (GIF delays are whole centiseconds).
MAX_GIF_FPS = 12.5
# Frames kept in memory: 40 s at 12.5 fps, the pick-up trial's default time budget (time_budget_s: 40).
# At 320x240 (640x480 scaled by 0.5) and one byte per pixel that is ~38 MB.
MAX_FRAMES = 500
# Arc samples of the needle polyline: 48 points over a 180 deg needle are < 4 deg apart, a chord
# error below 0.02 mm on a 12 mm radius (sub-pixel at the endoscope's ~120 mm working distance).
ARC_SAMPLES = 48
# Drawn length of the jaw-direction segment [m]: half the 10 mm LND jaw (psm.params.jaw.length), so it
# stays short beside the needle.
JAW_SEGMENT_M = 0.005

# Colours in RGB (the frames are RGB, as the simulator hands them).
RGB_MARKER = (255, 0, 255)  # used marker detections: magenta, unlike the green bands and the red tissue
RGB_MARKER_UNUSED = (255, 255, 0)  # detected but not used (partial, merged, rejected)
RGB_ARC = (0, 255, 255)
RGB_GRASP = (255, 64, 64)
RGB_TEXT = (255, 255, 255)
MARKER_RADIUS_PX = 6  # at full size: a ring around a ~10 px marker band
CENTRE_DOT_PX = 2  # at full size: the filled dot at a detection's centre, 1 px after the 0.5 downscale
LINE_PX = 2  # at full size: 1 px after the default 0.5 downscale
FONT_SCALE = 0.4  # cv2 Hershey simplex on the downscaled frame: ~9 px high text
TEXT_LINE_PX = 14  # line pitch of the text block [px] on the downscaled frame
TEXT_MARGIN_PX = 4  # left and bottom margin of the text inside its dark box [px]
SUBPIXEL_BITS = 4  # cv2's `shift`: coordinates in 1/16 px, as estimation.synthetic draws


@dataclass(frozen=True, eq=False)
class Overlay:
    """What to draw on one left image, in its full-size pixels [px].

    Attributes:
        markers_uv: (M, 2) centres of the marker detections the estimator used.
        unused_markers_uv: (M', 2) centres of detections it saw but did not use (partial, merged, rejected).
        arc_uv: (K, 2) the estimated needle arc as a polyline, tail end to tip end; None if no estimate.
        grasp_uv: (2,) the planned grasp's tool-tip point; None if no grasp is planned.
        jaw_uv: (2,) the end of a short segment from `grasp_uv` along the jaws; None without a grasp.
        text: extra text lines (e.g. the estimate's status), drawn below the state and time.
    """

    markers_uv: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    unused_markers_uv: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    arc_uv: NDArray[np.float64] | None = None
    grasp_uv: NDArray[np.float64] | None = None
    jaw_uv: NDArray[np.float64] | None = None
    text: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name, shape in (("markers_uv", (-1, 2)), ("unused_markers_uv", (-1, 2)), ("arc_uv", (-1, 2)),
                            ("grasp_uv", (2,)), ("jaw_uv", (2,))):
            v = getattr(self, name)
            if v is None:
                continue
            a = np.array(v, dtype=np.float64, copy=True)
            if a.size == 0 and len(shape) == 2:
                a = a.reshape(0, 2)
            ok = a.ndim == len(shape) and all(s in (-1, d) for s, d in zip(shape, a.shape, strict=True))
            if not ok or not np.all(np.isfinite(a)):
                raise InvalidInput(f"Overlay.{name}: expected finite pixels of shape "
                                   f"{'(N, 2)' if len(shape) == 2 else '(2,)'} [px], got {np.shape(v)}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if (self.jaw_uv is not None) and self.grasp_uv is None:
            raise InvalidInput("Overlay.jaw_uv: a jaw segment needs grasp_uv, got grasp_uv = None")
        object.__setattr__(self, "text", tuple(str(s) for s in self.text))


@dataclass(frozen=True)
class VideoInfo:
    """What `TrialVideo.close` wrote."""

    path: Path
    frames: int  # frames in the file
    fps: float  # [Hz] of the file
    size: tuple[int, int]  # (width, height) [px]
    frames_over_limit: int  # kept-rate frames dropped because MAX_FRAMES was reached


def overlay_from_estimate(estimate: NeedleEstimate, model: NeedleModel, camera: CameraIntrinsics,
                          T_ee_grasp: NDArray[np.float64] | None = None, text: tuple[str, ...] = (),
                          arc_samples: int = ARC_SAMPLES, jaw_segment_m: float = JAW_SEGMENT_M) -> Overlay:
    """The overlay of one estimate: its left-image marker detections, the model's arc at ``T_ee_needle``
    projected through the (distorted) left camera, and the planned grasp.

    Args:
        estimate: the pipeline's estimate for this frame (``T_ee_needle`` in the left camera frame ``ee``).
        model: the needle model (radius, arc span, end angles).
        camera: the calibrated rig's left camera (``rig.left``): it projects ``ee`` points to pixels.
        T_ee_grasp: the planned tool-tip pose in ``ee`` (4x4), e.g. ``inv(T_rc_ee) @ plan.T_rc_grasp``;
            its origin is the grasp point, its +z the jaws' direction (planner.grasp.params).
        text: extra lines; the estimate's status is added first.
        arc_samples: points of the arc polyline.
        jaw_segment_m: drawn length of the jaw segment [m].
    """
    if arc_samples < 2:
        raise ConfigError("arc_samples", arc_samples, "an integer >= 2")
    if not (math.isfinite(jaw_segment_m) and jaw_segment_m > 0.0):
        raise ConfigError("jaw_segment_m", jaw_segment_m, "finite and > 0 [m]")
    used, unused = [], []
    for obs in estimate.observations:
        if obs.left is not None:
            (used if obs.left_status is ViewStatus.SEEN else unused).append((obs.left.u, obs.left.v))
    arc_uv = None
    if estimate.T_ee_needle is not None:
        arc_uv = _project_visible(camera, estimate.T_ee_needle, model.arc_points(arc_samples))
    grasp_uv = jaw_uv = None
    if T_ee_grasp is not None:
        T = np.asarray(T_ee_grasp, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InvalidInput(f"T_ee_grasp: expected a finite 4x4 transform, got shape {T.shape}")
        pts = _project_visible(camera, np.eye(4), np.stack([T[:3, 3], T[:3, 3] + jaw_segment_m * T[:3, 2]]))
        if pts is not None and len(pts) == 2:
            grasp_uv, jaw_uv = pts[0], pts[1]
    status = f"estimate: {estimate.status.value}" + (", still" if estimate.still else "")
    return Overlay(np.array(used).reshape(-1, 2), np.array(unused).reshape(-1, 2), arc_uv, grasp_uv, jaw_uv,
                   (status, *text))


def _project_visible(camera: CameraIntrinsics, T_ee_frame: NDArray[np.float64],
                     p_frame: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Pixels (N', 2) of the points (N, 3) [m] given in a frame at T_ee_frame, keeping those in front of
    the camera (z > 0); None if none is."""
    p_ee = p_frame @ T_ee_frame[:3, :3].T + T_ee_frame[:3, 3]
    p_ee = p_ee[p_ee[:, 2] > 0.0]
    return camera.project(p_ee) if len(p_ee) else None


def render_frame(left_rgb: NDArray[np.uint8], t_s: float, state: str, overlay: Overlay,
                 scale: float = 0.5) -> NDArray[np.uint8]:
    """One video frame: `overlay` drawn on a copy of `left_rgb` (H, W, 3) uint8 at full size, downscaled by
    `scale`, then the text (state, time [s], overlay.text) in the top-left corner."""
    img = _check_image(left_rgb).copy()
    one = float(1 << SUBPIXEL_BITS)  # one pixel in cv2's fixed-point coordinates
    sh = SUBPIXEL_BITS

    def fx(uv: NDArray[np.float64]) -> tuple[int, int]:
        return round(uv[0] * one), round(uv[1] * one)

    if overlay.arc_uv is not None and len(overlay.arc_uv) >= 2:
        pts = np.round(overlay.arc_uv * one).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], False, RGB_ARC, LINE_PX, cv2.LINE_AA, shift=sh)
    r_ring, r_dot = round(MARKER_RADIUS_PX * one), round(CENTRE_DOT_PX * one)
    for uv in overlay.unused_markers_uv:
        cv2.circle(img, fx(uv), r_ring, RGB_MARKER_UNUSED, LINE_PX, cv2.LINE_AA, shift=sh)
    for uv in overlay.markers_uv:
        cv2.circle(img, fx(uv), r_ring, RGB_MARKER, LINE_PX, cv2.LINE_AA, shift=sh)
        cv2.circle(img, fx(uv), r_dot, RGB_MARKER, -1, cv2.LINE_AA, shift=sh)
    if overlay.grasp_uv is not None:
        if overlay.jaw_uv is not None:
            cv2.line(img, fx(overlay.grasp_uv), fx(overlay.jaw_uv), RGB_GRASP, LINE_PX, cv2.LINE_AA, shift=sh)
        cv2.drawMarker(img, (round(overlay.grasp_uv[0]), round(overlay.grasp_uv[1])), RGB_GRASP,
                       cv2.MARKER_CROSS, 2 * MARKER_RADIUS_PX, LINE_PX)
    h, w = img.shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    small = cv2.resize(img, size, interpolation=cv2.INTER_AREA) if size != (w, h) else img
    lines = [f"{state}  t = {t_s:.2f} s", *overlay.text]
    box_h = TEXT_LINE_PX * len(lines) + TEXT_MARGIN_PX
    text_w = max(cv2.getTextSize(s, cv2.FONT_HERSHEY_SIMPLEX, FONT_SCALE, 1)[0][0] for s in lines)
    box_w = min(size[0], text_w + 2 * TEXT_MARGIN_PX)
    cv2.rectangle(small, (0, 0), (box_w, box_h), (0, 0, 0), -1)  # a dark box keeps the text legible
    for k, s in enumerate(lines):
        cv2.putText(small, s, (TEXT_MARGIN_PX, TEXT_LINE_PX * (k + 1)), cv2.FONT_HERSHEY_SIMPLEX, FONT_SCALE,
                    RGB_TEXT, 1, cv2.LINE_AA)
    return small


def _check_image(img: object) -> NDArray[np.uint8]:
    if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        desc = f"{img.dtype} {img.shape}" if isinstance(img, np.ndarray) else type(img).__name__
        raise InvalidInput(f"left_rgb: expected an (H, W, 3) uint8 RGB image, got {desc}")
    return img


class TrialVideo:
    """Frames of one trial into an animated GIF at `path`.

    Args:
        path: the ``.gif`` to write.
        fps: the rate [Hz] at which `add` is called (the camera rate); every k-th frame is kept, k =
            ceil(fps / MAX_GIF_FPS), and the file plays at fps / k in real time.
        scale: downscale factor of each frame, in (0, 1].
    """

    def __init__(self, path: Path, fps: float = 25.0, scale: float = 0.5) -> None:
        path = Path(path)
        if path.suffix.lower() != ".gif":
            raise ConfigError("video.path", str(path), "a file name ending in .gif")
        if not (math.isfinite(fps) and fps > 0.0):
            raise ConfigError("video.fps", fps, "finite and > 0 [Hz]")
        if not (math.isfinite(scale) and 0.0 < scale <= 1.0):
            raise ConfigError("video.scale", scale, "in (0, 1]")
        self.path = path
        self.scale = scale
        # The 1e-9 keeps an exact multiple (25 / 12.5 = 2) from rounding up to the next k.
        self.every = max(1, math.ceil(fps / MAX_GIF_FPS - 1e-9))
        self.out_fps = fps / self.every
        self._frames: list[Image.Image] = []
        self._calls = 0
        self._over_limit = 0
        self._size: tuple[int, int] | None = None  # (W, H) of the full-size input
        self._closed = False

    def add(self, left_rgb: NDArray[np.uint8], t_s: float, state: str, overlay: Overlay) -> None:
        """Offer one camera frame; kept if it falls on the kept rate and MAX_FRAMES is not reached."""
        if self._closed:
            raise RuntimeError(f"TrialVideo({self.path}): add() after close()")
        img = _check_image(left_rgb)
        size = (img.shape[1], img.shape[0])
        if self._size is None:
            self._size = size
        elif size != self._size:
            raise InvalidInput(f"left_rgb: every frame must be {self._size[0]}x{self._size[1]} px, got "
                               f"{size[0]}x{size[1]}")
        k = self._calls
        self._calls += 1
        if k % self.every:
            return
        if len(self._frames) >= MAX_FRAMES:
            self._over_limit += 1
            return
        frame = render_frame(img, t_s, state, overlay, self.scale)
        # Palette now (1 byte/px in memory); fast octree is ~1 ms at 320x240 and good enough for a preview.
        self._frames.append(Image.fromarray(frame).quantize(colors=256, method=Image.Quantize.FASTOCTREE))

    def close(self) -> VideoInfo:
        """Write the GIF (nothing if no frame was kept) and free the frames."""
        if self._closed:
            raise RuntimeError(f"TrialVideo({self.path}): close() called twice")
        self._closed = True
        frames, self._frames = self._frames, []
        size = frames[0].size if frames else (0, 0)
        if frames:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # Pillow merges consecutive identical frames (their delays add up), so the file keeps the
            # real-time pace; the time stamp drawn on each frame makes consecutive frames differ.
            frames[0].save(self.path, save_all=True, append_images=frames[1:], loop=0,
                           duration=round(1000.0 / self.out_fps), optimize=False)
        return VideoInfo(self.path, len(frames), self.out_fps, size, self._over_limit)

    def __enter__(self) -> TrialVideo:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if not self._closed:
            self.close()
