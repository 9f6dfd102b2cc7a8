"""One pick-up trial: a reset world, the closed-loop `Episode` with its observers, the scorer, the record.

This is where the parts meet. The episode gets only the robot's interfaces (arm, camera, clock) and the
assistant; the ground truth goes to the scorer and the picture's trace, and to the assistant's start pose
(the human who hands the needle over knows where it is).

Everything random in the trial is drawn from ``(cfg.seed, index)`` (the needle's start pose, the
assistant's wander, the camera's faults), never from the trials run before it in this world, and never
from the controller: both controllers of the ablation see the same needle path.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from experiments.assistant import AssistantScript, start_pose
from experiments.calibration import Calibration, rotation_angle_deg, touch_registration
from experiments.servo_metrics import ServoRecorder, servo_metrics
from experiments.trial.compute import ComputeLatency, compute_record
from experiments.trial.config import TrialConfig
from experiments.trial.episode import Episode, EpisodeObserver
from experiments.trial.gap_log import GapLog
from experiments.trial.observers import CommandLog, EpisodeVideo, TrialTrace
from experiments.trial.record import EstimationErrorAtPlan, PlanSummary, TrialRecord, VideoSummary
from experiments.trial.scorer import EstimateError, GroundTruthScorer
from experiments.trial.summary import shortcuts
from experiments.trial.timeline import state_durations, task_time
from experiments.trial.tool_feedback import ToolFeedback
from experiments.trial.tool_log import CorrectionSample, ToolCorrectionLog
from planner.errors import ConfigError
from planner.grasp.params import NeedleGeometry
from planner.grasp.plan import GraspPlanner
from planner.kinematics import PSM
from servo import make_controller
from servo.grasp_adapter import GraspAdapter
from servo.task import PickupTask, TaskState
from sim_bridge.world import SimWorld


@dataclass(frozen=True)
class TrialSetup:
    """What every trial of a run shares: the world (reset before each trial), the calibration the pipeline
    uses, the grasp planner, and the estimator's needle model and settings."""

    world: SimWorld
    calibration: Calibration
    planner: GraspPlanner
    model: NeedleModel
    estimation: EstimationConfig


@dataclass(frozen=True)
class TrialResult:
    """A finished trial: its record, and what its picture is drawn from."""

    record: TrialRecord
    trace: TrialTrace
    estimate_errors: tuple[EstimateError, ...]
    tool_samples: tuple[CorrectionSample, ...] = ()  # tool feedback's score per frame (empty without it)


def _register_episode(world: SimWorld, cal: Calibration, cfg: TrialConfig, episode_seed: int) -> Calibration:
    """`cal` with `T_rc_ws` touched again in this episode, where the gap draws hidden joint offsets per
    episode (`reality_gap.random_offsets`, the SRC preset): on a robot those offsets stay put for a session,
    and a session starts with the touch registration, so each episode here is its own session. Any other
    gap is the same in every episode, and the run's one registration holds. Leaves the world reset."""
    if cfg.calibration.registration != "touch" or not any(world.cfg.reality_gap.random_offsets):
        return cal
    T_rc_ws, reg = touch_registration(world, cfg.calibration, cfg.seed)
    world.reset(episode_seed=episode_seed)  # the registration's own reset draws no episode
    T_true = world.ground_truth.T_rc_ws()
    report = {**cal.report, **reg, "T_rc_ws_source": "touch registration in this episode (per-episode gap)",
              "T_rc_ws_position_error_mm": float(np.linalg.norm(T_rc_ws[:3, 3] - T_true[:3, 3]) * 1e3),
              "T_rc_ws_rotation_error_deg": rotation_angle_deg(T_rc_ws[:3, :3].T @ T_true[:3, :3])}
    return dataclasses.replace(cal, T_rc_ws=T_rc_ws, report=report)


def run_trial(setup: TrialSetup, cfg: TrialConfig, index: int, controller: str,
              video_path: Path | None = None) -> TrialResult:
    """Trial `index` of `cfg` with `controller` ("mpc" or "dls") from a reset world.

    With `video_path`, the left view of every kept frame, with the estimate, the plan and the state drawn
    on it, goes to that GIF (`experiments.video`).
    """
    wall0 = time.perf_counter()
    world, cal, model = setup.world, setup.calibration, setup.model
    episode_seed = cfg.seed * 100_003 + index
    world.reset(episode_seed=episode_seed)
    cal = _register_episode(world, cal, cfg, episode_seed)
    gt = world.ground_truth
    psm = PSM(world.params)
    T_rc_ee = cal.T_rc_ws @ cal.T_ws_ee
    pipeline = NeedlePipeline(cal.rig, model, setup.estimation, T_rc_ee=T_rc_ee)
    recorder = ServoRecorder(make_controller(controller, cfg.servo, psm), world.clock.now)  # type: ignore[arg-type]
    plans = GraspAdapter(setup.planner, NeedleGeometry(model.radius, model.arc_span, model.end_angles[0]))
    task = PickupTask(psm, recorder, plans, cal.T_rc_ws, cal.T_ws_ee, cfg.task,  # type: ignore[arg-type]
                      marker_points_needle=model.marker_points)
    camera = world.camera

    rng = np.random.default_rng([cfg.seed, index])
    T_start = start_pose(gt.T_world_needle(), gt.T_world_ws[:3, :3], cfg.assistant, rng, index)
    # A hand-off (grasp_moving): the moving hand stops when it feels the jaws grip, both blades on the needle.
    grip_felt = (lambda: min(gt.jaw_needle_contacts()) > 0) if cfg.task.grasp_moving else None
    assistant = AssistantScript(world.grasper, cfg.assistant, T_start, int(rng.integers(2**31)), grip_felt)

    scorer = GroundTruthScorer(gt, plans, world.params.jaw.length, cfg.scoring)
    trace = TrialTrace(gt, psm, cal.T_rc_ws)
    commands = CommandLog(world.period)
    gap_log = GapLog(world.arm)
    observers: list[EpisodeObserver] = [scorer, trace, commands, gap_log]
    video = None
    if video_path is not None:
        video = EpisodeVideo(video_path, camera.rate, model, cal.rig.left, T_rc_ee, plans,
                             f"{controller.upper()} trial {index}")
        observers.append(video)
    tool, tool_log = None, None
    if cfg.servo.tool_feedback:
        if setup.estimation.tool is None:
            raise ConfigError("servo.tool_feedback", True, "a 'tool' section in the estimation config")
        tool = ToolFeedback(psm, cal.rig, setup.estimation.tool, T_rc_ee, pipeline, world.period)
        tool_log = ToolCorrectionLog(gt, tool, cal.T_ws_ee)
        observers.append(tool_log)
    episode = Episode(world.arm, camera, world.clock, pipeline, task, assistant, cfg.time_budget_s, observers,
                      ComputeLatency.from_config(cfg.compute, world.period), tool)
    end = episode.run()

    video_info = video.close() if video is not None else None
    score = scorer.finish(end.error)
    trace.last_frame = None if (last := camera.latest()) is None else last.left
    transitions = [(tr.t, tr.source.value, tr.target.value, tr.reason) for tr in task.transitions]
    t_end = world.time
    wall_time_s = time.perf_counter() - wall0
    plan, at_close, tip_error = plans.last, score.placement_at_close, score.tip_error_ws
    record = TrialRecord(
        trial=index,
        outcome=score.outcome,
        held=score.held,
        suture_ready=score.suture.ready,
        suture_ready_checks=score.suture.checks,
        suture_ready_measures=score.suture.measures,
        final_state=task.state,
        task_completed=task.state is TaskState.DONE,
        true_needle_rise_ws_mm=None if score.true_rise_ws is None else (score.true_rise_ws * 1e3).tolist(),
        end_reason=end.reason,
        verify_measure=task.verify_measure or None,
        task_time_s=task_time(transitions),
        sim_time_s=t_end,
        wall_time_s=wall_time_s,
        controller=controller,
        tip_error_mm=None if tip_error is None else float(np.linalg.norm(tip_error) * 1e3),
        tip_error_ws_mm=None if tip_error is None else (tip_error * 1e3).tolist(),
        jaws_to_wire_mm_at_close=None if at_close is None else at_close.jaws_to_wire * 1e3,
        jaws_to_wire_mm_at_end=score.placement_at_end.jaws_to_wire * 1e3,
        grasp_arc_fraction_from_tip=None if at_close is None else at_close.arc_fraction_from_tip,
        grasp_jaw_plane_angle_deg=None if at_close is None else at_close.jaw_plane_angle_deg,
        grasp_depth_in_jaws_mm=None if at_close is None else at_close.depth_in_jaws * 1e3,
        assistant_released_at_s=assistant.released_at,
        hold=score.hold,
        estimation_error_at_plan=None if score.error_at_plan is None else EstimationErrorAtPlan(*score.error_at_plan),
        estimation_error_tracking=score.tracking(),
        estimator_counters=dataclasses.asdict(pipeline.counters),
        state_durations_s=state_durations(transitions, t_end),
        transitions=transitions,
        plan=None if plan is None else PlanSummary(plan.solver.value, plan.status.value, plan.params.s,
                                                   math.degrees(plan.jaw_plane_angle), plan.solve_time),
        servo=servo_metrics(psm, recorder, commands.stream, assistant.t_still,
                            next((tr.t for tr in task.transitions if tr.target is TaskState.CLOSE), None),
                            assistant.presented_at),
        needle_start_offset_mm=float(np.linalg.norm(T_start[:3, 3] - world.cfg.needle.T_world_needle[:3, 3]) * 1e3),
        video=None if video_info is None else VideoSummary(video_info.path.name, video_info.frames,
                                                           video_info.frames_over_limit),
        calibration=cal.report,
        shortcuts=shortcuts(cfg),
        compute=compute_record(cfg.compute, world.period),
        error=end.error,
        unplanned_contacts=gt.unplanned_contacts().to_json(),
        gap=gap_log.report(),
        tool_feedback=None if tool is None or tool_log is None else {**tool.report(), "correction": tool_log.report()},
    )
    return TrialResult(record, trace, score.estimate_errors, () if tool_log is None else tuple(tool_log.samples))
