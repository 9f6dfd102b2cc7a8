"""Calibration mode: rendered chessboards agree with the TRUE camera model (corners within sub-pixel)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim_bridge.calibration_scene import BoardKind

SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)


def detect(image: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    ok, corners = cv2.findChessboardCorners(gray, pattern)
    if not ok:
        return None
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), SUBPIX).reshape(-1, 2)


@pytest.fixture(scope="module")
def session(world):
    world.reset()
    s = world.calibration_session()
    yield s
    s.close()


def test_board_specs_follow_the_paper(session):
    stereo, extrinsic = session.spec(BoardKind.STEREO), session.spec(BoardKind.EXTRINSIC)
    assert stereo.square == pytest.approx(0.003)
    assert extrinsic.square == pytest.approx(0.010)
    size = (extrinsic.squares_x * extrinsic.square, extrinsic.squares_y * extrinsic.square)
    assert size == pytest.approx((0.08, 0.06))


@pytest.mark.parametrize("pose_index", [0, 1])
def test_stereo_board_corners_match_the_true_intrinsics(session, pose_index):
    T = session.random_stereo_poses(2, seed=5)[pose_index]
    frame = session.capture(BoardKind.STEREO, T, apply_faults=False)
    pattern = session.spec(BoardKind.STEREO).inner_corners
    for side, image in (("left", frame.left), ("right", frame.right)):
        found = detect(image, pattern)
        assert found is not None, f"no chessboard found in the {side} image"
        true = session.true_corner_pixels(BoardKind.STEREO, side)
        d = np.linalg.norm(found[None] - true[:, None], axis=2).min(axis=1)
        assert d.mean() < 0.2, (side, d.mean())
        assert d.max() < 0.5, (side, d.max())


def test_extrinsic_board_on_the_ws_floor_is_found_where_it_is(session, world):
    frame = session.capture(BoardKind.EXTRINSIC, session.extrinsic_board_on_floor(), apply_faults=False)
    pattern = session.spec(BoardKind.EXTRINSIC).inner_corners
    found = detect(frame.left, pattern)
    assert found is not None
    true = session.true_corner_pixels(BoardKind.EXTRINSIC, "left")
    d = np.linalg.norm(found[None] - true[:, None], axis=2).min(axis=1)
    assert d.mean() < 0.2
    assert d.max() < 0.5
    # The ground truth of the board in /ws is what the extrinsic calibration should recover.
    T_ws_board = np.linalg.inv(world.cfg.workspace.T_world_ws) @ session.T_world_board(BoardKind.EXTRINSIC)
    assert T_ws_board[2, 3] == pytest.approx(session.spec(BoardKind.EXTRINSIC).thickness, abs=2e-4)
    assert len(session.object_points(BoardKind.EXTRINSIC)) == pattern[0] * pattern[1]
