"""The tool's orange bands in images drawn with OpenCV (estimation/tool_features.py): detection near the
predicted pixels, association, and a named count for every case."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimation.errors import InvalidImage, InvalidInput
from estimation.lumped_error import LumpedErrorFilter
from estimation.state import ViewStatus
from estimation.tool_features import ToolFeatureDetector, ToolFeaturePrediction
from planner import frames
from tests.estimation.tool_scene import (
    BANDS,
    blank,
    correction,
    draw,
    render_bands,
    tool_points,
    true_pixels,
)

ELLIPSE = (9.0, 5.0)  # semi-axes of the drawn blobs [px]
AREA = math.pi * ELLIPSE[0] * ELLIPSE[1]  # their area [px^2]
UV = np.array([[200.0, 150.0], [320.5, 240.25], [440.75, 330.5]])  # three features, left image [px]
DISPARITY = 30.0  # right = left - 30 px (the parallel rig's features at ~130 mm)


@pytest.fixture
def tool(config):
    return config.tool


def _prediction(uv_left=UV, gate=12.0, area=AREA, in_view=None) -> ToolFeaturePrediction:
    uv = np.stack([uv_left, uv_left - [DISPARITY, 0.0]])
    n = uv.shape[1]
    return ToolFeaturePrediction(uv, np.full((2, n), gate), np.full((2, n), ELLIPSE[0]), np.full((2, n), area),
                                 np.ones((2, n), bool) if in_view is None else in_view)


def _images(rig, uv_left=UV, skip=()):
    """Both images with the features drawn at their pixels; `skip` = (camera, feature) views left out."""
    imgs = [blank(rig), blank(rig)]
    for ci in range(2):
        for i, uv in enumerate(uv_left):
            if (ci, i) not in skip:
                draw(imgs[ci], uv - [DISPARITY * ci, 0.0], ELLIPSE)
    return imgs


def test_all_features_seen_at_their_centroids(rig, tool) -> None:
    det = ToolFeatureDetector(rig, tool)
    left, right = _images(rig)
    obs = det.detect(left, right, _prediction(UV + np.array([2.0, -1.5])))  # the prediction 2.5 px off
    assert obs.seen.all()
    assert np.abs(obs.uv[0] - UV).max() < 0.1
    assert np.abs(obs.uv[1] - (UV - [DISPARITY, 0.0])).max() < 0.1
    assert obs.events == {"frames": 1, "views_seen": 6}
    assert det.counters.views_seen == 6


def test_distorted_pixels_become_ideal_pixels(distorted_rig, tool) -> None:
    """The blobs are found in the captured (distorted) images; the observations are ideal pixels."""
    det = ToolFeatureDetector(distorted_rig, tool)
    pred = _prediction()
    imgs = [blank(distorted_rig), blank(distorted_rig)]
    for ci, cam in enumerate((distorted_rig.left, distorted_rig.right)):
        for uv in cam.distort_normalised(cam.normalised(pred.uv[ci])):
            draw(imgs[ci], uv, ELLIPSE)
    obs = det.detect(imgs[0], imgs[1], pred)
    assert obs.seen.all()
    assert np.abs(obs.uv - pred.uv).max() < 0.15  # (the drawn ellipse is not distorted: ~0.05 px of shape bias)


def test_hidden_and_one_camera_only_are_counted(rig, tool) -> None:
    det = ToolFeatureDetector(rig, tool)
    left, right = _images(rig, skip={(1, 0), (0, 2), (1, 2)})  # feature 0 left only, feature 2 in neither
    obs = det.detect(left, right, _prediction())
    assert obs.statuses[0] == (ViewStatus.SEEN, ViewStatus.SEEN, ViewStatus.HIDDEN)
    assert obs.statuses[1] == (ViewStatus.HIDDEN, ViewStatus.SEEN, ViewStatus.HIDDEN)
    assert obs.events["one_camera_only"] == 1
    assert obs.events["views_hidden"] == 3
    assert obs.events["views_seen"] == 3


def test_a_spurious_blob_near_a_band_is_not_taken(rig, tool) -> None:
    det = ToolFeatureDetector(rig, tool)
    left, right = _images(rig)
    draw(left, UV[1] + [6.0, 19.0], (4.0, 3.0))  # inside feature 1's window, outside its 12 px gate
    draw(left, UV[0] + [-5.25, 9.09], (3.0, 3.0))  # inside feature 0's 12 px gate (10.5 px), beside its band
    draw(left, [600.0, 40.0], ELLIPSE)  # outside every window: never searched
    obs = det.detect(left, right, _prediction())
    assert obs.seen.all()
    assert np.abs(obs.uv[0] - UV).max() < 0.1  # the bands, not the spurious blobs
    assert obs.events["spurious_blobs"] == 2


def test_merged_partial_and_outside_views(rig, tool) -> None:
    det = ToolFeatureDetector(rig, tool)
    left, right = _images(rig, skip={(1, 1)})
    draw(left, UV[0] + [7.0, 4.0], ELLIPSE)  # a second orange blob fused with band 0: ~twice its area
    draw(right, UV[1] - [DISPARITY + 3.0, 0.0], (4.0, 3.0))  # band 1 mostly covered: a small piece shows
    in_view = np.ones((2, 3), bool)
    in_view[1, 2] = False  # predicted outside the right image
    obs = det.detect(left, right, _prediction(in_view=in_view))
    assert obs.statuses[0] == (ViewStatus.MERGED, ViewStatus.SEEN, ViewStatus.SEEN)
    assert obs.statuses[1] == (ViewStatus.SEEN, ViewStatus.PARTIAL, ViewStatus.OUTSIDE)
    assert obs.events["views_merged"] == 1
    assert obs.events["views_partial"] == 1
    assert obs.events["views_outside"] == 1
    assert obs.events["one_camera_only"] == 3


def test_two_bands_fused_into_one_blob_are_both_merged(rig, tool) -> None:
    """Seen along the shaft two bands can fuse: one blob between two predictions, no area known."""
    det = ToolFeatureDetector(rig, tool)
    uv = np.array([[300.0, 200.0], [316.0, 200.0]])
    left, right = blank(rig), blank(rig)
    for ci, img in enumerate((left, right)):
        draw(img, uv.mean(axis=0) - [DISPARITY * ci, 0.0], (14.0, 5.0), angle_deg=0.0)
    obs = det.detect(left, right, _prediction(uv, gate=12.0, area=np.nan))
    assert obs.statuses == ((ViewStatus.MERGED,) * 2, (ViewStatus.MERGED,) * 2)
    assert not obs.seen.any()


def test_bad_input_is_refused(rig, tool) -> None:
    det = ToolFeatureDetector(rig, tool)
    left, right = _images(rig)
    with pytest.raises(InvalidImage, match="640x480"):
        det.detect(left[:100], right, _prediction())
    with pytest.raises(InvalidInput, match=r"uv must have shape \(2, n, 2\)"):
        ToolFeaturePrediction(UV, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), np.ones((2, 3), bool))
    with pytest.raises(InvalidInput, match="gate_px must be >= 0"):
        ToolFeaturePrediction(np.stack([UV, UV]), -np.ones((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)),
                              np.ones((2, 3), bool))
    with pytest.raises(InvalidInput, match="must be finite"):
        ToolFeaturePrediction(np.stack([UV, UV * np.nan]), np.ones((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)),
                              np.ones((2, 3), bool))


def test_the_filter_converges_on_ray_cast_bands(rig, tool) -> None:
    """End to end: the filter predicts, the detector finds the ray-cast bands (crescents seen obliquely,
    their centroids 5-20 px off the centres' projections; 0.1 mm sleeves on a dark part, their
    camera-side end faces showing), the band model explains them."""
    p, axes = tool_points()
    T_true = correction((0.0015, -0.001, 0.002), (0.01, 0.02, -0.015))
    imgs = [render_bands(rig, ci, frames.apply(T_true, p), axes @ T_true[:3, :3].T, BANDS) for ci in range(2)]
    f = LumpedErrorFilter(rig, tool, BANDS)
    det = ToolFeatureDetector(rig, tool)
    for k in range(40):
        pred = f.predict_features(k * 0.04, p, axes)
        obs = det.detect(imgs[0], imgs[1], pred)
        c = f.update(k * 0.04, obs, p, axes)
    assert det.counters.views_seen == 6 * 40
    assert c.counters.features_gated == 0
    assert np.abs(obs.uv - true_pixels(rig, T_true, p, axes, BANDS)).max() < 0.1  # model = rendered centroid
    centre = p.mean(axis=0)
    assert np.linalg.norm(frames.apply(c.T_corr, centre) - frames.apply(T_true, centre)) < 0.05e-3
    assert np.linalg.norm(frames.apply(c.T_corr, p) - frames.apply(T_true, p), axis=1).max() < 0.1e-3
    # The roll about the shaft shows only through the clevis band, 2.2 mm off its axis: the detector's
    # ~0.05 px anti-aliasing bias there (the bands' edges against the dark part count more than against
    # the grey background) is ~0.4 deg.
    assert frames.rotation_angle(c.T_corr[:3, :3].T @ T_true[:3, :3]) < math.radians(0.6)
