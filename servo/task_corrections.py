"""The corrections at the end of a move, a part of `servo.task.PickupTask` (issue 15; docs/tool-feedback.md).

- At the pre-grasp (`replan_at_pregrasp`): the grasp planned again on the newest estimate, in the frame
  corrected at that configuration (Paradis et al. 2021's correction at the end of a move).
- At the grasp pose (`correct_at_grasp`): the grasp moved by the change of the needle-to-tool relative pose
  seen there (`servo.grasp_correction`), step by step, each a checked Ruckig path.

A mixin: the state it reads (annotated below) and the helpers it calls (`_go`, `_plan_result`,
`_start_trajectory`, ...) are the task's.
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from estimation.state import NeedleEstimate
from planner.errors import PathOutsideLimits, PlannerError, Unreachable
from planner.trajectory import CheckedPaths, JointState, JointTrajectory
from servo.errors import require
from servo.grasp_correction import correct_grasp
from servo.task_types import GraspPlanLike, TaskConfig, TaskState

if TYPE_CHECKING:
    from planner.kinematics import PSM


class EndOfMoveCorrections:
    """`PickupTask`'s re-plan at the pre-grasp and correction at the grasp (module docstring)."""

    psm: PSM
    cfg: TaskConfig
    paths: CheckedPaths
    _q: NDArray[np.float64]
    _traj: JointTrajectory | None
    _traj_t0: float
    _plan: GraspPlanLike | None
    _plan_needle: NDArray[np.float64] | None
    _planning_needle: NDArray[np.float64] | None
    _grasp_corrections: int
    _legs: list[NDArray[np.float64]]

    def _pregrasp_plan(self, t: float, est: NeedleEstimate | None) -> tuple[GraspPlanLike | None, str]:
        """The grasp to take from the pre-grasp: the first plan, or with `replan_at_pregrasp` one made
        `pregrasp_settle_s` after arriving on the newest valid estimate (None: not ready yet, hold); the
        second part is the reason for the log."""
        first = require(self._plan, "a grasp plan")
        c = self.cfg
        if not c.replan_at_pregrasp:
            return first, ""
        arrived = self._traj_t0 + require(self._traj, "a trajectory").duration
        if t - arrived < c.pregrasp_settle_s:
            return None, ""
        if est is None:
            return (first, "; no valid estimate to re-plan on: the first plan") if (
                t - arrived >= c.pregrasp_settle_s + 1.0) else (None, "")
        result = self._plan_result(t, est)
        if result is None:
            return None, ""
        if isinstance(result, PlannerError):
            return first, f"; re-planning failed ({type(result).__name__}): the first plan"
        shift = float(np.linalg.norm(self.psm.fk(result.q)[:3, 3] - self.psm.fk(first.q)[:3, 3]))
        if shift > c.replan_max_shift_m:
            return first, (f"; re-plan {shift * 1e3:.1f} mm from the first (> {c.replan_max_shift_m * 1e3:g} mm): "
                           "the first plan")
        try:
            self._check_approach_from_here(result)
        except PathOutsideLimits as exc:
            return first, f"; re-plan path refused ({exc}): the first plan"
        self._plan, self._plan_needle = result, self._planning_needle
        return result, f"; re-planned ({shift * 1e3:.2f} mm from the first)"

    def _at_grasp(self, t: float) -> None:
        """At the grasp pose: close, or with `correct_at_grasp` first correct it (`_grasp_correction`)."""
        if self._legs:  # a correction's retreat and new approach: the next leg, checked when it was planned
            self._start_trajectory(t, self._legs.pop(0), self.cfg.jaw_open_rad, "grasp correction")
            return
        step, why = self._grasp_correction(t)
        if step is None:
            return  # settling, or waiting for an estimate captured here: hold
        if step is not False:
            self._traj, self._traj_t0 = step, t
            self._grasp_corrections += 1
            self._go(t, TaskState.GRASP, why)
        elif self._start_trajectory(t, self._q, self.cfg.jaw_closed_rad, "close"):
            self._go(t, TaskState.CLOSE, "at grasp pose" + why)

    def _grasp_correction(self, t: float) -> tuple[JointTrajectory | bool | None, str]:
        """The last centimetre: a checked path to the corrected grasp; False: close here (the reason after it);
        None: not ready (settling, or no estimate captured here yet)."""
        c = self.cfg
        if not c.correct_at_grasp:
            return False, ""
        done = f" ({self._grasp_corrections} correction{'s' * (self._grasp_corrections != 1)})"
        if self._grasp_corrections >= c.grasp_corrections_max:
            return False, done
        arrived = self._traj_t0 + require(self._traj, "a trajectory").duration
        if t - arrived < c.grasp_settle_s:
            return None, ""
        est = self._measured_since(arrived)
        if est is None:
            return (False, "; no estimate captured at the grasp pose within 1 s: not corrected") if (
                t - arrived >= c.grasp_settle_s + 1.0) else (None, "")
        plan = require(self._plan, "a grasp plan")
        try:
            fix = correct_grasp(self.psm, require(self._plan_needle, "the plan's needle pose"), np.asarray(plan.q),
                                self._T_rc_needle(est), self._q)
        except Unreachable as exc:
            return False, f"; the corrected grasp is unreachable ({exc}): not corrected"
        if fix.shift_m > c.grasp_correction_limit_m:
            return False, (f"; correction of {fix.shift_m * 1e3:.1f} mm > {c.grasp_correction_limit_m * 1e3:g} mm "
                           "not trusted")
        if fix.shift_m < c.grasp_correction_min_m:
            return False, done + f"; the next step {fix.shift_m * 1e3:.2f} mm"
        legs, how = [fix.q], ""
        if fix.shift_m > c.grasp_correction_max_m:  # not sideways between open jaws round the wire: back out first
            try:
                q_pre_plan = np.asarray(plan.q_pregrasp)
                q_pre = correct_grasp(self.psm, require(self._plan_needle, "the plan's needle pose"), q_pre_plan,
                                      self._T_rc_needle(est), q_pre_plan).q
            except Unreachable as exc:
                return False, f"; the corrected pre-grasp is unreachable ({exc}): not corrected"
            legs, how = [np.asarray(plan.q_pregrasp), q_pre, fix.q], "; back to the pre-grasp, approached again"
        try:
            path = self.paths.plan(self._setpoint7(), np.append(legs[0], c.jaw_open_rad), "grasp correction")
            rest = np.zeros(7)
            for a, b in itertools.pairwise(legs):
                self.paths.plan(JointState(np.append(a, c.jaw_open_rad), rest, rest), np.append(b, c.jaw_open_rad),
                                "grasp correction")
            self._check_approach_from_here_q(fix.q)
        except PathOutsideLimits as exc:
            return False, f"; correction path refused ({exc}): not corrected"
        self._legs = legs[1:]
        return path, (f"corrected on the relative pose seen here: {fix.shift_m * 1e3:.2f} mm, "
                      f"{math.degrees(fix.angle_rad):.2f} deg{how}")

    def _check_approach_from_here(self, plan: GraspPlanLike) -> None:
        """The re-planned grasp's close path, from rest at its grasp pose (the grasp path itself is checked
        when it starts)."""
        self._check_approach_from_here_q(np.asarray(plan.q))

    def _check_approach_from_here_q(self, q_grasp: NDArray[np.float64]) -> None:
        rest, q = np.zeros(7), np.append(q_grasp, self.cfg.jaw_open_rad)
        self.paths.plan(JointState(q, rest, rest), np.append(q_grasp, self.cfg.jaw_closed_rad), "close")
