"""Calibration from synthetic chessboard images rendered with a known distorted stereo camera."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.calibration import (
    ChessboardSpec,
    calibrate_camera,
    calibrate_extrinsics,
    calibrate_stereo,
    find_corners,
)
from estimation.camera import CameraIntrinsics, StereoRig
from estimation.errors import CalibrationError, InvalidInput
from estimation.synthetic import chessboard_undistort_map, render_chessboard
from estimation.triangulation import triangulate
from planner import frames

# The paper's boards: 3 mm squares for the stereo calibration (here 11 x 8 inner corners, 36 x 27 mm; one
# count odd, one even, so that the pattern has no 180 deg symmetry that could flip the corner order
# between the two cameras); a 6 x 8 cm board with 10 mm squares (7 x 5 inner corners) for the extrinsics.
STEREO_BOARD = ChessboardSpec(11, 8, 0.003)
WORKSPACE_BOARD = ChessboardSpec(7, 5, 0.010)
# 9 samples per pixel: corners to ~0.05 px RMS (4 samples quantise the edges and give ~0.07 px).
SUPERSAMPLE = 3
# 20 views tilted 20-40 deg at 70-110 mm: a small board determines the principal point weakly (its error
# is ~0.1-0.4 % over random view sets of this size, the focal lengths ~0.05 %).
N_VIEWS = 20


def _board_pose(spec: ChessboardSpec, rot: tuple[float, float, float], at: tuple[float, float],
                z: float) -> np.ndarray:
    R = frames.so3_exp(np.array((rot[0], rot[1], 0.0))) @ frames.so3_exp(np.array([0.0, 0.0, rot[2]]))
    centre = np.array([spec.cols - 1, spec.rows - 1, 0.0]) * spec.square / 2.0
    return frames.transform(R, np.array([at[0] * z, at[1] * z, z]) - R @ centre)


def _rig() -> StereoRig:
    K1 = np.array([[805.0, 0.0, 322.0], [0.0, 803.0, 241.5], [0.0, 0.0, 1.0]])
    K2 = np.array([[798.0, 0.0, 317.5], [0.0, 799.5, 238.0], [0.0, 0.0, 1.0]])
    d1 = np.array([-0.12, 0.05, 0.0008, -0.0005, 0.0])
    d2 = np.array([-0.10, 0.03, -0.0004, 0.0006, 0.0])
    T = frames.transform(frames.so3_exp(np.array([0.004, -0.02, 0.003])), np.array([-0.005, 0.0001, 0.0002]))
    return StereoRig(CameraIntrinsics(640, 480, K1, d1, "left"), CameraIntrinsics(640, 480, K2, d2, "right"), T)


def _view_poses(rig: StereoRig, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Random board poses whose whole board (with its white margin) lies inside both images."""
    outer = np.array([[-1, -1, 0], [STEREO_BOARD.cols, -1, 0], [-1, STEREO_BOARD.rows, 0],
                      [STEREO_BOARD.cols, STEREO_BOARD.rows, 0]], dtype=float) * STEREO_BOARD.square
    poses: list[np.ndarray] = []
    while len(poses) < n:
        a, tilt = rng.uniform(0, 2 * np.pi), rng.uniform(0.35, 0.7)
        T = _board_pose(STEREO_BOARD, (tilt * np.cos(a), tilt * np.sin(a), rng.uniform(-0.5, 0.5)),
                        (rng.uniform(-0.25, 0.25), rng.uniform(-0.2, 0.2)), rng.uniform(0.07, 0.11))
        inside = True
        for cam, T_cam_ee in ((rig.left, np.eye(4)), (rig.right, rig.T_er_ee)):
            uv = cam.project(frames.apply(T_cam_ee @ T, outer))
            inside &= bool(np.all((uv > 10) & (uv < np.array([cam.width - 11, cam.height - 11]))))
        if inside:
            poses.append(T)
    return poses


@pytest.fixture(scope="module")
def views() -> tuple[StereoRig, list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Corners of the stereo board found in rendered left and right images, and the board poses."""
    rig = _rig()
    rng = np.random.default_rng(0)
    maps = (chessboard_undistort_map(rig.left, SUPERSAMPLE), chessboard_undistort_map(rig.right, SUPERSAMPLE))
    left, right, poses = [], [], []
    for T_ee_board in _view_poses(rig, rng, N_VIEWS):
        found = []
        for cam, T, m in ((rig.left, np.eye(4), maps[0]), (rig.right, rig.T_er_ee, maps[1])):
            img = render_chessboard(cam, STEREO_BOARD, T @ T_ee_board, supersample=SUPERSAMPLE, undistort_map=m,
                                    rng=rng)
            found.append(find_corners(img, STEREO_BOARD))
        if found[0] is not None and found[1] is not None:
            left.append(found[0])
            right.append(found[1])
            poses.append(T_ee_board)
    return rig, left, right, poses


def test_corners_are_sub_pixel(views) -> None:
    rig, left, _, poses = views
    assert len(left) == N_VIEWS
    err = np.concatenate([c - rig.left.project(frames.apply(T, STEREO_BOARD.object_points()))
                          for c, T in zip(left, poses, strict=True)])
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.1


def test_mono_calibration_recovers_intrinsics(views) -> None:
    rig, left, _, _ = views
    res = calibrate_camera(left, STEREO_BOARD, (640, 480))
    truth = rig.left
    for got, want in ((res.camera.fx, truth.fx), (res.camera.fy, truth.fy), (res.camera.cx, truth.cx),
                      (res.camera.cy, truth.cy)):
        assert abs(got - want) / want < 0.005  # the 0.5 %
    assert res.rms < 0.1  # RMS reprojection error [px], reported
    assert res.per_view_rms.shape == (len(left),)
    assert abs(res.camera.dist[0] - truth.dist[0]) < 0.02  # k1 is well determined by these views


def test_stereo_calibration_recovers_extrinsics(views) -> None:
    """The calibrated rig triangulates like the true one: its rotation may differ by ~0.1 deg (it absorbs
    the principal-point errors of the fixed intrinsics), what matters is the 3-D error it then makes."""
    rig, left, right, _ = views
    res = calibrate_stereo(left, right, STEREO_BOARD, (640, 480))
    cal = res.rig
    assert res.rms < 0.1
    assert cal.baseline == pytest.approx(rig.baseline, rel=0.01)
    assert frames.rotation_angle(cal.T_er_ee[:3, :3].T @ rig.T_er_ee[:3, :3]) < np.radians(0.25)
    rng = np.random.default_rng(1)
    z = rng.uniform(0.10, 0.15, 2000)
    X = np.column_stack([rng.uniform(-0.2, 0.2, z.size) * z, rng.uniform(-0.15, 0.15, z.size) * z, z])
    ul, ur = rig.project(X)  # the true cameras, distortion included
    Xh = triangulate(cal.P_left, cal.P_right, cal.left.undistort(ul), cal.right.undistort(ur))
    rms = np.sqrt(np.mean((Xh - X) ** 2, axis=0))
    assert np.all(rms < 3e-4)  # < 0.3 mm per axis at 100-150 mm (the paper's calibration error was ~1 mm)


def test_workspace_extrinsics_from_one_view() -> None:
    """T_ws_ee from one view of the 6 x 8 cm board at ~150 mm, with the true intrinsics."""
    rig = _rig()
    T_ee_ws = _board_pose(WORKSPACE_BOARD, (0.5, -0.2, 0.3), (0.0, 0.0), 0.15)
    img = render_chessboard(rig.left, WORKSPACE_BOARD, T_ee_ws, supersample=SUPERSAMPLE,
                            rng=np.random.default_rng(1))
    corners = find_corners(img, WORKSPACE_BOARD)
    assert corners is not None
    ext = calibrate_extrinsics(corners, WORKSPACE_BOARD, rig.left)
    np.testing.assert_allclose(ext.T_ee_ws @ ext.T_ws_ee, np.eye(4), atol=1e-12)
    # The board corners mapped through T_ws_ee land within 0.1 mm (the paper reached 0.88 mm for real).
    p_ee = frames.apply(T_ee_ws, WORKSPACE_BOARD.object_points())
    err = np.linalg.norm(frames.apply(ext.T_ws_ee, p_ee) - WORKSPACE_BOARD.object_points(), axis=1)
    assert err.max() < 1e-4
    assert ext.rms < 0.15


def test_calibration_refuses_bad_input(views) -> None:
    _, left, _, _ = views
    with pytest.raises(CalibrationError, match=">= 3"):
        calibrate_camera(left[:2], STEREO_BOARD, (640, 480))
    with pytest.raises(InvalidInput, match="corners"):
        calibrate_camera([c[:10] for c in left], STEREO_BOARD, (640, 480))
    blank = np.full((480, 640, 3), 128, np.uint8)
    assert find_corners(blank, STEREO_BOARD) is None
    with pytest.raises(InvalidInput):
        ChessboardSpec(1, 5, 0.01)
