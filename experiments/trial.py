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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

import sim_bridge  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from estimation.calibration import ChessboardSpec, calibrate_extrinsics, calibrate_stereo, find_corners
from estimation.camera import StereoRig as EstimatedRig
from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from estimation.registration import register_points
from estimation.state import NeedleEstimate
from experiments.config import as_dict
from experiments.results import CONFIG_FILE, SUMMARY_FILE, TrialLog, write_json
from planner.errors import ConfigError, Unreachable
from planner.frames import inverse, transform
from planner.grasp_params import NeedleGeometry
from planner.grasp_plan import GraspPlan, GraspPlanner
from planner.ik import analytic_ik
from planner.kinematics import PSM
from servo import make_controller
from servo.config import ServoConfig
from servo.task import TERMINAL, PickupTask, TaskConfig, TaskState
from sim_bridge.calibration_scene import BoardKind, CalibrationSession
from sim_bridge.config import SimConfig, load_sim_config
from sim_bridge.grasp_eval import GraspOutcome, HoldMonitor, classify, grasp_placement
from sim_bridge.world import SimWorld

Array = NDArray[np.float64]

# Log the true tip and needle every this many control ticks: 50 Hz at 500 Hz, enough for the plots.
LOG_EVERY_TICKS = 10
# Moves of the scripted operator onto each corner: the first aims by IK, the next correct the servo's
# steady-state error seen on the true tip (a human adjusts by eye until the tip sits on the corner).
TOUCH_PASSES = 3


# ------------------------------------------------------------------------------------------ config


@dataclass(frozen=True)
class CalibrationConfig:
    # Views of the 3 mm stereo board: Zhang needs >= 3; 12 views at random tilts give a sub-0.1 px fit
    # in the sim and take ~2 s to render and detect.
    stereo_views: int = field(default=12, metadata={"range": (3, 100)})
    # How T_rc_ws is found: "touch" = the paper's board corners touched with the tool tip and registered;
    # "ground_truth" = a SHORTCUT (the true T_rc_ws), reported loudly in the results.
    registration: Literal["touch", "ground_truth"] = "touch"
    # The paper touches 10 corners.
    touch_points: int = field(default=10, metadata={"range": (3, 50)})
    # The operator rests the tool this far above each corner [m] along ws z, so the jaws do not press
    # on the board (a contact would bend the reading); the recorded point is corrected by it.
    touch_hover_m: float = field(default=0.001, metadata={"range": (0.0, 0.01)})
    # Settling time after each move before the tip is read [s]: ~5 servo time constants (20 Hz servos).
    touch_settle_s: float = field(default=0.3, metadata={"range": (0.0, 5.0)})


@dataclass(frozen=True)
class AssistantConfig:
    # The assistant moves the needle about its start pose (the paper's operator), then holds it still.
    wander_s: float = field(default=2.0, metadata={"range": (0.0, 60.0)})
    # 3 mm and 3 deg at up to 0.3 Hz: a slow hand, within the estimator's constant-velocity model.
    wander_amplitude_m: float = field(default=0.003, metadata={"range": (0.0, 0.03)})
    wander_angle_rad: float = field(default=0.05, metadata={"range": (0.0, 0.5)})
    wander_max_frequency_hz: float = field(default=0.3, metadata={"range": (0.0, 5.0)})


@dataclass(frozen=True)
class ScoringConfig:
    # The desired grasp: the paper's 2/3 of the needle from the tip (configs/grasp.yaml prior s_mean).
    desired_fraction_from_tip: float = field(default=2.0 / 3.0, metadata={"range": (0.0, 1.0)})
    # Held within 2 prior standard deviations (s_std 0.05) of it counts as the desired place.
    fraction_tolerance: float = field(default=0.1, metadata={"range": (0.0, 1.0)})


@dataclass(frozen=True)
class TrialConfig:
    job: Literal["pickup_trial"]
    seed: int = field(default=0, metadata={"range": (0, 2**31 - 1)})
    trials: int = field(default=1, metadata={"range": (1, 10_000)})
    sim_config: str = "sim_default.yaml"
    controller: Literal["mpc", "dls"] = "mpc"
    # A trial ends after this much sim time whatever the state [s]; the paper's task took 8 s.
    time_budget_s: float = field(default=40.0, metadata={"range": (1.0, 600.0)})
    picture: bool = True
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    assistant: AssistantConfig = field(default_factory=AssistantConfig)
    scoring: ScoringConfig = field(default_factory=ScoringConfig)
    servo: ServoConfig = field(default_factory=lambda: ServoConfig(control_rate_hz=500.0))
    task: TaskConfig = field(default_factory=TaskConfig)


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
    return cfg


def rotation_angle_deg(R: Array) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, 0.5 * (float(np.trace(R)) - 1.0)))))


def reorder_board_corners(corners: Array, cols: int, rows: int, origin_px: Array, next_px: Array) -> Array:
    """`corners` (cols*rows, 2) in the one of their four row/column orders whose first corner is nearest
    `origin_px` and second nearest `next_px` (the human points at the board's origin corner and the next
    corner along x: a chessboard with an even number of squares each way looks the same turned or flipped,
    so the detector alone cannot tell where its origin is)."""
    grid = corners.reshape(rows, cols, 2)
    best, best_d = corners, math.inf
    for g in (grid, grid[::-1], grid[:, ::-1], grid[::-1, ::-1]):
        flat = g.reshape(-1, 2)
        d = float(np.linalg.norm(flat[0] - origin_px) + np.linalg.norm(flat[1] - next_px))
        if d < best_d:
            best, best_d = flat, d
    return best


def stats(values: list[float]) -> dict[str, float | None]:
    """Mean, median and max of `values`; None for each when there are none (JSON has no NaN)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"mean": None, "median": None, "max": None}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "max": float(v.max())}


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


@dataclass
class Calibration:
    rig: EstimatedRig
    T_ws_ee: Array
    T_rc_ws: Array
    report: dict[str, Any]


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


def calibrate(world: SimWorld, cfg: CalibrationConfig, seed: int) -> Calibration:
    """Stereo and extrinsic calibration from rendered boards, then T_rc_ws; leaves the world reset."""
    gt = world.ground_truth
    session = CalibrationSession(world)
    try:
        s = session.spec(BoardKind.STEREO)
        board = ChessboardSpec(*s.inner_corners, s.square)
        left, right = [], []
        for T in session.random_stereo_poses(cfg.stereo_views, seed=seed):
            f = session.capture(BoardKind.STEREO, T)
            cl, cr = find_corners(f.left, board), find_corners(f.right, board)
            if cl is not None and cr is not None:
                left.append(cl)
                right.append(cr)
        stereo = calibrate_stereo(left, right, board, (world.cfg.camera.width, world.cfg.camera.height))
        rig = stereo.rig

        e = session.spec(BoardKind.EXTRINSIC)
        eboard = ChessboardSpec(*e.inner_corners, e.square)
        T_world_board = session.extrinsic_board_on_floor()  # the layout: where the board was laid on /ws
        f = session.capture(BoardKind.EXTRINSIC, T_world_board)
        corners = find_corners(f.left, eboard)
        if corners is None:
            raise ConfigError("calibration.extrinsic_board", None, "a board the corner detector finds")
        labels = session.true_corner_pixels(BoardKind.EXTRINSIC, "left")  # the human labels the origin
        corners = reorder_board_corners(corners, eboard.cols, eboard.rows, labels[0], labels[1])
        ext = calibrate_extrinsics(corners, eboard, rig.left)
        T_ws_board = inverse(world.cfg.workspace.T_world_ws) @ T_world_board
        T_ws_ee = T_ws_board @ ext.T_ws_ee  # the board's frame, placed in ws by the layout
    finally:
        session.close()  # parks the boards, resets the world (needle back in the assistant's hand)

    T_ws_ee_true = inverse(gt.T_world_ws) @ gt.rig.T_world_left
    report: dict[str, Any] = {
        "stereo_views_used": len(left),
        "stereo_rms_px": stereo.rms,
        "extrinsic_rms_px": ext.rms,
        "T_ws_ee_position_error_mm": float(np.linalg.norm(T_ws_ee[:3, 3] - T_ws_ee_true[:3, 3]) * 1e3),
        "T_ws_ee_rotation_error_deg": rotation_angle_deg(T_ws_ee[:3, :3].T @ T_ws_ee_true[:3, :3]),
        "baseline_mm": rig.baseline * 1e3,
    }
    if cfg.registration == "ground_truth":
        T_rc_ws = gt.T_rc_ws()
        report["T_rc_ws_source"] = "SHORTCUT: true T_rc_ws from the simulator (no touch registration)"
    else:
        T_rc_ws, reg = touch_registration(world, cfg, seed)
        report.update(reg)
        report["T_rc_ws_source"] = "touch registration (nominal FK of measured joints)"
    T_true = gt.T_rc_ws()
    report["T_rc_ws_position_error_mm"] = float(np.linalg.norm(T_rc_ws[:3, 3] - T_true[:3, 3]) * 1e3)
    report["T_rc_ws_rotation_error_deg"] = rotation_angle_deg(T_rc_ws[:3, :3].T @ T_true[:3, :3])
    return Calibration(rig, T_ws_ee, T_rc_ws, report)


def touch_corners_ws(world: SimWorld, n: int, seed: int) -> Array:
    """`n` corners of the /ws floor's 10 mm grid near the needle (in reach, spread over a 40 mm patch)."""
    sq = world.cfg.workspace.square
    T_ws_needle = inverse(world.cfg.workspace.T_world_ws) @ world.cfg.needle.T_world_needle
    c = np.round(T_ws_needle[:2, 3] / sq)
    rng = np.random.default_rng(seed)
    # Candidate corners within +-2 squares of the grid corner under the needle: a 40 mm patch, the
    # paper's spread of touched corners across the workspace in front of the camera.
    cand = np.array([[c[0] + i, c[1] + j] for i in range(-2, 3) for j in range(-2, 3)]) * sq
    pick = rng.choice(len(cand), size=min(n, len(cand)), replace=False)
    return np.c_[cand[pick], np.zeros(len(pick))]


def touch_registration(world: SimWorld, cfg: CalibrationConfig, seed: int) -> tuple[Array, dict[str, Any]]:
    """The paper's T_rc_ws: the operator puts the tool tip on board corners; the pipeline records each
    corner's ws coordinates (from the board) and the tip in rc from NOMINAL FK of the MEASURED joints.

    The scripted operator (the human) uses ground truth to decide where to move (true T_world_rc and the
    tip's true pose), nothing else: the recorded point is what the robot reports."""
    gt = world.ground_truth
    psm = PSM(world.params)
    arm = world.arm
    corners_ws = touch_corners_ws(world, cfg.touch_points, seed)
    hover = np.array([0.0, 0.0, cfg.touch_hover_m])
    # The touching point is the end of the closed jaws, `jaw_length` along tip z from the tip frame's
    # origin (the jaw hinge; the jaws extend along +z): the hinge itself cannot reach the board.
    jaw_end = np.array([0.0, 0.0, world.params.jaw.length, 1.0])
    R_tip = psm.fk(psm.q_home)[:3, :3]  # the home orientation: the jaws point down toward the floor
    arm.jaw.move_jp(0.0)  # jaws closed (blades together), as one touches with a closed needle driver
    recorded_rc, used_ws = [], []
    for p_ws in corners_ws:
        # The operator's aim: the jaw end on the true corner (plus hover), in the true rc frame.
        p_world = gt.T_world_ws @ np.append(p_ws + hover, 1.0)
        p_rc_true = (inverse(gt.T_world_rc()) @ p_world)[:3]
        p_hinge = p_rc_true - world.params.jaw.length * R_tip[:, 2]
        try:
            q_goal = analytic_ik(psm, transform(R_tip, p_hinge), q_ref=arm.measured_js().position)
        except Unreachable:
            continue
        # The human corrects by eye until the jaw end sits on the corner: passes on the TRUE jaw end.
        for _ in range(TOUCH_PASSES):
            arm.move_jp(q_goal)
            while arm.is_busy():
                world.tick()
            world.run_for(cfg.touch_settle_s)
            err = p_rc_true - (gt.T_rc_tip() @ jaw_end)[:3]
            q_goal = analytic_ik(psm, transform(R_tip, psm.fk(q_goal)[:3, 3] + err), q_ref=q_goal)
        # What the pipeline records: NOMINAL FK of the MEASURED joints (what the dVRK reports).
        recorded_rc.append((arm.measured_cp().T_rc_tip @ jaw_end)[:3])
        used_ws.append(p_ws + hover)
    arm.move_jp(psm.q_home)
    while arm.is_busy():
        world.tick()
    if len(used_ws) < 3:
        raise ConfigError("calibration.touch_points", len(used_ws), ">= 3 reachable board corners")
    reg = register_points(np.array(used_ws), np.array(recorded_rc))
    world.reset()
    return reg.T_b_a, {"touch_points_used": len(used_ws), "registration_rms_mm": reg.rms * 1e3,
                       "registration_max_mm": reg.max * 1e3}


# ------------------------------------------------------------------------------------------ one trial


def _fmt(x: float | None) -> str:
    """A measured number for humans: 2 decimals, or 'n/a' when the trial did not produce it."""
    return "n/a" if x is None else f"{x:.2f}"


def run_trial(world: SimWorld, cal: Calibration, planner: GraspPlanner, model: NeedleModel,
              est_config: EstimationConfig, cfg: TrialConfig, index: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """One pick-up trial from a reset world; returns the JSON record and the arrays for the picture."""
    wall0 = time.perf_counter()
    world.reset()
    gt = world.ground_truth
    psm = PSM(world.params)
    T_rc_ee = cal.T_rc_ws @ cal.T_ws_ee
    pipeline = NeedlePipeline(cal.rig, model, est_config, T_rc_ee=T_rc_ee)
    controller = make_controller(cfg.controller, cfg.servo, psm)
    adapter = GraspAdapter(planner, NeedleGeometry(model.radius, model.arc_span, model.end_angles[0]))
    task = PickupTask(psm, controller, adapter, cal.T_rc_ws, cal.T_ws_ee, cfg.task)
    hold = HoldMonitor(gt)
    arm, camera = world.arm, world.camera
    jaw_length = world.params.jaw.length

    a = cfg.assistant
    rng = np.random.default_rng([cfg.seed, index])
    if a.wander_s > 0.0:
        world.grasper.wander(world.time, a.wander_amplitude_m, a.wander_angle_rad, a.wander_max_frequency_hz,
                             int(rng.integers(2**31)))
    stilled = a.wander_s <= 0.0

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
            if not stilled and t >= a.wander_s:
                world.grasper.hold_still()
                stilled = True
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
        "task_time_s": task_time(transitions),
        "sim_time_s": t_end,
        "wall_time_s": time.perf_counter() - wall0,
        "controller": cfg.controller,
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


def summarise(records: list[dict[str, Any]], cfg: TrialConfig) -> dict[str, Any]:
    n = len(records)
    counts = {o.value: sum(r["outcome"] == o.value for r in records) for o in GraspOutcome}
    tips = [r["tip_error_ws_mm"] for r in records if r.get("tip_error_ws_mm") is not None]
    tip_norm = [r["tip_error_mm"] for r in records if r.get("tip_error_mm") is not None]
    per_axis = {}
    for k, name in enumerate("xyz"):
        v = [abs(e[k]) for e in tips]
        per_axis[name] = {"mean": float(np.mean(v)) if v else None, "max": float(np.max(v)) if v else None}
    tt = [r["task_time_s"] for r in records if r.get("task_time_s") is not None]
    cal = records[0]["calibration"] if records else {}
    return {
        "n_trials": n,
        "n_success": counts["success"],
        "n_miss": counts["miss"],
        "n_fail": counts["fail"],
        "n_held_elsewhere": counts["held_elsewhere"],
        "n_no_grasp": counts["no_grasp"],
        "n_task_completed": sum(bool(r.get("task_completed")) for r in records),
        "success_rate": counts["success"] / n if n else None,
        "tip_error_mm": {**stats(tip_norm), "per_axis": per_axis},
        "task_time_s": {"mean": float(np.mean(tt)) if tt else None, "max": float(np.max(tt)) if tt else None},
        "controller": cfg.controller,
        "calibration": {k: v for k, v in cal.items() if isinstance(v, int | float | str)},
        "shortcuts": shortcuts(cfg),
    }


def run(cfg: TrialConfig, out: Path, resume: bool) -> dict[str, Any]:
    model = NeedleModel.from_yaml()
    est_config = EstimationConfig.from_yaml()
    # The simulator hands RGB images (sim_bridge.interfaces.StereoFrame); estimation.yaml assumes BGR.
    est_config = dataclasses.replace(est_config, detector=dataclasses.replace(est_config.detector, colour_order="rgb"))
    sim_cfg = sim_config_for(model, cfg.sim_config)
    if not math.isclose(cfg.servo.control_rate_hz, sim_cfg.physics.control_rate):
        raise ConfigError("servo.control_rate_hz", cfg.servo.control_rate_hz,
                          f"the simulator's control rate ({sim_cfg.physics.control_rate:g} Hz, {cfg.sim_config})")
    log = TrialLog(out, resume)
    write_json(out / CONFIG_FILE, as_dict(cfg))
    todo = [i for i in range(cfg.trials) if i not in log.done]
    if todo:
        planner = GraspPlanner.from_config()
        with SimWorld(sim_cfg) as world:
            cal = calibrate(world, cfg.calibration, cfg.seed)
            print("calibration: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                              for k, v in cal.report.items()), flush=True)
            for i in todo:
                record, arrays = run_trial(world, cal, planner, model, est_config, cfg, i)
                log.append(record)
                if cfg.picture:
                    plot_trial(out / f"trial_{i:03d}.png", record, arrays)
                print(f"trial {i + 1:3d}/{cfg.trials}  {record['outcome']:14s} state {record['final_state']:8s} "
                      f"task time {_fmt(record['task_time_s'])} s  tip error {_fmt(record['tip_error_mm'])} mm  "
                      f"({record['end_reason']})  wall {record['wall_time_s']:.1f} s", flush=True)
    summary = summarise(log.records, cfg)
    write_json(out / SUMMARY_FILE, summary)
    return printable(summary)


def printable(summary: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """The summary for the command line's table: each nested block flattened to a dict of its numbers
    (keys joined with dots), text and lists kept as they are."""
    out: dict[str, Any] = {}
    for key, value in summary.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            numbers = {k: v for k, v in value.items() if isinstance(v, int | float) and not isinstance(v, bool)}
            if numbers:
                out[name] = numbers
            rest = {k: v for k, v in value.items() if k not in numbers}
            out.update(printable(rest, f"{name}."))
        else:
            out[name] = value
    return out
