"""Camera model, stereo rig, rectification, and the OpenCV / ROS YAML round trips."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from estimation.camera import CameraIntrinsics, StereoRig
from estimation.camera_io import (
    load_camera_info,
    load_camera_opencv,
    load_stereo_camera_info,
    load_stereo_opencv,
    save_camera_info,
    save_camera_opencv,
    save_stereo_camera_info,
    save_stereo_opencv,
)
from estimation.errors import InvalidInput
from planner import frames
from planner.errors import ConfigError


def _points(rng: np.random.Generator, n: int = 200) -> np.ndarray:
    return np.column_stack([rng.uniform(-0.04, 0.04, n), rng.uniform(-0.03, 0.03, n), rng.uniform(0.08, 0.2, n)])


def test_projection_matches_opencv_with_distortion(distorted_rig: StereoRig) -> None:
    rng = np.random.default_rng(0)
    p = _points(rng)
    for cam, T in ((distorted_rig.left, np.eye(4)), (distorted_rig.right, distorted_rig.T_er_ee)):
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        ref, _ = cv2.projectPoints(p, rvec, T[:3, 3], cam.K, cam.dist)
        ours = cam.project(frames.apply(T, p))
        np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-9)


def test_undistort_inverts_distortion(distorted_rig: StereoRig) -> None:
    rng = np.random.default_rng(1)
    p = _points(rng)
    cam = distorted_rig.left
    ideal = cam.K @ (p / p[:, 2:3]).T
    uv = cam.project(p)
    np.testing.assert_allclose(cam.undistort(uv), ideal[:2].T, atol=1e-6)


def test_projection_matrices_and_epipolar_geometry(distorted_rig: StereoRig) -> None:
    rng = np.random.default_rng(2)
    p = _points(rng)
    ul, ur = distorted_rig.project_ideal(p)
    ph = np.hstack([p, np.ones((p.shape[0], 1))])
    for P, uv in ((distorted_rig.P_left, ul), (distorted_rig.P_right, ur)):
        x = ph @ P.T
        np.testing.assert_allclose(x[:, :2] / x[:, 2:], uv, atol=1e-9)
    assert distorted_rig.epipolar_distance(ul, ur).max() < 1e-9
    # A correspondence moved 1 px across the (nearly horizontal) epipolar lines is ~1 px off in both images.
    shifted = ur + np.array([0.0, 1.0])
    d = distorted_rig.epipolar_distance(ul, shifted)
    assert np.all((d > 0.98) & (d < 1.02))
    assert distorted_rig.baseline == pytest.approx(np.linalg.norm([-0.005, 0.0001, 0.0002]))


def test_rectification_aligns_rows(distorted_rig: StereoRig) -> None:
    rng = np.random.default_rng(3)
    p = _points(rng)
    rect = distorted_rig.rectify(alpha=0.0)
    uv_l, uv_r = distorted_rig.project(p)
    rl = cv2.undistortPoints(uv_l.reshape(-1, 1, 2), distorted_rig.left.K, distorted_rig.left.dist, R=rect.R_left,
                             P=rect.P_left).reshape(-1, 2)
    rr = cv2.undistortPoints(uv_r.reshape(-1, 1, 2), distorted_rig.right.K, distorted_rig.right.dist,
                             R=rect.R_right, P=rect.P_right).reshape(-1, 2)
    assert np.abs(rl[:, 1] - rr[:, 1]).max() < 0.05  # rows agree (OpenCV's 5-iteration undistortion)
    # Disparity gives depth: Z = f B / d.
    f = rect.P_left[0, 0]
    B = -rect.P_right[0, 3] / f
    z = f * B / (rl[:, 0] - rr[:, 0])
    np.testing.assert_allclose(z, (p @ rect.R_left.T)[:, 2], rtol=2e-3)
    maps = distorted_rig.rectification_maps(rect)
    assert maps[0].shape == (480, 640)


def test_opencv_yaml_round_trip(tmp_path, distorted_rig: StereoRig) -> None:
    save_stereo_opencv(tmp_path / "stereo.yaml", distorted_rig)
    back = load_stereo_opencv(tmp_path / "stereo.yaml")
    np.testing.assert_array_equal(back.T_er_ee, distorted_rig.T_er_ee)
    for a, b in ((back.left, distorted_rig.left), (back.right, distorted_rig.right)):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
        assert a.size == b.size
    save_camera_opencv(tmp_path / "left.yaml", distorted_rig.left)
    cam = load_camera_opencv(tmp_path / "left.yaml")
    np.testing.assert_array_equal(cam.K, distorted_rig.left.K)
    np.testing.assert_array_equal(cam.dist, distorted_rig.left.dist)
    assert cam.name == "left"


def test_ros_camera_info_round_trip(tmp_path, distorted_rig: StereoRig) -> None:
    save_camera_info(tmp_path / "mono.yaml", distorted_rig.left)
    info = load_camera_info(tmp_path / "mono.yaml")
    np.testing.assert_array_equal(info.camera.K, distorted_rig.left.K)
    np.testing.assert_array_equal(info.camera.dist, distorted_rig.left.dist)
    np.testing.assert_array_equal(info.R_rect, np.eye(3))
    save_stereo_camera_info(tmp_path / "l.yaml", tmp_path / "r.yaml", distorted_rig)
    back = load_stereo_camera_info(tmp_path / "l.yaml", tmp_path / "r.yaml")
    # The extrinsics come back from R1, R2 and P2 alone.
    np.testing.assert_allclose(back.T_er_ee, distorted_rig.T_er_ee, atol=1e-9)
    np.testing.assert_array_equal(back.right.dist, distorted_rig.right.dist)


def test_shipped_nominal_rig_loads() -> None:
    from estimation.camera_io import load_stereo_opencv as load
    from estimation.config import CONFIG_DIR

    rig = load(CONFIG_DIR / "camera_stereo_nominal.yaml")
    assert rig.size == (640, 480)
    assert rig.baseline == pytest.approx(0.005)
    assert rig.left.fx == pytest.approx(800.0)


def test_bad_inputs_raise_typed_errors(tmp_path) -> None:
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    with pytest.raises(InvalidInput, match="width"):
        CameraIntrinsics(0, 480, K)
    with pytest.raises(InvalidInput, match="focal"):
        CameraIntrinsics(640, 480, np.diag([-1.0, 800.0, 1.0]))
    with pytest.raises(InvalidInput, match="dist"):
        CameraIntrinsics(640, 480, K, np.zeros(3))
    with pytest.raises(InvalidInput, match="finite"):
        CameraIntrinsics(640, 480, K).project(np.array([[0.0, np.nan, 0.1]]))
    with pytest.raises(InvalidInput, match="in front"):
        CameraIntrinsics(640, 480, K).project(np.array([[0.0, 0.0, -0.1]]))
    with pytest.raises(InvalidInput, match="baseline"):
        StereoRig(CameraIntrinsics(640, 480, K), CameraIntrinsics(640, 480, K), np.eye(4))
    (tmp_path / "bad.yaml").write_text("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3}\n")
    with pytest.raises(ConfigError, match="camera_matrix"):
        load_camera_info(tmp_path / "bad.yaml")
    fs = cv2.FileStorage(str(tmp_path / "missing.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.release()
    with pytest.raises(ConfigError, match="K1"):
        load_stereo_opencv(tmp_path / "missing.yaml")
