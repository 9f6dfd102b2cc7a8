"""Scoring one pick-up trial against ground truth, as an observer of the `Episode` (docs/scoring.md).

The scorer is the only part of a trial that judges it: it is fed the task's transitions and each new
estimate, reads the truth from the world's `GroundTruth` handle, and never feeds anything back.

- every estimate: its centre error [mm] and needle-normal error [deg] in the rc frame;
- PREGRASP entered: the error of the estimate the grasp was planned on;
- CLOSE entered: the tool-tip error, true tip vs the planned grasp on the TRUE needle, in ws;
- VERIFY entered (the assistant has let go): where the jaws hold the wire, and the hold monitor starts;
- VERIFY left: the hold's result, the needle's true rise over the lift and where the jaws hold it at the
  end of the lift; VERIFY -> RETURN means the task's own vision check passed;
- the end (`finish`, told the episode's exception if one ended it): the outcome class
  (`sim_bridge.grasp_eval.classify`, or `error` after an exception) and the suture-ready verdict
  (`experiments.trial.suture`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from estimation.state import NeedleEstimate, TrackStatus
from experiments.calibration import rotation_angle_deg
from experiments.estimation_metrics import in_plane_deg
from experiments.stats import stats
from experiments.trial.config import ScoringConfig
from experiments.trial.episode import EpisodeObserver
from experiments.trial.suture import SutureReady, suture_ready
from planner.frames import inverse
from servo.grasp_adapter import GraspAdapter
from servo.task import TaskState
from sim_bridge.grasp_eval import (
    GraspOutcome,
    GraspPlacement,
    HoldMonitor,
    HoldResult,
    classify,
    grasp_placement,
    planned_tip_side,
)
from sim_bridge.ground_truth import GroundTruth
from sim_bridge.interfaces import StereoFrame

Array = NDArray[np.float64]


class EstimateError(NamedTuple):
    """One estimate against the truth at the tick it arrived (NaN errors when it has no pose)."""

    t: float  # the frame's capture time [s]
    position_mm: float  # |estimated - true| needle centre, rc frame [mm]
    normal_deg: float  # angle between the estimated and true needle-plane normals [deg]
    in_plane_deg: float  # rotation about the true normal, |.| [deg] (`estimation_metrics.in_plane_deg`)
    status: str  # the estimate's `estimation.state.TrackStatus` value
    still: bool  # the estimator's still flag


@dataclass(frozen=True)
class Score:
    """The scorer's verdict on one trial; lengths in metres, as measured."""

    outcome: GraspOutcome  # `ERROR` if the loop raised, else the class of the world's state
    held: bool
    suture: SutureReady
    placement_at_close: GraspPlacement | None  # where the jaws held the wire as VERIFY began
    placement_at_lift_end: GraspPlacement | None  # ... and as it ended (the lift and its hold)
    placement_at_end: GraspPlacement
    hold: HoldResult | None
    true_rise_ws: Array | None  # (3,) the needle's true motion over VERIFY [m]
    tip_error_ws: Array | None  # (3,) true tip - planned grasp on the true needle, at CLOSE [m]
    error_at_plan: tuple[float, float] | None  # (position [mm], rotation [deg]) of the planned-on estimate
    estimate_errors: tuple[EstimateError, ...]

    def tracking(self) -> dict[str, Any]:
        """The record's ``estimation_error_tracking`` block: frames, frames with a pose, frames by track
        status (measured = a measurement accepted that frame, `TrackStatus.TRACKING`; coasted = predicted
        only; lost), error statistics over the frames with a pose."""
        errs = [e for e in self.estimate_errors if not math.isnan(e.position_mm)]
        by_status = {s.value: sum(e.status == s.value for e in self.estimate_errors) for s in TrackStatus}
        return {"frames": len(self.estimate_errors), "frames_with_pose": len(errs),
                "position_mm": stats([e.position_mm for e in errs]), "normal_deg": stats([e.normal_deg for e in errs]),
                "in_plane_deg": stats([e.in_plane_deg for e in errs if not math.isnan(e.in_plane_deg)]),
                "frames_measured": by_status[TrackStatus.TRACKING.value],
                "frames_coasted": by_status[TrackStatus.COASTING.value],
                "frames_lost": by_status[TrackStatus.LOST.value]}


class GroundTruthScorer(EpisodeObserver):
    """Scores the trial from ground truth; `plans` is the task's planner adapter (the plan and the estimate
    it was made on), `jaw_length_m` the blades' length [m]. Call `finish` once the episode has ended."""

    def __init__(self, gt: GroundTruth, plans: GraspAdapter, jaw_length_m: float, scoring: ScoringConfig) -> None:
        self._gt, self._plans, self._jaw_length, self._scoring = gt, plans, jaw_length_m, scoring
        self._T_ws_world = inverse(gt.T_world_ws)
        self._monitor = HoldMonitor(gt)
        self._lifting = False  # the monitor has started (the assistant let go as VERIFY began)
        self._needle_before_lift_ws: Array | None = None
        self.estimate_errors: list[EstimateError] = []
        self.error_at_plan: tuple[float, float] | None = None
        self.tip_error_ws: Array | None = None
        self.placement_at_close: GraspPlacement | None = None
        self.placement_at_lift_end: GraspPlacement | None = None
        self.planned_fraction: float | None = None  # the s of the plan the jaws closed on
        self.tip_side_planned: int | None = None
        self.vision_check_passed = False  # the task went VERIFY -> RETURN: its own check saw the lift
        self.hold: HoldResult | None = None
        self.true_rise_ws: Array | None = None

    def _T_rc_needle_true(self) -> Array:
        return inverse(self._gt.T_world_rc()) @ self._gt.T_world_needle()

    def _needle_ws(self) -> Array:
        return (self._T_ws_world @ self._gt.T_world_needle())[:3, 3]

    def on_frame(self, frame: StereoFrame, estimate: NeedleEstimate, state: TaskState) -> None:
        T_true = self._T_rc_needle_true()
        if estimate.T_rc_needle is not None:
            dp = float(np.linalg.norm(estimate.T_rc_needle[:3, 3] - T_true[:3, 3]) * 1e3)
            dz = math.degrees(math.acos(max(-1.0, min(1.0, float(estimate.T_rc_needle[:3, 2] @ T_true[:3, 2])))))
            di = abs(in_plane_deg(estimate.T_rc_needle[:3, :3], T_true[:3, :3]))
        else:
            dp = dz = di = math.nan
        self.estimate_errors.append(EstimateError(frame.t, dp, dz, di, estimate.status.value, estimate.still))

    def on_transition(self, t: float, source: TaskState, target: TaskState) -> None:
        gt, plans = self._gt, self._plans
        if target is TaskState.PREGRASP and plans.T_rc_needle is not None:
            T_true = self._T_rc_needle_true()
            self.error_at_plan = (float(np.linalg.norm(plans.T_rc_needle[:3, 3] - T_true[:3, 3]) * 1e3),
                                  rotation_angle_deg(plans.T_rc_needle[:3, :3].T @ T_true[:3, :3]))
        if target is TaskState.CLOSE and plans.last is not None:
            plan = plans.last
            self.planned_fraction = plan.params.s
            self.tip_side_planned = planned_tip_side(plan.T_needle_grasp, plans.geometry.phi(plan.params.s))
            T_goal_world = gt.T_world_needle() @ plan.T_needle_grasp
            T = self._T_ws_world
            self.tip_error_ws = ((T @ np.append(gt.T_world_tip()[:3, 3], 1.0))[:3]
                                 - (T @ np.append(T_goal_world[:3, 3], 1.0))[:3])
        if target is TaskState.VERIFY:
            self.placement_at_close = grasp_placement(gt, self._jaw_length)
            self._monitor.start()
            self._lifting = True
            self._needle_before_lift_ws = self._needle_ws()
        if source is TaskState.VERIFY:
            self.hold = self._monitor.result()
            self.placement_at_lift_end = grasp_placement(gt, self._jaw_length)
            self.vision_check_passed = target is TaskState.RETURN
            if self._needle_before_lift_ws is not None:
                self.true_rise_ws = self._needle_ws() - self._needle_before_lift_ws

    def on_step(self, t: float, state: TaskState) -> None:
        if state is TaskState.VERIFY:
            self._monitor.update()

    def finish(self, error: str | None) -> Score:
        """The verdict, `error` being the exception that ended the episode (`EpisodeEnd.error`) or None.

        After an exception the outcome is `error`, never a class of the world's state (docs/scoring.md).
        Otherwise a grasp is scored where the jaws closed (the paper's miss/fail distances are the tip's at
        the attempt); a trial that never closed them is scored where it ended."""
        if self._lifting and self.hold is None:
            self.hold = self._monitor.result()
        held = bool(self.hold is not None and self.hold.held)
        at_end = grasp_placement(self._gt, self._jaw_length)
        placement = self.placement_at_close if self.placement_at_close is not None else at_end
        sc = self._scoring
        outcome = (GraspOutcome.ERROR if error is not None
                   else classify(held, placement, sc.desired_fraction_from_tip, sc.fraction_tolerance))
        suture = suture_ready(held, self.placement_at_lift_end, self.planned_fraction, self.tip_side_planned,
                              self.vision_check_passed, error, sc.fraction_tolerance,
                              sc.jaw_perpendicular_tolerance_deg)
        return Score(outcome, held, suture, self.placement_at_close, self.placement_at_lift_end, at_end, self.hold,
                     self.true_rise_ws, self.tip_error_ws, self.error_at_plan, tuple(self.estimate_errors))
