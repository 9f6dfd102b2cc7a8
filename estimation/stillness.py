"""Is the needle still? A decision with hysteresis, and the pose fitted to all frames while it is.

The paper starts the approach "once no more variations in the needle position are detected" (§III-D).
`StillnessDetector` decides it on what the cameras measure best, the markers' image motion:

- over a sliding window of `dwell` seconds, each marker view's centroid track is fitted by a straight
  line in time (least squares); the largest slope [px/s] over all views, times the needle's depth over
  the focal length, is the needle's apparent speed [m/s] at its depth;
- the needle becomes *still* once a full window's speed is below `speed_enter`, and stops being still
  only when the speed exceeds the higher `speed_exit`, so noise near one threshold cannot make the flag
  chatter.

What this can and cannot see (5 mm baseline at 100-150 mm): lateral motion and turns about the line of
sight show fully in the image (1 mm/s is ~6 px/s). Motion in depth and tilting of a needle facing the
camera barely move the markers in the image (perspective gives ~10 % of the depth speed, disparity is
~25x less precise than position). A second, coarse test on the filter's centre speed (`filter_speed_*`,
noisy in depth) catches fast depth motion; a slow depth drift below ~10 mm/s, or a tilt below ~0.5 rad/s,
is below what the stereo rig can resolve within the window, and can pass as still.

While the needle is still, its best estimate is not the constant-velocity filter's (which must stay
ready for motion and so averages only a few frames) but one fit to all the image points since it came
to rest: `StillPoseBatch`.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.config import StillnessConfig
from estimation.errors import InvalidInput
from estimation.measurement import alternative_starts
from estimation.needle import NeedleModel
from estimation.reprojection import PoseObservations, RefinedPose, fit_pose
from estimation.state import StereoPoints

# A view's slope is used only if the view was seen in at least half the window's frames (a slope from
# two or three samples of a 10-frame window is 3-5x noisier than from ten).
MIN_VIEW_FRACTION = 0.5

# The window counts as full once it spans 90 % of `dwell` (frames arrive at discrete times).
FULL_WINDOW_FRACTION = 0.9


class StillnessDetector:
    """Hysteresis on the markers' apparent speed [m/s] over a `dwell`-long window (module docstring)."""

    def __init__(self, config: StillnessConfig) -> None:
        self.config = config
        self.still = False
        self.speed = math.inf  # last apparent speed [m/s]; inf until the window is full
        self._t: deque[float] = deque()
        self._uv: deque[NDArray[np.float64]] = deque()  # (2, 3, 2) per frame
        self._seen: deque[NDArray[np.bool_]] = deque()  # (2, 3) per frame

    def reset(self) -> None:
        self.still = False
        self.speed = math.inf
        self._t.clear()
        self._uv.clear()
        self._seen.clear()

    @property
    def window_start(self) -> float | None:
        """Time [s] of the oldest frame in the window."""
        return self._t[0] if self._t else None

    def update(self, t: float, points: StereoPoints, metres_per_px: float, filter_speed: float = 0.0) -> bool:
        """Feed one tracked frame (its used centroids) at time `t` [s]; `metres_per_px` [m/px] is the
        needle's depth over the focal length, `filter_speed` [m/s] the filter's centre speed. Returns the
        still flag."""
        if not (math.isfinite(metres_per_px) and metres_per_px > 0.0):
            raise InvalidInput(f"metres_per_px must be finite and > 0, got {metres_per_px!r}")
        cfg = self.config
        self._t.append(t)
        self._uv.append(np.stack([points.uv_left, points.uv_right]))
        self._seen.append(np.stack([points.seen_left, points.seen_right]))
        while self._t and self._t[0] < t - cfg.dwell - 1e-9:
            self._t.popleft()
            self._uv.popleft()
            self._seen.popleft()
        self.speed = self._apparent_speed() * metres_per_px
        if self.still:
            if self.speed > cfg.speed_exit or filter_speed > cfg.filter_speed_exit:
                self.still = False
        elif self.speed < cfg.speed_enter and filter_speed < cfg.filter_speed_enter:
            self.still = True
        return self.still

    def _apparent_speed(self) -> float:
        """Largest fitted centroid speed over the views [px/s], or inf if the window is not full."""
        n = len(self._t)
        if n < 3 or self._t[-1] - self._t[0] < FULL_WINDOW_FRACTION * self.config.dwell:
            return math.inf
        t = np.asarray(self._t)
        uv = np.stack(self._uv)  # (n, 2, 3, 2)
        seen = np.stack(self._seen)  # (n, 2, 3)
        w = seen.astype(np.float64)
        cnt = w.sum(axis=0)  # (2, 3)
        ok = cnt >= max(3.0, MIN_VIEW_FRACTION * n)
        if not ok.any():
            return math.inf
        cnt_safe = np.where(ok, cnt, 1.0)
        tm = (w * t[:, None, None]).sum(axis=0) / cnt_safe  # per-view mean time
        dt = (t[:, None, None] - tm[None]) * w  # zero where not seen
        stt = (dt * dt).sum(axis=0)
        um = (w[..., None] * uv).sum(axis=0) / cnt_safe[..., None]
        slope = (dt[..., None] * (uv - um[None])).sum(axis=0) / np.where(ok, stt, 1.0)[..., None]  # (2, 3, 2)
        speed = np.linalg.norm(slope, axis=2)
        return float(speed[ok].max())


class StillPoseBatch:
    """The pose of a still needle from all its image points since it came to rest (one batch fit).

    The marker centroids of every frame of the resting period are fitted together by one 6-DoF pose
    (`reprojection.fit_pose`): the maximum-likelihood pose of a needle that did not move. Each frame's
    pixel noise is independent, so the depth and tilt uncertainty shrink as 1/sqrt(frames). The first
    fit of a resting period starts from the filter's pose and from `measurement.alternative_starts`
    around it, and keeps the best: the batch holds enough evidence to settle the tilt that one frame
    cannot (see `measurement.mirror_pose`).
    """

    def __init__(self, rig: StereoRig, model: NeedleModel, sigma_px: float, max_frames: int,
                 max_iterations: int, alternative_tilt: float) -> None:
        self.rig = rig
        self.model = model
        self.sigma_px = sigma_px
        self.max_iterations = max_iterations
        self.alternative_tilt = alternative_tilt
        self._frames: deque[tuple[float, tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]]] = \
            deque(maxlen=max_frames)
        self._last: NDArray[np.float64] | None = None

    @property
    def count(self) -> int:
        return len(self._frames)

    def reset(self) -> None:
        self._frames.clear()
        self._last = None

    def add(self, t: float, points: StereoPoints) -> None:
        """Add one frame's used centroids (the oldest frame drops out beyond `max_frames`)."""
        if points.n_points > 0:
            self._frames.append((t, PoseObservations.rows(points)))

    def keep_since(self, t0: float) -> None:
        """Drop the frames before `t0` [s] (the start of the still window) and start a new fit."""
        while self._frames and self._frames[0][0] < t0 - 1e-9:
            self._frames.popleft()
        self._last = None

    def estimate(self, T_start: NDArray[np.float64]) -> RefinedPose | None:
        """The batch pose (from the previous batch pose, or from `T_start` and its alternatives), or None."""
        if not self._frames:
            return None
        obs = PoseObservations.stack(self.rig, self.model, [r for _, r in self._frames])
        if obs.n_points < 3:
            return None
        starts = [self._last] if self._last is not None else alternative_starts(T_start, self.alternative_tilt)
        best: RefinedPose | None = None
        for T0 in starts:
            try:
                r = fit_pose(obs, T0, sigma_px=self.sigma_px, max_iterations=self.max_iterations)
            except InvalidInput:
                continue
            if r.well_determined and (best is None or r.chi2 < best.chi2):
                best = r
        if best is not None:
            self._last = best.T_ee_needle
        return best
