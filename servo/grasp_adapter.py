"""`GraspAdapter`: `PickupTask`'s grasp-planner interface over `planner.grasp.GraspPlanner`.

The task asks for a grasp of the needle at ``T_rc_needle`` (the estimate it trusts); the planner also needs
the needle's geometry, which is fixed for a trial. The adapter binds that geometry and keeps the last plan
and the needle pose it was planned for, so the harness can draw the plan and score the estimate it used.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from planner.grasp.params import NeedleGeometry
from planner.grasp.plan import GraspPlan, GraspPlanner

Array = NDArray[np.float64]


class GraspAdapter:
    """A `servo.task.GraspPlannerLike` for one needle geometry; `last` is the last plan, `T_rc_needle` the
    needle pose (rc frame, 4x4) it was asked about (None before the first call)."""

    def __init__(self, planner: GraspPlanner, geometry: NeedleGeometry) -> None:
        self.planner = planner
        self.geometry = geometry
        self.last: GraspPlan | None = None
        self.T_rc_needle: Array | None = None

    def plan(self, T_rc_needle: Array, q_current: Array) -> GraspPlan:
        """The planner's grasp of the needle at `T_rc_needle` from the joints `q_current` [rad, m]; raises
        `planner.grasp.GraspUnreachable` (a `planner.errors.Unreachable`) if there is none."""
        self.T_rc_needle = np.array(T_rc_needle)
        self.last = self.planner.plan(T_rc_needle, self.geometry, q_current)
        return self.last
