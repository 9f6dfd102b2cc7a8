"""The simulated stereo endoscope behind `CameraInterface`.

Frames are due at ``k / rate`` [s]; at the first control tick that reaches a due time the camera renders
the current state once (never per physics step), then applies the configured faults: a dropped frame is
never rendered (its `index` is skipped), Gaussian pixel noise is added, and the frame becomes visible to
`latest` only `latency` seconds after its capture time `t`.
"""

from __future__ import annotations

from collections import deque

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from planner.errors import ConfigError
from sim_bridge.config import CameraConfig
from sim_bridge.handles import KinematicsSync, MjHandles, SimTime
from sim_bridge.interfaces import StereoFrame
from sim_bridge.needle import MARKER_GEOMS
from sim_bridge.rendering import StereoRenderer
from sim_bridge.scene import LEFT_CAMERA, RIGHT_CAMERA


def add_pixel_noise(image: NDArray[np.uint8], sigma: float, rng: np.random.Generator) -> NDArray[np.uint8]:
    """`image` plus N(0, sigma^2) noise [intensity levels] per channel, rounded and saturated to [0, 255].

    OpenCV's generator fills the noise 3x faster than numpy's at 640x480 (8 vs 20+ ms per image, the
    biggest cost of a noisy trial); it is reseeded from `rng` for each image, so the noise stays a function
    of the camera's fault seed and the episode.
    """
    if sigma <= 0.0:
        return image
    flat = image.reshape(image.shape[0], -1)  # one channel: cv2.randn's scalar sigma sets channel 0 only
    noise = np.empty(flat.shape, np.float32)
    cv2.setRNGSeed(int(rng.integers(2**31)))
    cv2.randn(noise, 0.0, sigma)
    return cv2.add(flat, noise, dtype=cv2.CV_8U).reshape(image.shape)


class SimCamera:
    """The stereo endoscope of `cfg`, rendering the state in `mj` (poses refreshed by `kinematics`) at sim
    time `clock`; `episode_seed` seeds the faults as in `_fault_rng`."""

    def __init__(self, mj: MjHandles, cfg: CameraConfig, kinematics: KinematicsSync, clock: SimTime,
                 episode_seed: int | None, tool_band_geoms: tuple[str, ...] = ()) -> None:
        self._mj = mj
        self._kinematics = kinematics
        self._clock = clock
        self._cfg = cfg
        self._renderer = StereoRenderer(mj.model, cfg.width, cfg.height, (LEFT_CAMERA, RIGHT_CAMERA),
                                        cfg.msaa_samples, cfg.shadows)
        self._period = 1.0 / cfg.rate
        self._next_due = self._first_due(clock.now())
        self._rng = self._fault_rng(episode_seed)
        self._pending: deque[StereoFrame] = deque()
        self._latest: StereoFrame | None = None
        self._index = 0
        self._streaming = True
        model = mj.model
        self._model = model
        self._marker_geoms = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in MARKER_GEOMS]
        self._band_geoms = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in tool_band_geoms]
        if min(self._band_geoms, default=0) < 0:
            raise ConfigError("tool_band_geoms", tool_band_geoms, "the names of the painted tool bands' geoms")
        self._occluded_for = [0] * len(MARKER_GEOMS)  # frames each marker stays hidden
        self._band_hidden_for = [0] * len(self._band_geoms)  # ... and each tool band

    @property
    def streaming(self) -> bool:
        """Whether frames are produced at `rate` (a harness switch: the real endoscope always streams)."""
        return self._streaming

    def set_streaming(self, on: bool) -> None:
        """Pause or resume the stream. Paused, no frame is rendered (steps where nobody looks at the images,
        e.g. the touch registration, cost no render time); resumed, the next frame is the first due after now
        and older pending frames are dropped."""
        if on and not self._streaming:
            self._reset()
        self._streaming = on

    @property
    def rate(self) -> float:
        return self._cfg.rate

    @property
    def image_size(self) -> tuple[int, int]:
        return self._cfg.width, self._cfg.height

    def latest(self) -> StereoFrame | None:
        return self._latest

    def capture_now(self, apply_faults: bool = True) -> StereoFrame:
        """Render the current state right away (calibration mode, tests); noise applies if `apply_faults`."""
        self._kinematics.sync()
        left, right = self._renderer.render_pair(self._mj.data)
        if apply_faults:
            left, right = self._noisy(left), self._noisy(right)
        frame = StereoFrame(left, right, self._clock.now(), self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        self._renderer.close()

    # ------------------------------------------------------------------------- per tick (SimWorld)

    def _after_step(self, t: float) -> None:
        if not self._streaming:
            return
        if t >= self._next_due - 1e-9:
            self._next_due += self._period * max(1.0, np.floor((t - self._next_due) / self._period + 1e-9) + 1.0)
            if self._rng.random() < self._cfg.faults.drop_probability:
                self._index += 1
            else:
                frame = self._capture_occluded()
                if self._cfg.faults.latency > 0.0:
                    self._pending.append(frame)
                else:
                    self._latest = frame
        while self._pending and self._pending[0].t + self._cfg.faults.latency <= t + 1e-9:
            self._latest = self._pending.popleft()

    def _first_due(self, t: float) -> float:
        """The first frame time k / rate strictly after `t` [s]."""
        return self._period * (np.floor(t / self._period + 1e-9) + 1.0)

    def _noisy(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        return add_pixel_noise(image, self._cfg.faults.pixel_noise_sigma, self._rng)

    @property
    def occluded_markers(self) -> tuple[int, ...]:
        """Indices (into `sim_bridge.needle.MARKER_GEOMS`) of the markers hidden in the last streamed frame."""
        return tuple(k for k, n in enumerate(self._occluded_for) if n > 0)

    @property
    def occluded_tool_bands(self) -> tuple[int, ...]:
        """Indices (into the kinematic config's `tool_features`) of the bands hidden in the last streamed frame."""
        return tuple(k for k, n in enumerate(self._band_hidden_for) if n > 0)

    def _capture_occluded(self) -> StereoFrame:
        """A streamed frame with the occlusion faults: each marker (each painted tool band) may start being
        hidden (both cameras) for `marker_occlusion_frames` frames; a hidden geom is made transparent for this
        render. The bands draw from the fault stream only when their probability is > 0, so every run
        without it sees the same marker occlusions as before."""
        f = self._cfg.faults
        _occlude(self._occluded_for, f.marker_occlusion_probability, f.marker_occlusion_frames, self._rng)
        _occlude(self._band_hidden_for, f.tool_occlusion_probability, f.marker_occlusion_frames, self._rng)
        hidden = [self._marker_geoms[k] for k in self.occluded_markers] + [
            self._band_geoms[k] for k in self.occluded_tool_bands]
        # A material's colour overrides the geom's: detach it while the geom is transparent.
        matid, rgba = self._model.geom_matid[hidden].copy(), self._model.geom_rgba[hidden].copy()
        self._model.geom_matid[hidden] = -1
        self._model.geom_rgba[hidden, 3] = 0.0
        try:
            return self.capture_now(apply_faults=True)
        finally:
            self._model.geom_matid[hidden] = matid
            self._model.geom_rgba[hidden] = rgba

    def _fault_rng(self, episode_seed: int | None) -> np.random.Generator:
        seed = self._cfg.faults.seed
        return np.random.default_rng(seed if episode_seed is None else [seed, episode_seed])

    def _reset(self, episode_seed: int | None = None) -> None:
        if episode_seed is not None:
            self._rng = self._fault_rng(episode_seed)
        self._pending.clear()
        self._occluded_for = [0] * len(MARKER_GEOMS)
        self._band_hidden_for = [0] * len(self._band_geoms)
        self._latest = None
        self._next_due = self._first_due(self._clock.now())


def _occlude(hidden_for: list[int], probability: float, frames: int, rng: np.random.Generator) -> None:
    """Count down each part's hidden frames; a visible one starts being hidden with `probability` (in place)."""
    for k in range(len(hidden_for)):
        if hidden_for[k] > 0:
            hidden_for[k] -= 1
        if hidden_for[k] == 0 and probability > 0.0 and rng.random() < probability:
            hidden_for[k] = frames
