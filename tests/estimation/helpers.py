"""Helpers shared by the estimation tests (a uniquely named module: pytest puts this folder on sys.path)."""

from __future__ import annotations

import numpy as np

from planner import frames


def facing_pose(rng: np.random.Generator, tilt_std: float = 0.3, depth: tuple[float, float] = (0.10, 0.15),
                lateral: float = 0.01) -> np.ndarray:
    """A needle roughly facing the camera (the paper's set-up) at 100-150 mm, randomly tilted."""
    R = frames.so3_exp(rng.normal(0.0, tilt_std, 3)) @ frames.so3_exp(np.array([np.pi, 0.0, 0.0]))
    c = np.array([rng.uniform(-lateral, lateral), rng.uniform(-lateral, lateral), rng.uniform(*depth)])
    return frames.transform(R, c)
