"""The stereo endoscope: images, green markers where the true camera model projects them, rate, faults."""

from __future__ import annotations

import math

import cv2
import mujoco
import numpy as np
import pytest

from sim_bridge.camera_model import PinholeIntrinsics
from sim_bridge.errors import RenderError
from sim_bridge.interfaces import CameraInterface
from sim_bridge.rendering import StereoRenderer
from sim_bridge.world import SimWorld

MIN_BLOB_AREA = 8  # [px] a marker is ~7 x 14 px at 120 mm


def green_blobs(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroids (N, 2) [px] and areas of saturated-green blobs (the markers), largest first."""
    rgb = image.astype(np.int16)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mask = ((g > 120) & (g > r + 60) & (g > b + 60)).astype(np.uint8)
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    keep = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= MIN_BLOB_AREA]
    order = sorted(keep, key=lambda i: -stats[i, cv2.CC_STAT_AREA])
    return centroids[order], stats[order, cv2.CC_STAT_AREA]


@pytest.fixture(scope="module")
def frame(world):
    world.reset()
    return world.camera.capture_now()


def test_camera_satisfies_the_protocol(world):
    assert isinstance(world.camera, CameraInterface)
    assert world.camera.image_size == (640, 480)


def test_stereo_pair_is_two_rgb_uint8_images(frame):
    for img in (frame.left, frame.right):
        assert img.shape == (480, 640, 3)
        assert img.dtype == np.uint8
    assert not np.array_equal(frame.left, frame.right)  # 5 mm apart: the views differ


@pytest.mark.parametrize("side", ["left", "right"])
def test_three_green_blobs_where_the_true_camera_projects_the_markers(world, frame, side):
    image = frame.left if side == "left" else frame.right
    centroids, areas = green_blobs(image)
    assert len(centroids) == 3, f"expected 3 green blobs, found {len(centroids)} (areas {areas.tolist()})"
    expected = world.ground_truth.marker_pixels(side)
    for p in expected:
        d = np.linalg.norm(centroids - p, axis=1).min()
        assert d < 1.0, f"marker projected at {p} has no blob within 1 px (nearest {d:.2f} px)"


def test_intrinsics_follow_the_fov_in_the_config(world):
    cam = world.cfg.camera
    K = world.ground_truth.rig.intrinsics
    assert K.fy == pytest.approx(0.5 * cam.height / math.tan(0.5 * cam.fovy))
    assert K.fx == K.fy
    assert (K.cx, K.cy) == (319.5, 239.5)
    m = world.env.sim.model._model
    assert m.cam("endoscope_left").fovy[0] == pytest.approx(math.degrees(cam.fovy))
    np.testing.assert_allclose(world.ground_truth.rig.T_left_right[:3, 3], [cam.baseline, 0.0, 0.0])


def test_frames_stream_at_the_camera_rate(world):
    world.reset()
    cam = world.camera
    times = []
    for _ in range(round(0.2 / world.period)):
        world.tick()
        f = cam.latest()
        if f is not None and (not times or f.t != times[-1]):
            times.append(f.t)
    assert len(times) == 5  # 25 Hz over 0.2 s, first frame at t = 0.04 s
    np.testing.assert_allclose(np.diff(times), 1.0 / cam.rate, atol=world.period + 1e-9)


def test_pinhole_projection_is_consistent():
    K = PinholeIntrinsics.from_fovy(math.radians(45), 640, 480)
    uv = K.project(np.array([[0.0, 0.0, 0.1]]))
    np.testing.assert_allclose(uv, [[319.5, 239.5]])


def test_render_without_gl_context_says_set_mujoco_gl(monkeypatch):
    class Broken:
        def __init__(self, *a, **k):
            raise mujoco.FatalError("gladLoadGL error")

    monkeypatch.setattr(mujoco, "Renderer", Broken)
    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><camera name='c'/></worldbody></mujoco>")
    with pytest.raises(RenderError, match="MUJOCO_GL=egl"):
        StereoRenderer(m, 64, 48, ("c", "c"))


@pytest.mark.slow
def test_camera_faults_drop_delay_and_noise():
    with SimWorld("sim_gap.yaml") as w:
        cam = w.camera
        seen = {}
        for _ in range(round(2.0 / w.period)):
            w.tick()
            f = cam.latest()
            if f is not None:
                seen[f.index] = (f.t, w.time)
                assert w.time - f.t >= w.cfg.camera.faults.latency - 1e-9
        n_due = round(2.0 * cam.rate)
        assert len(seen) < n_due  # some frames were dropped (p = 0.05 over 50 frames, seed 1)
        clean = cam.capture_now(apply_faults=False)
        noisy = cam.capture_now(apply_faults=True)
        diff = noisy.left.astype(float) - clean.left.astype(float)
        assert 1.5 < diff.std() < 2.5  # sigma 2 intensity levels


def test_pixel_noise_has_the_configured_statistics_and_is_seeded():
    from sim_bridge.sim_camera import add_pixel_noise

    image = np.full((240, 320, 3), 128, np.uint8)  # mid-grey: no saturation
    sigma = 2.0
    a = add_pixel_noise(image, sigma, np.random.default_rng(7)).astype(float) - 128.0
    # Rounding to integers adds a uniform(-0.5, 0.5) error: variance sigma^2 + 1/12.
    assert abs(a.std() - math.sqrt(sigma**2 + 1.0 / 12.0)) < 0.02
    assert abs(a.mean()) < 0.02
    for c in range(3):  # every channel gets the noise (not only the first)
        assert abs(a[..., c].std() - a.std()) < 0.05
    b = add_pixel_noise(image, sigma, np.random.default_rng(7)).astype(float) - 128.0
    assert np.array_equal(a, b)
    c = add_pixel_noise(image, sigma, np.random.default_rng(8)).astype(float) - 128.0
    assert not np.array_equal(a, c)
    assert add_pixel_noise(image, 0.0, np.random.default_rng(7)) is image
    sat = add_pixel_noise(np.full((10, 10, 3), 255, np.uint8), 50.0, np.random.default_rng(1))
    assert sat.dtype == np.uint8
    assert sat.max() == 255


def test_marker_occlusion_hides_markers_from_both_cameras_for_its_duration():
    import dataclasses

    from sim_bridge.config import load_sim_config

    cfg = load_sim_config("sim_default.yaml")
    faults = dataclasses.replace(cfg.camera.faults, marker_occlusion_probability=0.3, marker_occlusion_frames=3,
                                 seed=4)
    cfg = dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, faults=faults))
    with SimWorld(cfg) as w:
        cam, last, rows = w.camera, -1, []
        for _ in range(round(1.0 / w.period)):
            w.tick()
            f = cam.latest()
            if f is not None and f.index != last:
                last = f.index
                rows.append((cam.occluded_markers, len(green_blobs(f.left)[0]), len(green_blobs(f.right)[0])))
        clean = cam.capture_now(apply_faults=False)
    assert len(green_blobs(clean.left)[0]) == 3  # the model is restored after each occluded render
    assert any(hidden for hidden, _, _ in rows)
    assert any(not hidden for hidden, _, _ in rows)
    for hidden, n_left, n_right in rows:
        assert n_left == n_right == 3 - len(hidden)
    # An occlusion lasts exactly marker_occlusion_frames frames (unless it is still running at the end).
    for k in range(3):
        runs, n = [], 0
        for hidden, _, _ in rows:
            if k in hidden:
                n += 1
            elif n:
                runs.append(n)
                n = 0
        assert all(r % 3 == 0 for r in runs), (k, runs)  # back-to-back occlusions add up in threes
