"""The record of one pick-up trial: a typed value that serialises to one line of ``trials.jsonl``.

`TrialRecord.to_json` gives the JSON object the readers of a run depend on (`experiments.report`,
`experiments.robustness`, the `report` command, ``--resume``): its keys, their order and their value
shapes are the file format (`RECORD_FIELDS`). Lengths are in mm and angles in degrees, as the names say.
A trial that raised before it could make its record gets `base_record`'s fields from the runner instead.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from experiments.trial.suture import SutureReadyChecks, SutureReadyMeasures
from experiments.trial.timeline import TransitionRow
from servo.task import TaskState
from sim_bridge.grasp_eval import GraspOutcome, HoldResult


@dataclass(frozen=True)
class EstimationErrorAtPlan:
    """The estimate the grasp was planned on, against the true needle (rc frame)."""

    position_error_mm: float
    rotation_error_deg: float


@dataclass(frozen=True)
class PlanSummary:
    """The last grasp plan of the trial (`planner.grasp.GraspPlan`)."""

    solver: str  # `PlanSolver` value
    status: str  # `PlanStatus` value
    s: float  # grasp position on the needle [-]
    jaw_plane_angle_deg: float
    solve_time_s: float  # wall time of the plan


@dataclass(frozen=True)
class VideoSummary:
    """The trial's GIF: its file name in the run directory and its frames."""

    file: str
    frames: int
    frames_over_limit: int


@dataclass(frozen=True)
class TrialRecord:
    """One trial's results (the fields of ``trials.jsonl``, in file order; docs/scoring.md)."""

    trial: int
    outcome: GraspOutcome  # `error` if the loop raised (never a class of the world's state then)
    held: bool  # the hold monitor's verdict: released by the assistant, held by friction through the lift
    suture_ready: bool  # every one of `suture_ready_checks` holds (docs/scoring.md#suture-ready)
    suture_ready_checks: SutureReadyChecks
    suture_ready_measures: SutureReadyMeasures  # what the checks were decided on, at the end of the lift
    final_state: TaskState
    task_completed: bool  # the task reached DONE (its own, vision-based, check passed)
    # The needle's TRUE motion in ws over VERIFY (the task's own check uses the estimate): 10 mm up along
    # z if it followed the lift.
    true_needle_rise_ws_mm: list[float] | None
    end_reason: str
    verify_measure: str | None  # what the task's VERIFY measured the rise on
    task_time_s: float | None  # `timeline.task_time`
    sim_time_s: float
    wall_time_s: float  # the trial's wall time (a measurement of the machine, not a result)
    controller: str
    tip_error_mm: float | None  # |tip_error_ws_mm|
    tip_error_ws_mm: list[float] | None  # true tip - planned grasp on the true needle at CLOSE, ws axes
    jaws_to_wire_mm_at_close: float | None
    jaws_to_wire_mm_at_end: float
    grasp_arc_fraction_from_tip: float | None
    grasp_jaw_plane_angle_deg: float | None
    grasp_depth_in_jaws_mm: float | None
    assistant_released_at_s: float | None
    hold: HoldResult | None  # drift in [m] and [rad], as `sim_bridge.grasp_eval` measures it
    estimation_error_at_plan: EstimationErrorAtPlan | None
    # frames, frames_with_pose, position_mm, normal_deg and in_plane_deg stats, frames_measured / _coasted / _lost
    estimation_error_tracking: dict[str, Any]
    estimator_counters: dict[str, int]  # `estimation.state.TrackerCounters`
    state_durations_s: dict[str, float]
    transitions: list[TransitionRow]
    plan: PlanSummary | None
    servo: dict[str, Any]  # `experiments.servo_metrics.servo_metrics`
    needle_start_offset_mm: float  # the assistant's start pose from the scene's nominal one
    video: VideoSummary | None
    calibration: dict[str, Any]  # `experiments.calibration.Calibration.report`
    shortcuts: list[str]  # ground-truth shortcuts the run took (none by default)
    compute: dict[str, Any]  # compute latency on the sim clock: `experiments.trial.compute.compute_record`
    error: str | None  # an exception that ended the episode, with its traceback
    gap: dict[str, Any] | None = None  # the reality gap's state (`experiments.trial.gap_log.GapLog.report`)
    # Every contact but the grasp and the assistant's hold: `sim_bridge.contacts.ContactSummary.to_json`
    unplanned_contacts: dict[str, Any] | None = None
    # `servo.tool_feedback` (issue 15): the filter's and detector's counters, refusals, and the correction's
    # accuracy on ground truth (`experiments.trial.tool_log.ToolCorrectionLog.report`); None when off.
    tool_feedback: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        """The JSON object of ``trials.jsonl``: enums as their values, nested records as objects."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, GraspOutcome | TaskState):
                v = v.value
            elif dataclasses.is_dataclass(v) and not isinstance(v, type):
                v = dataclasses.asdict(v)
            out[f.name] = v
        return out


# The keys of a record, in file order: the format `TrialRecord.to_json` writes.
RECORD_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(TrialRecord))


def base_record(key: tuple[int, str]) -> dict[str, Any]:
    """The identifying fields of a trial's record (for a trial that raised before making its own)."""
    return {"trial": key[0], "controller": key[1], "held": False, "suture_ready": False, "task_completed": False}


def record_key(record: dict[str, Any]) -> tuple[int, str]:
    """A record's key in the run: (trial index, controller)."""
    return int(record["trial"]), str(record.get("controller", ""))
