"""The paper's §IV-B calibration accuracy in the simulator: stereo rig, ``T_ws_ee``, ``T_rc_ws`` and the plane scan.

1. Stereo calibration from rendered 3 mm boards and ``T_ws_ee`` from the extrinsic board on the /ws floor:
   `experiments.calibration.calibrate` (the pick-up trial's own calibration), scored here against the TRUE camera
   (RMS, intrinsics, baseline).
2. ``T_ws_ee`` over board points (paper: 0.88 mm over 20 points): the extrinsic board is laid again at a
   different, held-out place on the floor; its corners are detected in the left image and mapped into /ws
   through the estimated ``T_ws_ee``, either by back-projecting each left-image ray onto the board's known
   plane (the paper's "detected into the left frame", default) or by triangulating left and right corners
   with the calibrated rig; the error is the distance to the corners' true /ws positions (the layout).
3. ``T_rc_ws`` (paper: about 1 mm): board corners touched with the closed jaws' end by the scripted operator
   (who sees the true tip, as a human does), recorded as NOMINAL FK of the MEASURED joints, registered on
   `touch_points` corners; the error is |p_ws - T_rc_ws^-1 p_rc| on the fitting corners and on
   `heldout_points` further touched corners that the fit never saw.
4. The plane scan of eq. (6) (paper: D_mean 0.94 mm, m = 500): the operator sweeps the jaws' end over a
   raster on the /ws floor at hover height, correcting by eye (an integral correction on the true tip error
   at `operator_bandwidth_hz`, as the touch passes do); the pipeline records nominal FK of the measured
   joints every control tick; `scan_points` samples, mapped into /ws by the estimated ``T_rc_ws``, are fitted
   with a plane and D_mean is their mean distance from it. The paper scans three planes; this scans the
   floor only (the walls need the jaws turned sideways, outside the home orientation used here).

Ground truth plays the humans (where to move, which corner is the board's origin) and scores; the figures
come from what the pipeline sees. The needle and grasper are parked out of reach (calibration mode).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

import sim_bridge  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from estimation.calibration import ChessboardSpec, find_corners
from estimation.camera import StereoRig as EstimatedRig
from estimation.registration import plane_scan_error, register_points
from estimation.triangulation import triangulate
from experiments.calibration import (
    TOUCH_PASSES,
    CalibrationConfig,
    calibrate,
    corner_toucher,
    reorder_board_corners,
    rotation_angle_deg,
    settle,
    touch_corners_ws,
)
from experiments.calibration_geometry import (
    backproject_to_plane,
    err_stats,
    gap_grid_report,
    homography_inliers,
    point_errors,
    polyline_at,
    raster_ws,
    subsample,
)
from experiments.config import as_dict
from experiments.environment import environment
from experiments.operator import HumanOperator, HumanOperatorConfig, OperatorError
from experiments.paper import load_paper_reference
from experiments.report import write_report
from experiments.results import SUMMARY_FILE, write_config, write_json
from experiments.runner import RunOptions
from experiments.stats import printable
from planner.errors import ConfigError, PlannerError
from planner.frames import inverse, transform
from planner.ik import analytic_ik
from planner.kinematics import PSM
from planner.schema import Float, Int, Str, config_dataclass
from sim_bridge.calibration_scene import IN_VIEW_MARGIN_PX, BoardKind
from sim_bridge.config import load_sim_config
from sim_bridge.gap_study import gap_grid, workspace_grid
from sim_bridge.world import SimWorld

Array = NDArray[np.float64]

# Candidate corners: the 5 x 5 grid corners within +-2 squares of the one under the needle
# (`touch_corners_ws`), so fitting + held-out points can be at most 25.
MAX_TOUCH_CORNERS = 25
# A detected corner more than this far from the board's homography is a mis-refined corner [px]: ten
# times the ~0.1 px RMS of the extrinsic fit here.
CORNER_OUTLIER_PX = 1.0
# Raise the jaws this far above the floor before moving to the scan's first point [m]: clear of the board.
SCAN_APPROACH_CLEARANCE_M = 0.005
# Configurations of the kinematic-gap grid over Table I's patch (`sim_bridge.gap_study`), as the feasibility
# study of docs/reality-gap.md: 400 give its mean to ~0.05 mm.
GAP_GRID_POINTS = 400


@config_dataclass
class ScanConfig:
    # The raster: a square patch [m] centred on the grid corner under the needle (the touched patch).
    patch_m: Float = Field(0.04, ge=0.005, le=0.1)
    line_spacing_m: Float = Field(0.01, ge=0.001, le=0.05)
    speed_m_s: Float = Field(0.01, ge=0.001, le=0.1)
    hover_m: Float = Field(0.001, ge=0.0, le=0.01)
    points: Int = Field(500, ge=3, le=100_000)
    operator_bandwidth_hz: Float = Field(1.0, ge=0.0, le=20.0)


@config_dataclass
class CalibrationExperimentConfig:
    job: Literal["calibration"]
    seed: Int = Field(0, ge=0, le=2**31 - 1)
    sim_config: Str = "sim_gap.yaml"
    stereo_views: Int = Field(12, ge=3, le=100)
    ws_ee_points: Int = Field(20, ge=1, le=35)  # the extrinsic board has 7 x 5 corners
    ws_ee_method: Literal["backproject", "triangulate"] = "backproject"
    # The held-out place of the extrinsic board on the floor: first inner corner [m] in ws x-y, yaw [deg].
    ws_ee_board_position_m: tuple[Float, ...] = (0.025, 0.020)
    ws_ee_board_yaw_deg: Float = Field(10.0, ge=-180.0, le=180.0)
    touch_points: Int = Field(10, ge=3, le=MAX_TOUCH_CORNERS)
    heldout_points: Int = Field(10, ge=0, le=MAX_TOUCH_CORNERS)
    touch_hover_m: Float = Field(0.001, ge=0.0, le=0.01)
    touch_settle_s: Float = Field(0.3, ge=0.0, le=5.0)
    # Who touches and scans: "scripted" (corrects on the true tip) or "human" (experiments/operator.py).
    operator: Literal["scripted", "human"] = "scripted"
    human: HumanOperatorConfig = Field(default_factory=HumanOperatorConfig)
    scan: ScanConfig = Field(default_factory=ScanConfig)


# ------------------------------------------------------------------------------------------ pure helpers


def stereo_figures(world: SimWorld, rig: EstimatedRig) -> dict[str, Any]:
    """The estimated rig against the TRUE camera (identical parallel pinholes, no distortion)."""
    true = world.ground_truth.rig
    Kt = true.intrinsics.K
    out: dict[str, Any] = {}
    for side, cam in (("left", rig.left), ("right", rig.right)):
        K = cam.K
        out[side] = {
            "fx_error_px": float(K[0, 0] - Kt[0, 0]), "fy_error_px": float(K[1, 1] - Kt[1, 1]),
            "cx_error_px": float(K[0, 2] - Kt[0, 2]), "cy_error_px": float(K[1, 2] - Kt[1, 2]),
            "f_relative_error_pct": float(100 * max(abs(K[0, 0] / Kt[0, 0] - 1), abs(K[1, 1] / Kt[1, 1] - 1))),
            "max_abs_distortion": float(np.max(np.abs(cam.dist))),
        }
    out["baseline_mm"] = rig.baseline * 1e3
    out["baseline_true_mm"] = true.baseline * 1e3
    out["baseline_error_mm"] = (rig.baseline - true.baseline) * 1e3
    # True T_er_ee: the right camera sits `baseline` along the left's +x, axes parallel.
    out["T_er_ee_rotation_error_deg"] = rotation_angle_deg(rig.T_er_ee[:3, :3])
    return out


def ws_ee_points(world: SimWorld, rig: EstimatedRig, T_ws_ee: Array, cfg: CalibrationExperimentConfig
                 ) -> dict[str, Any]:
    """Corners of the extrinsic board laid at a held-out place, detected and mapped into ws, vs the layout."""
    if len(cfg.ws_ee_board_position_m) != 2:
        raise ConfigError("ws_ee_board_position_m", list(cfg.ws_ee_board_position_m), "two numbers (x, y) [m]")
    session = world.calibration_session()
    try:
        e = session.spec(BoardKind.EXTRINSIC)
        board = ChessboardSpec(*e.inner_corners, e.square)
        T_world_board = session.extrinsic_board_on_floor(tuple(cfg.ws_ee_board_position_m),  # type: ignore[arg-type]
                                                         math.radians(cfg.ws_ee_board_yaw_deg))
        f = session.capture(BoardKind.EXTRINSIC, T_world_board)
        uv = {}
        for side, img in (("left", f.left), ("right", f.right)):
            c = find_corners(img, board)
            if c is None:
                raise ConfigError("ws_ee_board_position_m", list(cfg.ws_ee_board_position_m),
                                  f"a board place where the corner detector finds the board in the {side} image")
            labels = session.true_corner_pixels(BoardKind.EXTRINSIC, side)  # the human labels the origin
            w, h = world.cfg.camera.width, world.cfg.camera.height
            margin = float(min(labels.min(), w - 1 - labels[:, 0].max(), h - 1 - labels[:, 1].max()))
            if margin < IN_VIEW_MARGIN_PX:  # the human lays the board well inside the view
                raise ConfigError("ws_ee_board_position_m", list(cfg.ws_ee_board_position_m),
                                  f"a board place with every corner >= {IN_VIEW_MARGIN_PX} px inside the "
                                  f"{side} image (here {margin:.1f} px: corner refinement is clipped at the border)")
            uv[side] = reorder_board_corners(c, board.cols, board.rows, labels[0], labels[1])
    finally:
        session.close()
    T_ws_board = inverse(world.cfg.workspace.T_world_ws) @ T_world_board  # the layout (known)
    obj = board.object_points()
    true_ws = (T_ws_board[:3, :3] @ obj.T).T + T_ws_board[:3, 3]
    ideal_l, ideal_r = rig.left.undistort(uv["left"]), rig.right.undistort(uv["right"])
    inlier = (homography_inliers(obj[:, :2], ideal_l, CORNER_OUTLIER_PX)
              & homography_inliers(obj[:, :2], ideal_r, CORNER_OUTLIER_PX))
    pool = np.flatnonzero(inlier)
    if len(pool) < cfg.ws_ee_points:
        raise ConfigError("ws_ee_points", cfg.ws_ee_points, f"<= {len(pool)} (the corners detected consistently)")
    pick = np.sort(np.random.default_rng(cfg.seed).choice(pool, size=cfg.ws_ee_points, replace=False))
    back = backproject_to_plane(ideal_l, rig.left.K, T_ws_ee, float(T_ws_board[2, 3]))
    X_ee = triangulate(rig.P_left, rig.P_right, ideal_l, ideal_r, F=rig.fundamental)
    tri = (T_ws_ee[:3, :3] @ X_ee.T).T + T_ws_ee[:3, 3]
    e_back = np.linalg.norm(back - true_ws, axis=1)
    e_tri = np.linalg.norm(tri - true_ws, axis=1)
    return {"backproject": e_back[pick], "triangulate": e_tri[pick], "n_points": len(pick),
            "rejected_corners": np.flatnonzero(~inlier).tolist(),
            "all_corners_backproject_mm": err_stats(e_back), "all_corners_triangulate_mm": err_stats(e_tri),
            "board_T_ws": T_ws_board.tolist()}


def touch_figures(world: SimWorld, psm: PSM, cfg: CalibrationExperimentConfig) -> tuple[Array, dict[str, Any]]:
    """Touch fitting + held-out corners, register T_rc_ws on the fitting ones, score both sets."""
    n = cfg.touch_points + cfg.heldout_points
    if n > MAX_TOUCH_CORNERS:
        raise ConfigError("heldout_points", cfg.heldout_points,
                          f"<= {MAX_TOUCH_CORNERS - cfg.touch_points} (touched corners <= {MAX_TOUCH_CORNERS})")
    corners = touch_corners_ws(world, MAX_TOUCH_CORNERS, cfg.seed)  # a seeded order of the 25 candidates
    touch = corner_toucher(world, psm, cfg.operator, cfg.human, cfg.touch_hover_m, cfg.touch_settle_s, cfg.seed)
    used_ws, rec_rc, true_ws, skipped = [], [], [], []
    for p in corners:
        if len(used_ws) == n:
            break
        try:
            r, t, target = touch(p)
        except (PlannerError, OperatorError) as exc:
            skipped.append({"corner_ws_mm": (p * 1e3).tolist(), "error": f"{type(exc).__name__}: {exc}"})
            continue
        used_ws.append(target)
        rec_rc.append(r)
        true_ws.append(t)
    k = cfg.touch_points
    if len(used_ws) < k:
        raise ConfigError("touch_points", k, f"<= {len(used_ws)} reachable corners")
    P_ws, P_rc, P_true = np.array(used_ws), np.array(rec_rc), np.array(true_ws)
    reg = register_points(P_ws[:k], P_rc[:k])
    T_rc_ws = reg.T_b_a
    e_fit = point_errors(T_rc_ws, P_ws[:k], P_rc[:k])
    e_held = point_errors(T_rc_ws, P_ws[k:], P_rc[k:])
    T_true = world.ground_truth.T_rc_ws()
    # The registration against the truth over the touched patch: |T_est p - T_true p| in rc.
    patch = (T_rc_ws[:3, :3] @ P_ws.T).T + T_rc_ws[:3, 3] - ((T_true[:3, :3] @ P_ws.T).T + T_true[:3, 3])
    return T_rc_ws, {
        "fit": err_stats(e_fit), "heldout": err_stats(e_held), "n_fit": k, "n_heldout": len(e_held),
        "skipped_unreachable": skipped, "operator": cfg.operator,
        "operator_placement_error_mm": err_stats(np.linalg.norm(P_true - P_ws, axis=1)),
        "vs_true_T_rc_ws_over_patch_mm": err_stats(np.linalg.norm(patch, axis=1)),
        "T_rc_ws_rotation_error_deg": rotation_angle_deg(T_rc_ws[:3, :3].T @ T_true[:3, :3]),
    }


def plane_scan(world: SimWorld, psm: PSM, T_rc_ws: Array, cfg: CalibrationExperimentConfig) -> dict[str, Any]:
    """Raster sweep of the floor by the jaws' end; D_mean of eq. (6) on `scan.points` recorded samples."""
    sc = cfg.scan
    gt, arm = world.ground_truth, world.arm
    dt = world.period
    jaw = world.params.jaw.length
    jaw_end = np.array([0.0, 0.0, jaw, 1.0])
    R_tip = psm.fk(psm.q_home)[:3, :3]
    sq = world.cfg.workspace.square
    T_ws_needle = inverse(world.cfg.workspace.T_world_ws) @ world.cfg.needle.T_world_needle
    centre = np.round(T_ws_needle[:2, 3] / sq) * sq  # the grid corner under the needle (the touched patch)
    path = raster_ws(centre, sc.patch_m, sc.line_spacing_m)
    T_rc_ws_true = gt.T_rc_ws()  # the operator's eye: where the true floor is
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    n_ticks = math.ceil(length / sc.speed_m_s / dt)
    if cfg.operator == "human":  # pressed on the floor (z_ws = 0), sliding along the path: no correction
        points = np.array([polyline_at(path, (k + 1) * dt * sc.speed_m_s) for k in range(n_ticks)])
        person = HumanOperator(world, psm, cfg.human, cfg.seed + 1)  # + 1: not the touches' tremor again
        recorded, true_z = person.sweep(points, cfg.touch_settle_s)
        arm.move_jp(psm.q_home)
        settle(world, 0.0)
        return _scan_figures(recorded, true_z, T_rc_ws, sc, 0.0, length, dt)

    def aim_rc(xy: Array, height: float) -> Array:
        return (T_rc_ws_true @ np.array([xy[0], xy[1], height, 1.0]))[:3]

    def hinge(p_jaw_end_rc: Array) -> Array:
        return p_jaw_end_rc - jaw * R_tip[:, 2]

    # Approach: above the first vertex, then down onto it with the touch passes' corrections.
    q = analytic_ik(psm, transform(R_tip, hinge(aim_rc(path[0], sc.hover_m + SCAN_APPROACH_CLEARANCE_M))),
                    q_ref=arm.measured_js().position)
    arm.move_jp(q)
    settle(world, cfg.touch_settle_s)
    correction = np.zeros(3)  # the operator's learned offset between aim and the true jaw end [m] in rc
    for _ in range(TOUCH_PASSES):
        a = aim_rc(path[0], sc.hover_m)
        arm.move_jp(analytic_ik(psm, transform(R_tip, hinge(a) + correction), q_ref=q))
        settle(world, cfg.touch_settle_s)
        correction += a - (gt.T_rc_tip() @ jaw_end)[:3]
    gain = 2.0 * math.pi * sc.operator_bandwidth_hz * dt  # integral gain per tick for that bandwidth
    recorded, true_z = np.empty((n_ticks, 3)), np.empty(n_ticks)
    q = arm.measured_js().position
    for k in range(n_ticks):
        a = aim_rc(polyline_at(path, (k + 1) * dt * sc.speed_m_s), sc.hover_m)
        q = analytic_ik(psm, transform(R_tip, hinge(a) + correction), q_ref=q)
        arm.servo_jp(q)
        world.tick()
        tip_true = gt.T_rc_tip() @ jaw_end
        correction += gain * (a - tip_true[:3])
        recorded[k] = (arm.measured_cp().T_rc_tip @ jaw_end)[:3]
        true_z[k] = (inverse(T_rc_ws_true) @ tip_true)[2]
    arm.move_jp(psm.q_home)
    settle(world, 0.0)
    return _scan_figures(recorded, true_z, T_rc_ws, sc, sc.hover_m, length, dt)


def _scan_figures(recorded: Array, true_z: Array, T_rc_ws: Array, sc: ScanConfig, plane_z: float, length: float,
                  dt: float) -> dict[str, Any]:
    """D_mean of eq. (6) on `sc.points` of the recorded rc points (one per tick), mapped by `T_rc_ws`; the
    jaws' end was meant to be at z_ws = `plane_z` [m] (the hover height, or 0 pressed on the floor)."""
    n_ticks = len(recorded)
    pts_rc = subsample(recorded, sc.points)
    T = inverse(T_rc_ws)
    pts_ws = (T[:3, :3] @ pts_rc.T).T + T[:3, 3]
    scan = plane_scan_error(pts_ws)
    tz = subsample(true_z[:, None], sc.points)[:, 0]
    return {
        "d_mean_mm": scan.d_mean * 1e3, "d_rms_mm": scan.d_rms * 1e3, "d_max_mm": scan.d_max * 1e3,
        "m": len(pts_ws), "samples_recorded": n_ticks, "path_length_mm": length * 1e3,
        "scan_time_s": n_ticks * dt,
        # The scanned points against the KNOWN floor plane (z_ws = plane_z): registration + kinematics together.
        "known_plane_mean_mm": float(np.mean(np.abs(pts_ws[:, 2] - plane_z)) * 1e3),
        "fitted_plane_tilt_deg": math.degrees(math.acos(min(1.0, abs(float(scan.plane.normal[2]))))),
        # How well the operator kept the TRUE jaw end at that height (not seen by the pipeline).
        "operator_true_height_error_mm": float(np.mean(np.abs(tz - plane_z)) * 1e3),
    }


# ------------------------------------------------------------------------------------------ run


def paper_calibration_mm() -> dict[str, float]:
    return {k: float(v) for k, v in load_paper_reference()["calibration_mm"].items()}


def run(cfg: CalibrationExperimentConfig, out: Path, options: RunOptions) -> dict[str, Any]:
    """One calibration run (no trials: ``--resume`` and ``--workers`` are accepted; the run is redone)."""
    wall0 = time.perf_counter()
    paper = paper_calibration_mm()
    out.mkdir(parents=True, exist_ok=True)
    write_config(out, as_dict(cfg))
    with SimWorld(load_sim_config(cfg.sim_config)) as world:
        psm = PSM(world.params)
        # Stereo + T_ws_ee exactly as the pick-up trial does; its T_rc_ws is not used ("ground_truth" only
        # skips the trial's own touching: T_rc_ws is touched and scored below).
        cal = calibrate(world, CalibrationConfig(stereo_views=cfg.stereo_views, registration="ground_truth"),
                        cfg.seed)
        stereo = stereo_figures(world, cal.rig)
        ws_ee = ws_ee_points(world, cal.rig, cal.T_ws_ee, cfg)
        world.camera.set_streaming(False)  # nobody looks at images while touching and scanning
        world.calibration_session()  # park the needle and grasper out of the tool's way until the next reset
        T_rc_ws, touch = touch_figures(world, psm, cfg)
        scan = plane_scan(world, psm, T_rc_ws, cfg)
    # The gap itself, per preset: raw, after the best rigid fit, and after the touch registration above.
    gap = gap_grid_report(gap_grid(world.cfg, psm, workspace_grid(GAP_GRID_POINTS, cfg.seed), cfg.seed,
                                   episode_seed=cfg.seed))
    gap["after_touch_registration"] = {"heldout": touch["heldout"], "fit": touch["fit"]}
    e_ws_ee = ws_ee[cfg.ws_ee_method]
    other = "triangulate" if cfg.ws_ee_method == "backproject" else "backproject"
    summary: dict[str, Any] = {
        "sim_config": cfg.sim_config,
        "stereo_rms_px": {"ours": cal.report["stereo_rms_px"], "paper": None,
                          "views_used": cal.report["stereo_views_used"]},
        "T_ws_ee_error_mm": {**err_stats(e_ws_ee), "paper": paper["T_ws_ee"], "n_points": ws_ee["n_points"],
                             "method": cfg.ws_ee_method, f"{other}_mean": err_stats(ws_ee[other])["mean"],
                             f"{other}_max": err_stats(ws_ee[other])["max"]},
        # mean/max over the held-out corners (the fit never saw them); the fitting corners' beside them.
        "T_rc_ws_error_mm": {**touch["heldout"], "paper": paper["T_rc_ws"], "fit_mean": touch["fit"]["mean"],
                             "fit_max": touch["fit"]["max"], "n_fit": touch["n_fit"], "n_heldout": touch["n_heldout"],
                             # The estimate against the TRUE T_rc_ws over the patch: it absorbs the gap.
                             "vs_true_mean": touch["vs_true_T_rc_ws_over_patch_mm"]["mean"]},
        # docs/reality-gap.md "Presets": nominal FK vs the true tip over a grid, raw and after the best rigid
        # fit; the touch registration's residual on its held-out and fitting corners.
        "kinematic_gap_mm": gap,
        "plane_scan_mean_mm": {"ours": scan["d_mean_mm"], "paper": paper["plane_scan_d_mean"], "m": scan["m"],
                               "max": scan["d_max_mm"], "known_plane_mean": scan["known_plane_mean_mm"]},
        "details": {
            "stereo": stereo,
            "extrinsic": {k: v for k, v in cal.report.items() if k.startswith(("T_ws_ee", "extrinsic"))},
            "T_ws_ee_board_T_ws": ws_ee["board_T_ws"],
            "T_ws_ee_rejected_corners": ws_ee["rejected_corners"],
            "T_ws_ee_all_corners_backproject_mm": ws_ee["all_corners_backproject_mm"],
            "T_ws_ee_all_corners_triangulate_mm": ws_ee["all_corners_triangulate_mm"],
            "touch": touch,
            "plane_scan": scan,
            "plane_scan_note": "floor only (the paper scans three planes); " + (
                "operator corrects on the true tip" if cfg.operator == "scripted"
                else "human operator: the tip pressed on the floor, tremor, no correction"),
        },
        "wall_time_s": time.perf_counter() - wall0,
        "config": as_dict(cfg),
        "environment": environment(),
    }
    write_json(out / SUMMARY_FILE, summary)
    write_report(out, {k: v for k, v in summary.items() if k not in ("config", "environment")}, [], as_dict(cfg),
                 load_paper_reference(), summary["environment"])
    return printable({k: v for k, v in summary.items() if k not in ("config", "environment", "details")})
