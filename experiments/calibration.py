"""Calibration from pixels and touches, as in the paper's §IV-B (docs/architecture.md, the data flow of a trial).

- The stereo rig from rendered 3 mm chessboards (`calibrate_stereo`);
- ``T_ws_ee`` from the extrinsic board lying on the /ws floor (`calibrate_extrinsics`);
- ``T_rc_ws`` from board corners "touched" by the tool tip and recorded by NOMINAL FK of the MEASURED
  joints (`register_points`).

Ground truth only plays the human: it labels the board's origin corner in the image and tells the
operator where to move the tool. The operator (`operator`) is "scripted" (it corrects the TRUE tip onto
each corner to ~0.01 mm, hovering `touch_hover_m` above it) or "human" (`experiments.operator`: teleoperation
with tremor, a visual pointing error and a tip pressed on the board; docs/reality-gap.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

import sim_bridge  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from estimation.calibration import ChessboardSpec, calibrate_extrinsics, calibrate_stereo, find_corners
from estimation.camera import StereoRig as EstimatedRig
from estimation.registration import register_points
from experiments.operator import HumanOperator, HumanOperatorConfig, OperatorError
from planner import frames
from planner.errors import ConfigError, Unreachable
from planner.frames import inverse, transform
from planner.ik import analytic_ik
from planner.kinematics import PSM
from planner.schema import Float, Int, config_dataclass
from sim_bridge.calibration_scene import BoardKind
from sim_bridge.world import SimWorld

Array = NDArray[np.float64]

# Moves of the scripted operator onto each corner: the first aims by IK, the next correct the servo's
# steady-state error seen on the true tip (a human adjusts by eye until the tip sits on the corner).
TOUCH_PASSES = 3


@config_dataclass
class CalibrationConfig:
    # Views of the 3 mm stereo board: Zhang needs >= 3; 12 views at random tilts give a sub-0.1 px fit
    # in the sim and take ~2 s to render and detect.
    stereo_views: Int = Field(12, ge=3, le=100)
    # How T_rc_ws is found: "touch" = the paper's board corners touched with the tool tip and registered;
    # "ground_truth" = a SHORTCUT (the true T_rc_ws), reported loudly in the results.
    registration: Literal["touch", "ground_truth"] = "touch"
    # The paper touches 10 corners.
    touch_points: Int = Field(10, ge=3, le=50)
    # The operator rests the tool this far above each corner [m] along ws z, so the jaws do not press
    # on the board (a contact would bend the reading); the recorded point is corrected by it.
    touch_hover_m: Float = Field(0.001, ge=0.0, le=0.01)
    # Settling time after each move before the tip is read [s]: ~5 servo time constants (20 Hz servos).
    touch_settle_s: Float = Field(0.3, ge=0.0, le=5.0)
    # Who touches the corners: "scripted" (today's results) or "human" (experiments/operator.py, `human`).
    operator: Literal["scripted", "human"] = "scripted"
    human: HumanOperatorConfig = Field(default_factory=HumanOperatorConfig)


@dataclass
class Calibration:
    rig: EstimatedRig
    T_ws_ee: Array
    T_rc_ws: Array
    report: dict[str, Any]


def rotation_angle_deg(R: Array) -> float:
    """The angle of the rotation `R` [deg]."""
    return math.degrees(frames.rotation_angle(R))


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


def calibrate(world: SimWorld, cfg: CalibrationConfig, seed: int) -> Calibration:
    """Stereo and extrinsic calibration from rendered boards, then T_rc_ws; leaves the world reset."""
    gt = world.ground_truth
    session = world.calibration_session()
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


def settle(world: SimWorld, seconds: float) -> None:
    """Tick until the arm's move ends, then `seconds` [s] more (the servos settle)."""
    while world.arm.is_busy():
        world.tick()
    world.run_for(seconds)


def touch_corner(world: SimWorld, psm: PSM, p_ws: Array, settle_s: float) -> tuple[Array, Array]:
    """The operator puts the closed jaws' end on ws point `p_ws` [m]: aims by IK, then corrects on the TRUE
    jaw end (a human adjusts by eye until the tip sits on the corner), `TOUCH_PASSES` moves in all.

    The touching point is the end of the closed jaws, `jaw_length` along tip z from the tip frame's origin
    (the jaw hinge; the jaws extend along +z): the hinge itself cannot reach the board. The operator uses
    ground truth only to decide where to move. Returns (the recorded point in rc = NOMINAL FK of the
    MEASURED joints, what the dVRK reports [m]; the true jaw end in ws [m]). Raises `Unreachable`.
    """
    gt, arm = world.ground_truth, world.arm
    jaw_end = np.array([0.0, 0.0, world.params.jaw.length, 1.0])
    R_tip = psm.fk(psm.q_home)[:3, :3]  # the home orientation: the jaws point down toward the floor
    p_rc_true = (inverse(gt.T_world_rc()) @ gt.T_world_ws @ np.append(p_ws, 1.0))[:3]
    q_goal = analytic_ik(psm, transform(R_tip, p_rc_true - world.params.jaw.length * R_tip[:, 2]),
                         q_ref=arm.measured_js().position)
    for _ in range(TOUCH_PASSES):
        arm.move_jp(q_goal)
        settle(world, settle_s)
        err = p_rc_true - (gt.T_rc_tip() @ jaw_end)[:3]
        q_goal = analytic_ik(psm, transform(R_tip, psm.fk(q_goal)[:3, 3] + err), q_ref=q_goal)
    recorded = (arm.measured_cp().T_rc_tip @ jaw_end)[:3]
    true_ws = (inverse(gt.T_world_ws) @ gt.T_world_tip() @ jaw_end)[:3]
    return recorded, true_ws


# A corner toucher: board corner on the floor (ws [m]) -> (recorded rc point [m], true jaw end ws [m], the ws
# point the registration pairs with the recorded one [m]).
Toucher = Callable[[Array], tuple[Array, Array, Array]]


def corner_toucher(world: SimWorld, psm: PSM, operator: str, human: HumanOperatorConfig, hover_m: float,
                   settle_s: float, seed: int) -> Toucher:
    """The operator's touch of one corner: the scripted one rests `hover_m` above it (`touch_corner`), the
    human presses the jaws' end on it (`experiments.operator.HumanOperator.touch`)."""
    if operator == "human":
        person = HumanOperator(world, psm, human, seed)

        def by_hand(p_ws: Array) -> tuple[Array, Array, Array]:
            t = person.touch(p_ws, settle_s)
            return t.recorded_rc, t.true_ws, t.target_ws

        return by_hand
    hover = np.array([0.0, 0.0, hover_m])  # rest above the corner: a contact would bend the reading

    def scripted(p_ws: Array) -> tuple[Array, Array, Array]:
        recorded, true_ws = touch_corner(world, psm, p_ws + hover, settle_s)
        return recorded, true_ws, p_ws + hover

    return scripted


def touch_registration(world: SimWorld, cfg: CalibrationConfig, seed: int) -> tuple[Array, dict[str, Any]]:
    """The paper's T_rc_ws: the operator puts the tool tip on `cfg.touch_points` board corners
    (`touch_corner`); the corners' ws coordinates (from the board) and the recorded rc points are
    registered (Horn/Umeyama). Leaves the world reset."""
    psm = PSM(world.params)
    arm = world.arm
    touch = corner_toucher(world, psm, cfg.operator, cfg.human, cfg.touch_hover_m, cfg.touch_settle_s, seed)
    arm.jaw.move_jp(0.0)  # jaws closed (blades together), as one touches with a closed needle driver
    world.camera.set_streaming(False)  # the touch uses no images: rendering them would triple the trial cost
    recorded_rc, used_ws = [], []
    try:
        for p_ws in touch_corners_ws(world, cfg.touch_points, seed):
            try:
                p_rc, _, target = touch(p_ws)
            except (Unreachable, OperatorError):
                continue
            recorded_rc.append(p_rc)
            used_ws.append(target)
        arm.move_jp(psm.q_home)
        settle(world, 0.0)
    finally:
        world.camera.set_streaming(True)
    if len(used_ws) < 3:
        raise ConfigError("calibration.touch_points", len(used_ws), ">= 3 reachable board corners")
    reg = register_points(np.array(used_ws), np.array(recorded_rc))
    world.reset()
    out: dict[str, Any] = {"touch_points_used": len(used_ws), "registration_rms_mm": reg.rms * 1e3,
                           "registration_max_mm": reg.max * 1e3}
    if cfg.operator != "scripted":  # the scripted operator's report stays as it was
        out["touch_operator"] = cfg.operator
    return reg.T_b_a, out
