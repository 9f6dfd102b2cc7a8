"""The "never a jump of the pose" check of the fault tests (synthetic and rendered)."""

from __future__ import annotations

import numpy as np

from estimation.state import NeedleEstimate
from planner import frames

# A step of the output pose may exceed the true motion by at most this many standard deviations of the
# two estimates' covariances (largest eigenvalue, position and rotation blocks): 5 sigma is ~1e-6 for a
# Gaussian, so a failure is a jump, not noise.
K_SIGMA = 5.0


def worst_jump(estimates: list[NeedleEstimate], truths: list[np.ndarray]) -> float:
    """The largest step of the output pose between consecutive non-LOST estimates, beyond the true motion,
    in units of the two estimates' standard deviations (max over position and rotation); 0 if none."""
    worst = 0.0
    prev: tuple[NeedleEstimate, np.ndarray] | None = None
    for est, T_true in zip(estimates, truths, strict=True):
        if est.T_ee_needle is None or est.covariance is None:
            prev = None
            continue
        if prev is not None:
            e0, T0 = prev
            assert e0.T_ee_needle is not None
            assert e0.covariance is not None
            dc = np.linalg.norm(est.T_ee_needle[:3, 3] - e0.T_ee_needle[:3, 3])
            dc_true = np.linalg.norm(T_true[:3, 3] - T0[:3, 3])
            dr = np.linalg.norm(frames.so3_log(est.T_ee_needle[:3, :3] @ e0.T_ee_needle[:3, :3].T))
            dr_true = np.linalg.norm(frames.so3_log(T_true[:3, :3] @ T0[:3, :3].T))
            P = est.covariance + e0.covariance
            s_c = np.sqrt(np.linalg.eigvalsh(P[:3, :3]).max())
            s_r = np.sqrt(np.linalg.eigvalsh(P[3:, 3:]).max())
            worst = max(worst, (dc - dc_true) / s_c, (dr - dr_true) / s_r)
        prev = (est, T_true)
    return float(worst)
