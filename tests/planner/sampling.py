"""Seeded random in-limit configurations, shared by the planner tests."""

from __future__ import annotations

import numpy as np

from planner.kinematics import PSM

# The working range for IK round trips: insertion >= 50 mm (the RCM rule allows >= 45 mm).
MIN_TEST_INSERTION = 0.05


def random_configs(psm: PSM, n: int, seed: int, min_insertion: float = MIN_TEST_INSERTION) -> np.ndarray:
    """`n` joint vectors drawn uniformly inside the limits, insertion >= `min_insertion` [m]."""
    rng = np.random.default_rng(seed)
    lo = psm.lower.copy()
    lo[psm.insertion_index] = min_insertion
    return rng.uniform(lo, psm.upper, size=(n, psm.n_joints))
