"""Random needle poses with at least one feasible grasp, for the benchmark and the tests.

A scenario is built backwards: draw a joint vector ``q_true`` inside a working box, draw grasp parameters
``params_true`` inside the planner's bounds, and place the needle so that the grasp ``params_true`` puts
the tool tip at ``psm.fk(q_true)``: ``T_rc_needle = fk(q_true) inverse(T_needle_tip(params_true))``. The
true grasp's pre-grasp must be reachable too, so every scenario has a feasible grasp (not necessarily the
optimal one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.errors import Unreachable
from planner.frames import inverse
from planner.grasp.params import GraspParams, NeedleGeometry, T_needle_tip, T_rc_pregrasp
from planner.ik import analytic_ik
from planner.kinematics import PSM

__all__ = ["WORKSPACE_Q_BOX", "NeedleScenario", "random_reachable_needle"]

# The box q_true is drawn from: yaw +-0.6 rad and pitch +-0.5 rad (the tip within ~+-90 mm laterally of
# the shaft's rest line at 150 mm: the paper's Table I spans x -108..4 mm, y -8..14 mm); insertion
# 0.10-0.20 m (tip z -94..-194 mm; Table I: -136..-164 mm); roll over +-pi; wrist pitch and yaw +-1.2 rad
# (0.2 rad inside their +-1.396 rad limits, so the drawn grasp itself is not on a limit).
WORKSPACE_Q_BOX = (
    np.array([-0.6, -0.5, 0.10, -math.pi, -1.2, -1.2]),
    np.array([0.6, 0.5, 0.20, math.pi, 1.2, 1.2]),
)
_MAX_DRAWS = 1000


@dataclass(frozen=True)
class NeedleScenario:
    """A needle pose with a known feasible grasp ``params_true`` reached at ``q_true``."""

    T_rc_needle: NDArray[np.float64]
    needle: NeedleGeometry
    q_true: NDArray[np.float64]
    params_true: GraspParams


def random_reachable_needle(psm: PSM, rng: np.random.Generator, needle: NeedleGeometry,
                            s_range: tuple[float, float], tilt_max: float, depth_range: tuple[float, float],
                            backoff: float, q_box: tuple[NDArray[np.float64], NDArray[np.float64]] = WORKSPACE_Q_BOX,
                            ) -> NeedleScenario:
    """One scenario (module docstring); grasp parameters uniform in the bounds, roll uniform on the circle."""
    for _ in range(_MAX_DRAWS):
        q = rng.uniform(q_box[0], q_box[1])
        params = GraspParams(rng.uniform(*s_range), rng.uniform(-math.pi, math.pi),
                             rng.uniform(-tilt_max, tilt_max), rng.uniform(*depth_range), bool(rng.integers(2)))
        T_rc_tip = psm.fk(q)
        try:
            analytic_ik(psm, T_rc_pregrasp(T_rc_tip, backoff), q_ref=q)
        except Unreachable:
            continue
        T_rc_needle = T_rc_tip @ inverse(T_needle_tip(params, needle))
        return NeedleScenario(T_rc_needle, needle, q, params)
    raise RuntimeError(f"no scenario with a reachable pre-grasp in {_MAX_DRAWS} draws")
