"""Green-marker detection on synthetic rendered frames (textured background, noise, tool, spurious blob)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.errors import InvalidImage
from estimation.markers import MarkerDetector, merge_rois
from estimation.needle import NeedleModel
from estimation.state import DetectionFlag
from estimation.synthetic import Blob, Capsule, render_view, tissue_background
from planner import frames

T_NEEDLE = frames.transform(frames.so3_exp(np.array([2.9, 0.25, 0.4])), np.array([0.004, 0.002, 0.125]))


@pytest.fixture
def scene(rig: StereoRig, model: NeedleModel, config: EstimationConfig):
    rng = np.random.default_rng(0)
    bg = tissue_background(640, 480, rng)
    truth = rig.left.project(frames.apply(T_NEEDLE, model.marker_points))
    return MarkerDetector(config.detector), bg, truth, rng


def _match(dets, truth):
    uv = np.array([[d.u, d.v] for d in dets])
    idx = [int(np.argmin(np.linalg.norm(uv - t, axis=1))) for t in truth]
    return idx, uv[idx] - truth


def test_three_bands_found_with_sub_pixel_centroids(scene, rig: StereoRig, model: NeedleModel) -> None:
    det, bg, truth, rng = scene
    errs = []
    for _ in range(10):  # ten noise draws
        img = render_view(rig.left, np.eye(4), model, T_NEEDLE, bg, rng=rng)
        dets = det.detect(img)
        assert len(dets) == 3
        _, e = _match(dets, truth)
        errs.append(e)
        assert all(d.flags == DetectionFlag.NONE for d in dets)
    e = np.concatenate(errs)
    assert np.abs(e).max() < 0.35
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.2


def test_partly_hidden_band_shrinks_and_spurious_blob_is_reported(scene, rig: StereoRig,
                                                                   model: NeedleModel) -> None:
    det, bg, truth, rng = scene
    clean = det.detect(render_view(rig.left, np.eye(4), model, T_NEEDLE, bg, rng=rng))
    tip = frames.apply(T_NEEDLE, model.marker_points)[2]
    # A 2 mm tool shaft across the tip band, just in front of it; a green blob elsewhere.
    tool = Capsule(tuple(tip + np.array([-0.01, -0.012, -0.01])), tuple(tip + np.array([0.01, 0.012, -0.01])), 0.001)
    blob = Blob((-0.02, -0.012, 0.13), 0.0012)
    img = render_view(rig.left, np.eye(4), model, T_NEEDLE, bg, occluders=(tool,), blobs=(blob,), rng=rng)
    dets = det.detect(img)
    blob_uv = rig.left.project(np.array([blob.p]))[0]
    spurious = [d for d in dets if np.hypot(d.u - blob_uv[0], d.v - blob_uv[1]) < 2.0]
    assert len(spurious) == 1
    near_tip = [d for d in dets if np.hypot(d.u - truth[2, 0], d.v - truth[2, 1]) < 15.0]
    area_clean = next(d.area for d in clean if np.hypot(d.u - truth[2, 0], d.v - truth[2, 1]) < 2.0)
    assert near_tip, "the visible part of the tip band is still green"
    assert sum(d.area for d in near_tip) < 0.8 * area_clean


def test_windows_find_the_same_blobs(scene, rig: StereoRig, model: NeedleModel) -> None:
    det, bg, truth, rng = scene
    img = render_view(rig.left, np.eye(4), model, T_NEEDLE, bg, rng=rng)
    full = det.detect(img)
    rois = merge_rois([(int(u) - 20, int(v) - 20, int(u) + 21, int(v) + 21) for u, v in truth])
    win = det.detect(img, rois)
    key = sorted((round(d.u, 9), round(d.v, 9), d.area) for d in full)
    assert key == sorted((round(d.u, 9), round(d.v, 9), d.area) for d in win)
    # A window cutting a band flags it.
    u, v = truth[0]
    cut = det.detect(img, [(int(u) - 2, int(v) - 20, int(u) + 20, int(v) + 20)])
    assert cut
    assert cut[0].flags & DetectionFlag.ROI_BORDER


def test_rgb_order_and_image_border(scene, rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    det, bg, _truth, _rng = scene
    img = render_view(rig.left, np.eye(4), model, T_NEEDLE, bg, noise_sigma=0.0)
    import dataclasses

    rgb = MarkerDetector(dataclasses.replace(config.detector, colour_order="rgb"))
    a = sorted((d.u, d.v) for d in det.detect(img))
    b = sorted((d.u, d.v) for d in rgb.detect(cv2.cvtColor(img, cv2.COLOR_BGR2RGB)))
    np.testing.assert_allclose(a, b)
    # Shift the needle so that its tail band leaves the image through the left border.
    T = T_NEEDLE.copy()
    tail = frames.apply(T_NEEDLE, model.marker_points)[0]
    T[0, 3] -= (tail[0] / tail[2] + 319.5 / 800.0) * tail[2]
    dets = det.detect(render_view(rig.left, np.eye(4), model, T, bg, noise_sigma=0.0))
    assert any(d.flags & DetectionFlag.IMAGE_BORDER for d in dets)


def test_rejects_bad_images(scene) -> None:
    det = scene[0]
    with pytest.raises(InvalidImage, match="uint8"):
        det.detect(np.zeros((480, 640, 3), np.float32))
    with pytest.raises(InvalidImage, match=r"\(H, W, 3\)"):
        det.detect(np.zeros((480, 640), np.uint8))
    with pytest.raises(InvalidImage, match="numpy array"):
        det.detect([[0]])  # type: ignore[arg-type]
