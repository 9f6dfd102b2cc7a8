"""One end-to-end needle pick-up trial in the simulator (issue 7, first step): build, calibrate, run, score.

Data flow (design.md), with no ground truth anywhere in the loop:

1. `SimWorld` renders stereo pairs at the camera rate and steps physics at the control rate.
2. Calibration from pixels: the stereo rig from rendered 3 mm chessboards (`calibrate_stereo`), ``T_ws_ee``
   from the extrinsic board lying on the /ws floor (`calibrate_extrinsics`), ``T_rc_ws`` from board
   corners "touched" by the tool tip and recorded by NOMINAL FK of the MEASURED joints
   (`register_points`). Ground truth only plays the human: it labels the board's origin corner in the
   image and tells the scripted operator where to move the tool.
3. `NeedlePipeline` turns each new stereo pair into a `NeedleEstimate`.
4. `PickupTask` (MPC or DLS controller, `GraspPlanner`) turns estimates and measured joints into
   ``servo_jp`` / ``jaw.servo_jp`` commands every control tick.
5. The harness plays the assistant: it moves the needle, holds it still, and releases it when the task
   enters VERIFY, so the lift tests a real grasp held by friction.
6. Scoring against ground truth (`sim_bridge.grasp_eval`): outcome class, grasp placement, tool-tip error,
   task time, per-state durations, estimation error. One JSON line per trial, ``summary.json`` and a
   picture ``trial_XXX.png``.
"""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import sim_bridge  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from estimation.state import NeedleEstimate
from experiments.assistant import AssistantScript, start_pose
from experiments.calibration import Calibration, calibrate, rotation_angle_deg
from experiments.config import as_dict
from experiments.environment import environment
from experiments.paper import load_paper_reference
from experiments.report import write_report
from experiments.results import ENVIRONMENT_FILE, SUMMARY_FILE, TrialLog, write_config, write_json
from experiments.runner import Progress, RunOptions, execute
from experiments.servo_metrics import CommandStream, ServoRecorder, servo_metrics
from experiments.stats import printable, stats
from experiments.trial.config import TrialConfig
from experiments.video import TrialVideo, overlay_from_estimate
from planner.errors import ConfigError
from planner.frames import inverse
from planner.grasp.params import NeedleGeometry
from planner.grasp.plan import GraspPlan, GraspPlanner
from planner.kinematics import PSM
from servo import make_controller
from servo.task import TERMINAL, PickupTask, TaskState
from sim_bridge.config import SimConfig, load_sim_config
from sim_bridge.grasp_eval import GraspOutcome, HoldMonitor, classify, grasp_placement
from sim_bridge.world import SimWorld

Array = NDArray[np.float64]

# A painted band may be this much thicker than the wire [m]: a straight band must cover the curved wire
# (2 x the 0.09 mm sagitta of a 3 mm band on a 12 mm radius) plus the paint.
PAINTED_BAND_EXTRA_M = 0.00025
# Log the true tip and needle every this many control ticks: 50 Hz at 500 Hz, enough for the plots.
LOG_EVERY_TICKS = 10


# ------------------------------------------------------------------------------------------ helpers


def sim_marker_fractions(model: NeedleModel) -> tuple[float, float, float]:
    """The sim's marker positions (arc fractions from the tip, increasing) that paint `model`'s bands.

    The estimator's model measures band centres as arc angles from the tail end; the sim names points by
    arc fraction from the tip: ``f = 1 - angle / arc_span``.
    """
    f = sorted(1.0 - a / model.arc_span for a in model.marker_arc)
    return (f[0], f[1], f[2])


def sim_config_for(model: NeedleModel, path: str) -> SimConfig:
    """The sim config at `path`, checked to build the needle of configs/needle.yaml (radius, wire, bands).

    A mismatch is a `ConfigError` naming the sim key: the estimator would track a needle that is not there.
    """
    cfg = load_sim_config(path)
    n = cfg.needle
    if not (math.isclose(n.radius, model.radius, rel_tol=1e-9)
            and math.isclose(n.wire_diameter, model.wire_diameter, rel_tol=1e-9)):
        raise ConfigError("sim_config.needle", {"radius": n.radius, "wire_diameter": n.wire_diameter},
                          f"the needle of configs/needle.yaml (radius {model.radius}, wire {model.wire_diameter})")
    want = sim_marker_fractions(model)
    have = tuple(sorted(n.markers.arc_fractions_from_tip))
    if not all(math.isclose(a, b, abs_tol=1e-9) for a, b in zip(have, want, strict=True)):
        raise ConfigError("sim_config.needle.markers.arc_fractions_from_tip", list(have),
                          f"the bands of configs/needle.yaml as fractions from the tip, {[round(f, 6) for f in want]}")
    if not math.isclose(n.markers.length, model.band_length, rel_tol=1e-9):
        raise ConfigError("sim_config.needle.markers.length", n.markers.length,
                          f"configs/needle.yaml's band_length {model.band_length}")
    # The bands' thickness sets the blob areas the tracker expects: painted (band_diameter 0) allows a band
    # up to PAINTED_BAND_EXTRA_M thicker than the wire, a sleeve must match band_diameter.
    lo, hi = ((model.wire_diameter, model.wire_diameter + PAINTED_BAND_EXTRA_M) if model.band_diameter == 0.0
              else (model.band_diameter * (1 - 1e-9), model.band_diameter * (1 + 1e-9)))
    if not lo <= n.markers.diameter <= hi:
        raise ConfigError("sim_config.needle.markers.diameter", n.markers.diameter,
                          f"[{lo:.6g}, {hi:.6g}] m: the bands of configs/needle.yaml (band_diameter "
                          f"{model.band_diameter:g}, wire {model.wire_diameter:g})")
    return cfg


def state_durations(transitions: list[tuple[float, str, str, str]], t_end: float) -> dict[str, float]:
    """Time spent in each state [s] from the transition list (t, source, target, reason)."""
    out: dict[str, float] = {}
    for k, (t, _src, dst, _reason) in enumerate(transitions):
        t_next = transitions[k + 1][0] if k + 1 < len(transitions) else t_end
        out[dst] = out.get(dst, 0.0) + (t_next - t)
    return out


def task_time(transitions: list[tuple[float, str, str, str]]) -> float | None:
    """From the end of the last FOLLOW to the verified grasp (VERIFY -> RETURN) [s], None if never verified."""
    t_verified = next((t for t, s, d, _ in transitions if s == "verify" and d == "return"), None)
    if t_verified is None:
        return None
    ends = [t for t, s, _d, _ in transitions if s == "follow" and t <= t_verified]
    return t_verified - ends[-1] if ends else None


# ------------------------------------------------------------------------------------------ calibration


class GraspAdapter:
    """`PickupTask`'s planner interface over `GraspPlanner` for one needle geometry; keeps the last plan."""

    def __init__(self, planner: GraspPlanner, geometry: NeedleGeometry) -> None:
        self.planner = planner
        self.geometry = geometry
        self.last: GraspPlan | None = None
        self.T_rc_needle: Array | None = None

    def plan(self, T_rc_needle: Array, q_current: Array) -> GraspPlan:
        self.T_rc_needle = np.array(T_rc_needle)
        self.last = self.planner.plan(T_rc_needle, self.geometry, q_current)
        return self.last


# ------------------------------------------------------------------------------------------ one trial


def _fmt(x: float | None) -> str:
    """A measured number for humans: 2 decimals, or 'n/a' when the trial did not produce it."""
    return "n/a" if x is None else f"{x:.2f}"


def run_trial(world: SimWorld, cal: Calibration, planner: GraspPlanner, model: NeedleModel,
              est_config: EstimationConfig, cfg: TrialConfig, index: int, controller_name: str,
              video_path: Path | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """One pick-up trial from a reset world; returns the JSON record and the arrays for the picture.

    With `video_path`, the left view of every kept frame, with the estimate, the plan and the state drawn
    on it, goes to that GIF (`experiments.video`).

    Everything random in the trial is drawn from ``(cfg.seed, index)`` (the needle's start pose, the
    assistant's wander, the camera's faults), never from the trials run before it in this world, and
    never from the controller: both controllers of the ablation see the same needle path.
    """
    wall0 = time.perf_counter()
    world.reset(episode_seed=cfg.seed * 100_003 + index)
    gt = world.ground_truth
    psm = PSM(world.params)
    T_rc_ee = cal.T_rc_ws @ cal.T_ws_ee
    pipeline = NeedlePipeline(cal.rig, model, est_config, T_rc_ee=T_rc_ee)
    recorder = ServoRecorder(make_controller(controller_name, cfg.servo, psm))  # type: ignore[arg-type]
    stream = CommandStream(world.period)
    adapter = GraspAdapter(planner, NeedleGeometry(model.radius, model.arc_span, model.end_angles[0]))
    task = PickupTask(psm, recorder, adapter, cal.T_rc_ws, cal.T_ws_ee, cfg.task,  # type: ignore[arg-type]
                      marker_points_needle=model.marker_points)
    hold = HoldMonitor(gt)
    arm, camera = world.arm, world.camera
    jaw_length = world.params.jaw.length

    rng = np.random.default_rng([cfg.seed, index])
    T_start = start_pose(gt.T_world_needle(), gt.T_world_ws[:3, :3], cfg.assistant, rng)
    assistant = AssistantScript(world.grasper, cfg.assistant, T_start, int(rng.integers(2**31)))
    assistant.start(world.time)
    video = TrialVideo(video_path, fps=camera.rate) if video_path is not None else None

    task.start(world.time, arm.measured_js().position, float(arm.jaw.measured_js().position[0]))
    estimate: NeedleEstimate | None = None
    last_index = -1
    est_log: list[tuple[float, float, float, str, bool]] = []  # t, pos err mm, angle err deg, status, still
    traj_t, tip_ws, needle_ws, tip_cmd_ws = [], [], [], []
    T_ws_world = inverse(gt.T_world_ws)
    grasp_frame: Any = None
    grasp_tip_error: Array | None = None
    placement_closed = None
    hold_result = None
    released_at: float | None = None
    needle_before_lift: Array | None = None
    true_rise: Array | None = None
    est_at_plan: dict[str, float] | None = None
    end_reason = ""
    n_ticks = 0
    prev_state = task.state
    exc_text: str | None = None
    try:
        while True:
            t = world.time
            if released_at is None:
                assistant.update(t)
            recorder.now = t
            frame = camera.latest()
            if frame is not None and frame.index != last_index:
                last_index = frame.index
                estimate = pipeline.process(frame.left, frame.right, frame.t)
                T_rc_needle_true = inverse(gt.T_world_rc()) @ gt.T_world_needle()
                if estimate.T_rc_needle is not None:
                    dp = float(np.linalg.norm(estimate.T_rc_needle[:3, 3] - T_rc_needle_true[:3, 3]) * 1e3)
                    dz = math.degrees(math.acos(max(-1.0, min(1.0, float(
                        estimate.T_rc_needle[:3, 2] @ T_rc_needle_true[:3, 2])))))
                else:
                    dp = dz = math.nan
                est_log.append((frame.t, dp, dz, estimate.status.value, estimate.still))
                if video is not None:
                    plan_now = adapter.last
                    T_ee_grasp = None if plan_now is None else inverse(T_rc_ee) @ plan_now.T_rc_grasp
                    video.add(frame.left, frame.t, task.state.value, overlay_from_estimate(
                        estimate, model, cal.rig.left, T_ee_grasp,
                        (f"{controller_name.upper()} trial {index}",)))
                if task.state is TaskState.CLOSE and grasp_frame is None:
                    grasp_frame = frame.left
            out = task.step(t, estimate)
            state = task.state
            if state is not prev_state:
                if state is TaskState.PREGRASP and adapter.T_rc_needle is not None:
                    T_true = inverse(gt.T_world_rc()) @ gt.T_world_needle()
                    est_at_plan = {
                        "position_error_mm": float(np.linalg.norm(adapter.T_rc_needle[:3, 3] - T_true[:3, 3]) * 1e3),
                        "rotation_error_deg": rotation_angle_deg(adapter.T_rc_needle[:3, :3].T @ T_true[:3, :3]),
                    }
                if state is TaskState.CLOSE and adapter.last is not None:
                    # Tool-tip error at the grasp pose: true tip vs the planned grasp on the TRUE needle.
                    T_goal_world = gt.T_world_needle() @ adapter.last.T_needle_grasp
                    grasp_tip_error = (T_ws_world @ np.append(gt.T_world_tip()[:3, 3], 1.0))[:3] - (
                        T_ws_world @ np.append(T_goal_world[:3, 3], 1.0))[:3]
                if state is TaskState.VERIFY:
                    placement_closed = grasp_placement(gt, jaw_length)
                    world.grasper.release(t)  # the assistant lets go: the lift tests the PSM's grasp
                    released_at = t
                    hold.start()
                    needle_before_lift = (T_ws_world @ gt.T_world_needle())[:3, 3]
                if prev_state is TaskState.VERIFY:
                    hold_result = hold.result()
                    if needle_before_lift is not None:
                        true_rise = (T_ws_world @ gt.T_world_needle())[:3, 3] - needle_before_lift
                prev_state = state
            if state is TaskState.VERIFY:
                hold.update()
            if state in TERMINAL:
                end_reason = task.transitions[-1].reason
                break
            if t >= cfg.time_budget_s:
                end_reason = f"trial time budget of {cfg.time_budget_s:g} s spent in state {state.value}"
                break
            arm.servo_jp(out.q)
            stream.append(out.q)
            arm.jaw.servo_jp(out.jaw)
            world.tick()
            n_ticks += 1
            if n_ticks % LOG_EVERY_TICKS == 0:
                traj_t.append(world.time)
                tip_ws.append((T_ws_world @ np.append(gt.T_world_tip()[:3, 3], 1.0))[:3])
                needle_ws.append((T_ws_world @ np.append(gt.T_world_needle()[:3, 3], 1.0))[:3])
                tip_cmd_ws.append((inverse(cal.T_rc_ws) @ np.append(psm.fk(out.q)[:3, 3], 1.0))[:3])
    except Exception as exc:  # a bad trial is recorded with its error, the run goes on (issue 7)
        exc_text = f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
        end_reason = f"exception: {type(exc).__name__}: {exc}"

    video_info = video.close() if video is not None else None
    if released_at is not None and hold_result is None:
        hold_result = hold.result()
    held = bool(hold_result is not None and hold_result.held)
    placement_end = grasp_placement(gt, jaw_length)
    # Scored where the jaws closed (the grasp attempt: the paper's miss/fail distances are the tip's at the
    # attempt); a trial that never closed the jaws is scored where it ended.
    placement = placement_closed if placement_closed is not None else placement_end
    sc = cfg.scoring
    outcome = classify(held, placement, sc.desired_fraction_from_tip, sc.fraction_tolerance)
    transitions = [(tr.t, tr.source.value, tr.target.value, tr.reason) for tr in task.transitions]
    t_end = world.time
    errs = [e for e in est_log if not math.isnan(e[1])]
    plan = adapter.last
    record: dict[str, Any] = {
        "trial": index,
        "outcome": outcome.value,
        "held": held,
        "final_state": task.state.value,
        "task_completed": task.state is TaskState.DONE,
        # The needle's TRUE motion in ws over VERIFY (the task's own check uses the estimate): 10 mm up
        # along z if it followed the lift.
        "true_needle_rise_ws_mm": None if true_rise is None else (true_rise * 1e3).tolist(),
        "end_reason": end_reason,
        "verify_measure": task.verify_measure or None,
        "task_time_s": task_time(transitions),
        "sim_time_s": t_end,
        "wall_time_s": time.perf_counter() - wall0,
        "controller": controller_name,
        "tip_error_mm": None if grasp_tip_error is None else float(np.linalg.norm(grasp_tip_error) * 1e3),
        "tip_error_ws_mm": None if grasp_tip_error is None else (grasp_tip_error * 1e3).tolist(),
        "jaws_to_wire_mm_at_close": None if placement_closed is None else placement_closed.jaws_to_wire * 1e3,
        "jaws_to_wire_mm_at_end": placement_end.jaws_to_wire * 1e3,
        "grasp_arc_fraction_from_tip": None if placement_closed is None else placement_closed.arc_fraction_from_tip,
        "grasp_jaw_plane_angle_deg": None if placement_closed is None else placement_closed.jaw_plane_angle_deg,
        "grasp_depth_in_jaws_mm": None if placement_closed is None else placement_closed.depth_in_jaws * 1e3,
        "assistant_released_at_s": released_at,
        "hold": None if hold_result is None else dataclasses.asdict(hold_result),
        "estimation_error_at_plan": est_at_plan,
        "estimation_error_tracking": {
            "frames": len(est_log), "frames_with_pose": len(errs),
            "position_mm": stats([e[1] for e in errs]), "normal_deg": stats([e[2] for e in errs]),
        },
        "estimator_counters": dataclasses.asdict(pipeline.counters),
        "state_durations_s": state_durations(transitions, t_end),
        "transitions": transitions,
        "plan": None if plan is None else {
            "solver": plan.solver.value, "status": plan.status.value, "s": plan.params.s,
            "jaw_plane_angle_deg": math.degrees(plan.jaw_plane_angle), "solve_time_s": plan.solve_time},
        "servo": servo_metrics(psm, recorder, stream, assistant.t_still,
                               next((tr.t for tr in task.transitions if tr.target is TaskState.CLOSE), None)),
        "needle_start_offset_mm": float(np.linalg.norm(T_start[:3, 3] - world.cfg.needle.T_world_needle[:3, 3]) * 1e3),
        "video": None if video_info is None else {"file": video_info.path.name, "frames": video_info.frames,
                                                  "frames_over_limit": video_info.frames_over_limit},
        "calibration": cal.report,
        "shortcuts": shortcuts(cfg),
        "error": exc_text,
    }
    last = camera.latest()
    arrays = {"t": np.array(traj_t), "tip_ws": np.array(tip_ws), "needle_ws": np.array(needle_ws),
              "tip_cmd_ws": np.array(tip_cmd_ws), "est_log": est_log, "frame": grasp_frame,
              "transitions": transitions, "t_end": t_end,
              "last_frame": None if last is None else last.left}
    return record, arrays


def shortcuts(cfg: TrialConfig) -> list[str]:
    out = []
    if cfg.calibration.registration == "ground_truth":
        out.append("T_rc_ws = TRUE value from the simulator (no touch registration)")
    return out


# ------------------------------------------------------------------------------------------ picture


def plot_trial(path: Path, record: dict[str, Any], arrays: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(13, 9))
    ax = axes[0, 0]
    img = arrays["frame"] if arrays["frame"] is not None else arrays["last_frame"]
    if img is not None:
        ax.imshow(img)
    ax.set_title(f"left endoscope view {'at the grasp (CLOSE)' if arrays['frame'] is not None else '(last frame)'}")
    ax.axis("off")

    ax = axes[0, 1]
    t = arrays["t"]
    if len(t):
        for k, name in enumerate("xyz"):
            ax.plot(t, arrays["tip_ws"][:, k] * 1e3, c=f"C{k}", label=f"tip {name} (true)")
            ax.plot(t, arrays["needle_ws"][:, k] * 1e3, c=f"C{k}", ls="--", label=f"needle centre {name} (true)")
    ax.set(xlabel="sim time [s]", ylabel="ws position [mm]", title="tool tip and needle (ground truth)")
    ax.legend(fontsize=7, ncol=2)

    ax = axes[1, 0]
    est = arrays["est_log"]
    if est:
        te = np.array([e[0] for e in est])
        ax.plot(te, [e[1] for e in est], label="centre error [mm]")
        ax.plot(te, [e[2] for e in est], label="normal error [deg]")
        still = np.array([e[4] for e in est])
        if still.any():
            ax.fill_between(te, 0, 1, where=still, transform=ax.get_xaxis_transform(), alpha=0.15, color="g",
                            label="still flag")
    ax.set(xlabel="sim time [s]", ylabel="error", title="needle estimate vs ground truth (rc frame)")
    ax.legend(fontsize=8)

    ax = axes[1, 1]
    tr = arrays["transitions"]
    states = [s.value for s in TaskState]
    for k, (t0, _src, dst, _r) in enumerate(tr):
        t1 = tr[k + 1][0] if k + 1 < len(tr) else arrays["t_end"]
        y = states.index(dst)
        ax.broken_barh([(t0, max(t1 - t0, 0.02))], (y - 0.4, 0.8), color=f"C{y % 10}")
    ax.set_yticks(range(len(states)), states)
    ax.set(xlabel="sim time [s]", title=f"task states; outcome: {record['outcome']} ({record['end_reason'][:60]})")
    fig.suptitle(f"trial {record['trial']}: {record['outcome']}, controller {record['controller']}, "
                 f"task time {_fmt(record['task_time_s'])} s, tip error {_fmt(record['tip_error_mm'])} mm")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ------------------------------------------------------------------------------------------ run


SERVO_KEYS = ("tracking_rms_mm", "settle_time_s", "limit_violations", "clamps", "fallbacks",
              "peak_joint_speed_frac", "peak_joint_jerk_frac", "p99_joint_jerk_frac", "time_to_grasp_s")


def servo_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The ablation's servo figures over trials: mean and max of each per-trial metric, totals of the
    counts, and the solve-time percentiles (median of the per-trial medians, max of the p99s) [ms]."""
    blocks = [r["servo"] for r in records if isinstance(r.get("servo"), dict)]
    out: dict[str, Any] = {}
    for key in SERVO_KEYS:
        v = [b[key] for b in blocks if b.get(key) is not None]
        if key in ("limit_violations", "clamps", "fallbacks"):
            out[key] = int(sum(v))
        else:
            out[key] = {"mean": float(np.mean(v)) if v else None, "max": float(np.max(v)) if v else None}
    med = [b["solve_time_ms"]["median"] for b in blocks if b.get("solve_time_ms", {}).get("median") is not None]
    p99 = [b["solve_time_ms"]["p99"] for b in blocks if b.get("solve_time_ms", {}).get("p99") is not None]
    out["solve_time_ms"] = {"median": float(np.median(med)) if med else None,
                            "p99": float(np.max(p99)) if p99 else None}
    return out


def outcome_summary(records: list[dict[str, Any]], controller: str) -> dict[str, Any]:
    """The issue's summary block for one controller's trials."""
    n = len(records)
    counts = {o.value: sum(r["outcome"] == o.value for r in records) for o in GraspOutcome}
    tips = [r["tip_error_ws_mm"] for r in records if r.get("tip_error_ws_mm") is not None]
    tip_norm = [r["tip_error_mm"] for r in records if r.get("tip_error_mm") is not None]
    per_axis = {}
    for k, name in enumerate("xyz"):
        v = [abs(e[k]) for e in tips]
        per_axis[name] = {"mean": float(np.mean(v)) if v else None, "max": float(np.max(v)) if v else None}
    tt = [r["task_time_s"] for r in records if r.get("task_time_s") is not None]
    frames = sum(r.get("estimation_error_tracking", {}).get("frames", 0) for r in records)
    sim_time = sum(r.get("sim_time_s", 0.0) for r in records if r.get("estimation_error_tracking"))
    return {
        "n_trials": n,
        "n_success": counts["success"],
        "n_miss": counts["miss"],
        "n_fail": counts["fail"],
        "n_held_elsewhere": counts["held_elsewhere"],
        "n_no_grasp": counts["no_grasp"],
        "n_error": sum(r["outcome"] == "error" for r in records),
        "n_task_completed": sum(bool(r.get("task_completed")) for r in records),
        # Held by ground truth, yet the task's own (vision) check did not confirm it: false alarms of VERIFY.
        "n_held_not_verified": sum(bool(r.get("held")) and not r.get("task_completed") for r in records),
        "success_rate": counts["success"] / n if n else None,
        "tip_error_mm": {**stats(tip_norm), "per_axis": per_axis},
        "task_time_s": {"mean": float(np.mean(tt)) if tt else None, "max": float(np.max(tt)) if tt else None},
        # Estimates per second of sim time: the camera's rate minus dropped frames (the paper tracked at 8 fps).
        "tracking_fps": frames / sim_time if sim_time > 0 else None,
        "wall_time_s": {"mean": float(np.mean([r.get("wall_time_s", 0.0) for r in records])) if n else None},
        "controller": controller,
        "servo": servo_summary(records),
    }


def controllers_of(cfg: TrialConfig) -> tuple[str, ...]:
    return ("mpc", "dls") if cfg.controller == "both" else (cfg.controller,)


def summarise(records: list[dict[str, Any]], cfg: TrialConfig) -> dict[str, Any]:
    """summary.json from the trial records alone (the `report` command rebuilds it the same way)."""
    records = sorted(records, key=lambda r: (r["trial"], r.get("controller", "")))
    names = controllers_of(cfg)
    blocks = {c: outcome_summary([r for r in records if r.get("controller") == c], c) for c in names}
    cal = next((r["calibration"] for r in records if isinstance(r.get("calibration"), dict)), {})
    head = blocks[names[0]] if len(names) == 1 else {"n_trials": len(records), "controller": "both"}
    summary: dict[str, Any] = {**head}
    if len(names) > 1:
        summary["controllers"] = blocks
    summary["calibration"] = {k: v for k, v in cal.items() if isinstance(v, int | float | str)}
    summary["shortcuts"] = shortcuts(cfg)
    return summary


# ------------------------------------------------------------------------------------------ workers


@dataclass(frozen=True)
class PickupWorkerSpec:
    """What a worker process builds once (its own simulator) to run pick-up trials (picklable)."""

    cfg: TrialConfig
    sim_cfg: SimConfig
    cal: Calibration
    out: Path

    def build(self) -> PickupWorker:
        return PickupWorker(self.cfg, self.sim_cfg, self.cal, self.out)


class PickupWorker:
    """A simulator, grasp planner and estimator settings, reused trial after trial (reset each time)."""

    def __init__(self, cfg: TrialConfig, sim_cfg: SimConfig, cal: Calibration, out: Path,
                 world: SimWorld | None = None) -> None:
        self.cfg, self.cal, self.out = cfg, cal, out
        self.model = NeedleModel.from_yaml()
        est_config = EstimationConfig.from_yaml()
        # The simulator hands RGB images (sim_bridge.interfaces.StereoFrame); estimation.yaml assumes BGR.
        self.est_config = dataclasses.replace(
            est_config, detector=dataclasses.replace(est_config.detector, colour_order="rgb"))
        self._own_world = world is None
        self.world = world if world is not None else SimWorld(sim_cfg)
        self.planner = GraspPlanner.from_config()

    def run(self, key: tuple[int, str]) -> dict[str, Any]:
        index, controller = key
        suffix = "" if self.cfg.controller != "both" else f"_{controller}"
        video = self.out / f"trial_{index:03d}{suffix}.gif" if index < self.cfg.video_trials else None
        record, arrays = run_trial(self.world, self.cal, self.planner, self.model, self.est_config, self.cfg,
                                   index, controller, video)
        if self.cfg.picture:
            plot_trial(self.out / f"trial_{index:03d}{suffix}.png", record, arrays)
        return record

    def close(self) -> None:
        if self._own_world:
            self.world.close()


def base_record(key: tuple[int, str]) -> dict[str, Any]:
    """The identifying fields of a trial's record (for a trial that raised before making its own)."""
    return {"trial": key[0], "controller": key[1], "held": False, "task_completed": False}


def record_key(record: dict[str, Any]) -> tuple[int, str]:
    return int(record["trial"]), str(record.get("controller", ""))


def _describe(record: dict[str, Any]) -> str:
    return (f"trial {record['trial']} {record.get('controller', '')}: {record['outcome']}, "
            f"state {record.get('final_state', 'n/a')}, task time {_fmt(record.get('task_time_s'))} s, "
            f"tip error {_fmt(record.get('tip_error_mm'))} mm, wall {_fmt(record.get('wall_time_s'))} s"
            f" ({str(record.get('end_reason', ''))[:70]})")


def prepare_sim(cfg: TrialConfig) -> SimConfig:
    """The sim config of `cfg`, checked against the estimator's needle and the servo's control rate."""
    sim_cfg = sim_config_for(NeedleModel.from_yaml(), cfg.sim_config)
    if not math.isclose(cfg.servo.control_rate_hz, sim_cfg.physics.control_rate):
        raise ConfigError("servo.control_rate_hz", cfg.servo.control_rate_hz,
                          f"the simulator's control rate ({sim_cfg.physics.control_rate:g} Hz, {cfg.sim_config})")
    return sim_cfg


def run(cfg: TrialConfig, out: Path, options: RunOptions) -> dict[str, Any]:
    """The `pickup_trial` job: `cfg.trials` trials (per controller) in the simulator of `cfg.sim_config`."""
    return run_on(cfg, prepare_sim(cfg), out, options)


def run_on(cfg: TrialConfig, sim_cfg: SimConfig, out: Path, options: RunOptions,
           perturb: Callable[[Calibration], Calibration] | None = None) -> dict[str, Any]:
    """The trials of `cfg` in the simulator `sim_cfg` (checked with `prepare_sim`'s rules by the caller);
    `perturb`, if given, alters the calibration the pipeline uses (the robustness sweep's calibration
    error), never the simulator."""
    log = TrialLog(out, options.resume, key=record_key)
    write_config(out, as_dict(cfg))
    keys = [(i, c) for i in range(cfg.trials) for c in controllers_of(cfg) if (i, c) not in log.done]
    progress = Progress(cfg.trials * len(controllers_of(cfg)), len(log.records), _describe)
    if keys:
        # Calibrate once, in this process; every worker uses the same calibration (as one would on the robot).
        with SimWorld(sim_cfg) as world:
            cal = calibrate(world, cfg.calibration, cfg.seed)
            if perturb is not None:
                cal = perturb(cal)
            print("calibration: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                              for k, v in cal.report.items()), flush=True)
            spec = PickupWorkerSpec(cfg, sim_cfg, cal, out)
            local = (PickupWorker(cfg, sim_cfg, cal, out, world)
                     if options.workers == 1 and options.backend == "local" else None)
            if local is None:
                world.close()  # the workers build their own
            execute(spec, keys, base_record, log, options, progress, local_worker=local)
    summary = summarise(log.records, cfg)
    write_json(out / SUMMARY_FILE, summary)
    env = environment()
    write_json(out / ENVIRONMENT_FILE, env)
    write_report(out, summary, log.records, as_dict(cfg), load_paper_reference(), env)
    return printable(summary)
