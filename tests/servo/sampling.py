"""Random safe servo states and targets for the servo tests."""

from __future__ import annotations

import numpy as np

from planner.kinematics import PSM
from servo.safety import SafetyFilter


def random_safe_states(psm: PSM, safety: SafetyFilter, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """`n` (q, qd) pairs inside the joint limits, RCM cone and workspace, |qd| within the servo limit."""
    rng = np.random.default_rng(seed)
    qs, qds = [], []
    while len(qs) < n:
        q = rng.uniform(safety.lower, safety.upper)
        if safety.violation(q) is not None:
            continue
        qs.append(q)
        qds.append(rng.uniform(-1.0, 1.0, psm.n_joints) * safety.v_max * rng.uniform(0.0, 1.0))
    return np.array(qs), np.array(qds)


def random_targets(n: int, seed: int) -> np.ndarray:
    """Tip targets in /rc [m], many outside the workspace box and the cone on purpose."""
    rng = np.random.default_rng(seed)
    return rng.uniform([-0.25, -0.25, -0.35], [0.25, 0.25, 0.02], size=(n, 3))
