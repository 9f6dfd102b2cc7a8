"""Calibration mode: chessboards in view of the stereo endoscope, rendered so `estimation` calibrates
from pixels (the paper: 3 mm squares for the stereo calibration, a 6 x 8 cm board of 10 mm squares for
the extrinsics).

Board frame (OpenCV's): origin at the first inner corner, corner (i, j) at ``(i s, j s, 0)``, printed face
toward +z; `object_points` lists corners in `cv2.findChessboardCorners` order (x fastest). While a
session is active the needle and the assistant's grasper are parked out of view; `close` (or
`SimWorld.reset`) brings the bench back. Open one with `SimWorld.calibration_session()`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from enum import StrEnum

import mujoco
import numpy as np
from numpy.typing import NDArray

from planner.frames import quat_wxyz, rot_axis_angle, transform
from sim_bridge.config import BoardSpec, SimConfig
from sim_bridge.grasper import AssistantGrasper
from sim_bridge.ground_truth import GroundTruth
from sim_bridge.handles import BenchIds, MjHandles, SimTime
from sim_bridge.interfaces import StereoFrame
from sim_bridge.scene import EXTRINSIC_BOARD, INK_HEIGHT, PARKED_POSITION, STEREO_BOARD

Array = NDArray[np.float64]

# Where the needle waits during calibration: 4 m from the bench, out of every view [m].
NEEDLE_PARKED = np.array([-4.0, -4.0, -4.0])
# Random stereo-board poses: distances from the left camera [m] and tilt about the board's own axes [rad].
STEREO_DISTANCE_RANGE = (0.045, 0.09)
STEREO_MAX_TILT = math.radians(35.0)
IN_VIEW_MARGIN_PX = 15.0


class BoardKind(StrEnum):
    STEREO = "stereo"
    EXTRINSIC = "extrinsic"


class CalibrationSession:
    """Boards in view of the endoscope (`capture_now(apply_faults)` renders a stereo pair now), poses read
    from `ground_truth`; `reset_bench` (the world's reset) runs on `close`. Construction parks the needle
    and the assistant's grasper out of view. Built by `SimWorld.calibration_session`."""

    def __init__(self, *, mj: MjHandles, ids: BenchIds, cfg: SimConfig, ground_truth: GroundTruth,
                 capture_now: Callable[[bool], StereoFrame], grasper: AssistantGrasper, clock: SimTime,
                 reset_bench: Callable[[], None]) -> None:
        self._m = mj.model
        self._d = mj.data
        self._ids = ids
        self._gt = ground_truth
        self._capture_now = capture_now
        self._grasper = grasper
        self._clock = clock
        self._reset_bench = reset_bench
        self._T_world_ws = cfg.workspace.T_world_ws
        self._fovy = cfg.camera.fovy
        self._specs = {BoardKind.STEREO: cfg.calibration.stereo_board,
                       BoardKind.EXTRINSIC: cfg.calibration.extrinsic_board}
        self._bodies = {BoardKind.STEREO: STEREO_BOARD, BoardKind.EXTRINSIC: EXTRINSIC_BOARD}
        self._park_needle()

    def spec(self, kind: BoardKind) -> BoardSpec:
        return self._specs[kind]

    def object_points(self, kind: BoardKind) -> Array:
        """(N, 3) inner corners in the board frame [m], in OpenCV's order."""
        s = self._specs[kind]
        nx, ny = s.inner_corners
        return np.array([[i * s.square, j * s.square, 0.0] for j in range(ny) for i in range(nx)])

    def place_board(self, kind: BoardKind, T_world_board: Array) -> None:
        mocap = int(self._m.body(self._bodies[kind]).mocapid[0])
        self._d.mocap_pos[mocap] = T_world_board[:3, 3]
        self._d.mocap_quat[mocap] = quat_wxyz(T_world_board[:3, :3])
        mujoco.mj_forward(self._m, self._d)

    def park_board(self, kind: BoardKind) -> None:
        self.place_board(kind, transform(np.eye(3), np.array(PARKED_POSITION)))

    def T_world_board(self, kind: BoardKind) -> Array:
        return self._gt.T_world_board(kind.value)

    def capture(self, kind: BoardKind, T_world_board: Array, apply_faults: bool = True) -> StereoFrame:
        """Place the board of `kind` and render a stereo pair now (the other board is parked)."""
        for other in BoardKind:
            if other is not kind:
                self.park_board(other)
        self.place_board(kind, T_world_board)
        return self._capture_now(apply_faults)

    def true_corner_pixels(self, kind: BoardKind, side: str) -> Array:
        """(N, 2) TRUE projections of the inner corners of the placed board [px] (ground truth)."""
        T = self.T_world_board(kind)
        p = (T[:3, :3] @ self.object_points(kind).T).T + T[:3, 3]
        return self._gt.rig.project(p, side)[0]

    def extrinsic_board_on_floor(self, position: tuple[float, float] = (0.035, 0.015),
                                 yaw: float = math.radians(25.0)) -> Array:
        """The extrinsic board lying on the /ws floor, printed face up, its first inner corner at `position`
        [m] in ws x-y, turned by `yaw` [rad] about ws z (turned and off the floor's grid, so the board's
        squares do not continue the floor's pattern and a corner detector finds the board alone)."""
        s = self._specs[BoardKind.EXTRINSIC]
        T_ws_board = transform(rot_axis_angle(np.array([0.0, 0.0, 1.0]), yaw),
                               np.array([position[0], position[1], s.thickness + INK_HEIGHT]))
        return self._T_world_ws @ T_ws_board

    def random_stereo_poses(self, n: int, seed: int = 0) -> list[Array]:
        """`n` stereo-board poses facing the endoscope, all corners inside both images."""
        rng = np.random.default_rng(seed)
        rig = self._gt.rig
        T_wl = rig.T_world_left
        s = self._specs[BoardKind.STEREO]
        centre = 0.5 * np.array([(s.squares_x - 2) * s.square, (s.squares_y - 2) * s.square, 0.0])
        obj = self.object_points(BoardKind.STEREO)
        poses: list[Array] = []
        while len(poses) < n:
            dist = rng.uniform(*STEREO_DISTANCE_RANGE)
            lateral = rng.uniform(-0.3, 0.3, size=2) * dist * math.tan(0.5 * self._fovy)
            R = np.diag([1.0, -1.0, -1.0])  # board z toward the camera, board x along camera x
            R = R @ rot_axis_angle(np.array([1.0, 0.0, 0.0]), rng.uniform(-STEREO_MAX_TILT, STEREO_MAX_TILT))
            R = R @ rot_axis_angle(np.array([0.0, 1.0, 0.0]), rng.uniform(-STEREO_MAX_TILT, STEREO_MAX_TILT))
            R = R @ rot_axis_angle(np.array([0.0, 0.0, 1.0]), rng.uniform(-0.3, 0.3))
            p_centre_cam = np.array([lateral[0] + 0.5 * rig.baseline, lateral[1], dist])
            T_cam_board = transform(R, p_centre_cam - R @ centre)
            T = T_wl @ T_cam_board
            pts = (T[:3, :3] @ obj.T).T + T[:3, 3]
            if rig.in_view(pts, IN_VIEW_MARGIN_PX):
                poses.append(T)
        return poses

    def _park_needle(self) -> None:
        g = self._grasper
        T_wg = transform(np.eye(3), NEEDLE_PARKED)
        g.follow(_Fixed(T_wg))
        g.update(self._clock.now())
        T_wn = T_wg @ np.linalg.inv(g.T_needle_grasper)
        adr = self._ids.needle_qpos_adr
        self._d.qpos[adr:adr + 3] = T_wn[:3, 3]
        self._d.qpos[adr + 3:adr + 7] = quat_wxyz(T_wn[:3, :3])
        mujoco.mj_forward(self._m, self._d)

    def close(self) -> None:
        """Park the boards and reset the bench (needle back in the assistant's hand, time 0)."""
        for kind in BoardKind:
            self.park_board(kind)
        self._reset_bench()


class _Fixed:
    def __init__(self, T: Array) -> None:
        self._T = T

    def T_world_grasper(self, t: float) -> Array:
        return self._T
