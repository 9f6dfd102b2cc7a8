"""experiments/video.py: GIF frames and size, overlays land on the right pixels, the arc follows the pinhole."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from estimation.camera import CameraIntrinsics
from estimation.needle import NeedleModel
from estimation.state import (
    MarkerDetection,
    MarkerId,
    MarkerObservation,
    NeedleEstimate,
    TrackerCounters,
    TrackStatus,
    ViewStatus,
)
from experiments import video
from experiments.video import RGB_GRASP, RGB_MARKER, Overlay, TrialVideo, overlay_from_estimate, render_frame
from planner.errors import ConfigError, InvalidInput

F_PX = 800.0  # [px] focal length of the nominal endoscope camera (configs/camera_stereo_nominal.yaml scale)
W, H = 640, 480
CAMERA = CameraIntrinsics(W, H, np.array([[F_PX, 0.0, (W - 1) / 2], [0.0, F_PX, (H - 1) / 2], [0.0, 0.0, 1.0]]))
# A 12 mm half-circle needle with the tail band 0.3 rad from the tail end (needle.yaml's shape, fixed here).
MODEL = NeedleModel(radius=0.012, wire_diameter=0.0008, arc_span=math.pi, marker_arc=(0.3, 1.6, 2.8),
                    band_length=0.003)


def estimate(T_ee_needle: np.ndarray | None, observations: tuple[MarkerObservation, ...] = ()) -> NeedleEstimate:
    status = TrackStatus.LOST if T_ee_needle is None else TrackStatus.TRACKING
    return NeedleEstimate(0.0, status, False, T_ee_needle, None, None, None, None, observations, None, 0,
                          TrackerCounters())


def facing_camera(centre_ee: tuple[float, float, float]) -> np.ndarray:
    """Needle pose with its plane normal pointing back at the camera (needle z = -camera z)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # half turn about x
    T[:3, 3] = centre_ee
    return T


def test_gif_has_the_kept_frames_at_the_scaled_size(tmp_path: Path) -> None:
    path = tmp_path / "trial_000.gif"
    rng = np.random.default_rng(0)
    with TrialVideo(path, fps=25.0, scale=0.5) as vid:
        for k in range(21):  # 25 fps -> every 2nd frame: frames 0, 2, ..., 20
            vid.add(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), k / 25.0, "follow", Overlay())
    with pytest.raises(RuntimeError, match="twice"):  # the context manager closed it
        vid.close()
    with Image.open(path) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == 11
        assert gif.size == (80, 60)
        assert gif.info["duration"] == 80  # 12.5 fps
        assert gif.info["loop"] == 0


def test_close_reports_what_it_wrote_and_bounds_the_frames(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(video, "MAX_FRAMES", 4)
    vid = TrialVideo(tmp_path / "t.gif", fps=10.0, scale=1.0)  # <= 12.5 fps: every frame kept
    for k in range(7):
        vid.add(np.zeros((30, 40, 3), np.uint8), k * 0.1, "grasp", Overlay(text=(f"frame {k}",)))
    info = vid.close()
    assert (info.frames, info.frames_over_limit, info.size, info.fps) == (4, 3, (40, 30), 10.0)
    with Image.open(info.path) as gif:
        assert gif.n_frames == 4
    with pytest.raises(RuntimeError):
        vid.add(np.zeros((30, 40, 3), np.uint8), 1.0, "grasp", Overlay())


def test_bad_inputs_name_what_is_allowed(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"video\.scale"):
        TrialVideo(tmp_path / "t.gif", scale=0.0)
    with pytest.raises(ConfigError, match=r"video\.path"):
        TrialVideo(tmp_path / "t.mp4")
    vid = TrialVideo(tmp_path / "t.gif")
    with pytest.raises(InvalidInput, match="uint8"):
        vid.add(np.zeros((30, 40, 3), np.float32), 0.0, "home", Overlay())
    vid.add(np.zeros((30, 40, 3), np.uint8), 0.0, "home", Overlay())
    with pytest.raises(InvalidInput, match="40x30"):
        vid.add(np.zeros((32, 40, 3), np.uint8), 0.04, "home", Overlay())
    with pytest.raises(InvalidInput, match="markers_uv"):
        Overlay(markers_uv=np.zeros((2, 3)))


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_an_overlay_point_changes_its_pixel_and_nothing_far_away(scale: float) -> None:
    black = np.zeros((H, W, 3), np.uint8)
    marker, grasp = (400.0, 300.0), (200.0, 350.0)
    out = render_frame(black, 1.0, "follow", Overlay(markers_uv=[marker], grasp_uv=grasp), scale)
    assert out.shape == (round(H * scale), round(W * scale), 3)
    u, v = round(marker[0] * scale), round(marker[1] * scale)
    assert np.abs(out[v, u].astype(int) - RGB_MARKER).max() <= 40  # the filled centre dot (anti-aliased)
    gu, gv = round(grasp[0] * scale), round(grasp[1] * scale)
    assert np.abs(out[gv, gu].astype(int) - RGB_GRASP).max() <= 40
    # Away from both (and from the text box at the top left) the frame stays black.
    assert not out[v, u + round(20 * scale)].any()
    assert not out[round(100 * scale), round(600 * scale)].any()
    # The control: without the overlay, the same pixel is untouched.
    assert not render_frame(black, 1.0, "follow", Overlay(), scale)[v, u].any()


def test_arc_of_a_needle_facing_the_camera_lands_where_the_pinhole_says() -> None:
    c = (0.010, -0.005, 0.120)  # [m] needle centre in ee
    ov = overlay_from_estimate(estimate(facing_camera(c)), MODEL, CAMERA, arc_samples=25)
    assert ov.arc_uv is not None
    assert ov.arc_uv.shape == (25, 2)
    # The pinhole by hand: the arc is a circle of f r / Z px about the centre's image.
    centre_uv = np.array([F_PX * c[0] / c[2] + (W - 1) / 2, F_PX * c[1] / c[2] + (H - 1) / 2])
    r_px = F_PX * MODEL.radius / c[2]
    np.testing.assert_allclose(np.linalg.norm(ov.arc_uv - centre_uv, axis=1), r_px, rtol=1e-12)
    # Needle-frame angle theta -> ee (r cos theta, -r sin theta) because the needle faces the camera.
    a0, a1 = -MODEL.marker_arc[0], MODEL.arc_span - MODEL.marker_arc[0]
    for theta, uv in ((a0, ov.arc_uv[0]), (a1, ov.arc_uv[-1]), (0.5 * (a0 + a1), ov.arc_uv[12])):
        np.testing.assert_allclose(uv, centre_uv + r_px * np.array([math.cos(theta), -math.sin(theta)]), atol=1e-9)


def test_arc_through_a_distorted_lens_matches_opencv() -> None:
    dist = np.array([-0.2, 0.05, 0.001, -0.002, 0.0])
    cam = CameraIntrinsics(W, H, CAMERA.K, dist)
    T = facing_camera((-0.015, 0.01, 0.1))
    ov = overlay_from_estimate(estimate(T), MODEL, cam, arc_samples=9)
    p_ee = MODEL.arc_points(9) @ T[:3, :3].T + T[:3, 3]
    uv, _ = cv2.projectPoints(p_ee, np.zeros(3), np.zeros(3), CAMERA.K, dist)
    np.testing.assert_allclose(ov.arc_uv, uv.reshape(-1, 2), atol=1e-6)


def test_overlay_from_estimate_takes_markers_and_the_grasp() -> None:
    seen = MarkerObservation(MarkerId.TAIL, MarkerDetection(100.5, 50.25, 40, (95, 45, 10, 10)), None,
                             ViewStatus.SEEN, ViewStatus.HIDDEN)
    partial = MarkerObservation(MarkerId.MIDDLE, MarkerDetection(10.0, 20.0, 5, (8, 18, 4, 4)), None,
                                ViewStatus.PARTIAL, ViewStatus.HIDDEN)
    hidden = MarkerObservation(MarkerId.TIP, None, None, ViewStatus.HIDDEN, ViewStatus.HIDDEN)
    T_ee_grasp = np.eye(4)
    T_ee_grasp[:3, :3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]  # jaws (z) along camera +x
    T_ee_grasp[:3, 3] = [0.0, 0.0, 0.1]
    ov = overlay_from_estimate(estimate(None, (seen, partial, hidden)), MODEL, CAMERA, T_ee_grasp,
                               text=("plan: optimal",), jaw_segment_m=0.005)
    np.testing.assert_array_equal(ov.markers_uv, [[100.5, 50.25]])
    np.testing.assert_array_equal(ov.unused_markers_uv, [[10.0, 20.0]])
    assert ov.arc_uv is None  # LOST: no pose, no arc
    np.testing.assert_allclose(ov.grasp_uv, [(W - 1) / 2, (H - 1) / 2], atol=1e-9)
    np.testing.assert_allclose(ov.jaw_uv, [(W - 1) / 2 + F_PX * 0.005 / 0.1, (H - 1) / 2], atol=1e-9)
    assert ov.text == ("estimate: lost", "plan: optimal")
