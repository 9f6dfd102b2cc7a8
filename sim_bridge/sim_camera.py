"""The simulated stereo endoscope behind `CameraInterface`.

Frames are due at ``k / rate`` [s]; at the first control tick that reaches a due time the camera renders
the current state once (never per physics step), then applies the configured faults: a dropped frame is
never rendered (its `index` is skipped), Gaussian pixel noise is added, and the frame becomes visible to
`latest` only `latency` seconds after its capture time `t`.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sim_bridge.interfaces import StereoFrame
from sim_bridge.rendering import StereoRenderer
from sim_bridge.scene import LEFT_CAMERA, RIGHT_CAMERA

if TYPE_CHECKING:
    from sim_bridge.world import SimWorld


class SimCamera:
    def __init__(self, world: SimWorld) -> None:
        cfg = world.cfg.camera
        self._w = world
        self._cfg = cfg
        self._renderer = StereoRenderer(world.env.sim.model._model, cfg.width, cfg.height, (LEFT_CAMERA, RIGHT_CAMERA),
                                        cfg.msaa_samples)
        self._period = 1.0 / cfg.rate
        self._next_due = self._first_due(world.time)
        self._rng = np.random.default_rng(cfg.faults.seed)
        self._pending: deque[StereoFrame] = deque()
        self._latest: StereoFrame | None = None
        self._index = 0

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
        self._w.sync_kinematics()
        left, right = self._renderer.render_pair(self._w.env.sim.data._data)
        if apply_faults:
            left, right = self._noisy(left), self._noisy(right)
        frame = StereoFrame(left, right, self._w.time, self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        self._renderer.close()

    # ------------------------------------------------------------------------- per tick (SimWorld)

    def _after_step(self, t: float) -> None:
        if t >= self._next_due - 1e-9:
            self._next_due += self._period * max(1.0, np.floor((t - self._next_due) / self._period + 1e-9) + 1.0)
            if self._rng.random() < self._cfg.faults.drop_probability:
                self._index += 1
            else:
                frame = self.capture_now(apply_faults=True)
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
        sigma = self._cfg.faults.pixel_noise_sigma
        if sigma <= 0.0:
            return image
        noisy = image.astype(np.float32) + self._rng.normal(0.0, sigma, size=image.shape).astype(np.float32)
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)

    def _reset(self) -> None:
        self._pending.clear()
        self._latest = None
        self._next_due = self._first_due(self._w.time)
