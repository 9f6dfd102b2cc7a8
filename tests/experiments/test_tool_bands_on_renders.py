"""The tool bands' model and detector on MuJoCo renders (issue 15): no reality gap, the sim's TRUE rig.

sim_default.yaml with ``arm.tool_bands`` rendered as the tool-feedback trials render (sim_bench_dvrk_tool.yaml:
no multisampling, no shadows; no pixel noise here). For four arm configurations the detector is handed the
prediction at the TRUE pose (``T_corr = I``: without a gap the nominal chain is the truth) and its centroids
are compared with the visible-band model's (`estimation.tool_bands.band_images`). Measured (24 views): residuals
0.09 px RMS per coordinate, 0.19 px max, mean 0.015 px; blob areas 0.98-1.01 x the model's. Without the bands'
end faces the model was 0.58 px off on average (0.67 px max; mean (-0.29, -0.49) px), the camera-side face
being ~5 % of a band's image at its end (~7 s).
"""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import numpy as np
import pytest

from estimation.config import EstimationConfig
from estimation.lumped_error import feature_model
from estimation.state import ViewStatus
from estimation.tool_bands import ToolBands, band_images
from estimation.tool_features import ToolFeatureDetector, ToolFeaturePrediction
from planner.frames import apply, inverse

# Joint vectors [rad, rad, m, rad, rad, rad] with every band in both images, none covered.
QS = ((0.0, 0.0, 0.14, 0.0, 0.0, 0.0), (0.05, 0.0, 0.14, 0.8, 0.3, -0.3), (0.1, -0.08, 0.15, 1.5, 0.5, 0.2),
      (-0.05, -0.05, 0.145, 2.5, -0.3, 0.4))
GATE_PX = 10.0


@pytest.fixture(scope="module")
def renders():
    from experiments.estimation_accuracy import true_rig
    from planner.kinematics import PSM
    from sim_bridge.config import load_sim_config
    from sim_bridge.world import SimWorld

    cfg = load_sim_config("sim_default.yaml")
    assert cfg.reality_gap.is_zero
    cfg = dataclasses.replace(cfg, arm=dataclasses.replace(cfg.arm, tool_bands=True),
                              camera=dataclasses.replace(cfg.camera, msaa_samples=0, shadows=False))
    out = []
    with SimWorld(cfg) as world:
        psm = PSM(world.params)
        for q in QS:
            world.reset()
            world.arm.move_jp(np.array(q))
            while world.arm.is_busy():
                world.tick()
            world.run_for(0.2)
            gt = world.ground_truth
            T_ee_rc = inverse(gt.T_world_camera("left")) @ gt.T_world_rc()  # the optical frame (docs/frames.md)
            q_true = gt.q_true()
            p_ee = apply(T_ee_rc, psm.tool_feature_points(q_true))
            np.testing.assert_allclose(p_ee, apply(inverse(gt.T_world_camera("left")), gt.tool_feature_points_world()),
                                       atol=1e-9)
            frame = world.camera.capture_now(apply_faults=False)
            out.append((p_ee, psm.tool_feature_axes(q_true) @ T_ee_rc[:3, :3].T, frame.left, frame.right))
        feats = world.params.tool_features
        bands = ToolBands(np.array([f.length_m for f in feats]), np.array([f.diameter_m for f in feats]))
        return true_rig(cfg), bands, out


def _tool_config(colour_order: str = "rgb"):
    tool = EstimationConfig.from_yaml().tool
    assert tool is not None
    return dataclasses.replace(tool, detector=dataclasses.replace(tool.detector, colour_order=colour_order))


def _prediction(rig, bands: ToolBands, p_ee: np.ndarray, axes_ee: np.ndarray) -> ToolFeaturePrediction:
    img = band_images(rig, p_ee, axes_ee, bands)
    uv = feature_model(rig, np.eye(4), p_ee, p_ee.mean(axis=0), img.offset_px)[0]
    n = p_ee.shape[0]
    return ToolFeaturePrediction(uv, np.full((2, n), GATE_PX), img.extent_px, img.area_px, img.visible)


def _residuals(rig, bands: ToolBands, renders) -> tuple[np.ndarray, np.ndarray]:
    """Detected minus modelled centroids (views, 2) [px] and blob / model areas (views,)."""
    det = ToolFeatureDetector(rig, _tool_config())
    res, ratio = [], []
    for p_ee, axes_ee, left, right in renders:
        pred = _prediction(rig, bands, p_ee, axes_ee)
        obs = det.detect(left, right, pred)
        assert all(s is ViewStatus.SEEN for row in obs.statuses for s in row), obs.statuses
        res.append((obs.uv - pred.uv).reshape(-1, 2))
        for ci, image in enumerate((left, right)):
            for b in det.detector.detect(image, det.search_windows(pred, ci)):
                cam = (rig.left, rig.right)[ci]
                k = int(np.argmin(np.linalg.norm(pred.uv[ci] - cam.undistort(np.array([[b.u, b.v]])), axis=1)))
                ratio.append(b.area / pred.area_px[ci, k])
    return np.concatenate(res), np.array(ratio)


def test_detected_centroids_match_the_band_model(renders) -> None:
    rig, bands, views = renders
    res, ratio = _residuals(rig, bands, views)
    assert res.shape == (2 * 3 * len(QS), 2)
    assert np.abs(res).max() < 0.35  # measured 0.19 px
    assert np.sqrt((res**2).mean(axis=0)).max() < 0.15  # measured 0.09 px
    assert np.abs(res.mean(axis=0)).max() < 0.06  # measured 0.015 px: no bias left
    assert ratio.size == res.shape[0]
    assert np.all(np.abs(ratio - 1.0) < 0.05)  # measured 0.98-1.01: the area tests' reference is right


def test_without_the_end_faces_the_model_is_biased(renders) -> None:
    """The model as it was before the bands' end faces: its centroids sit 0.58 px off the renders on average
    (the face is at the band's end turned to the camera)."""
    rig, bands, views = renders
    flush = ToolBands(bands.length_m, bands.diameter_m, 0.0)
    res, _ = _residuals(rig, flush, views)
    assert np.sqrt((res**2).sum(axis=1)).mean() > 0.4


def test_the_detector_honours_the_colour_order(renders) -> None:
    """The sim's images are RGB (the trial sets ``colour_order: rgb``); read as BGR the orange is blue."""
    rig, bands, views = renders
    det = ToolFeatureDetector(rig, _tool_config("bgr"))
    for p_ee, axes_ee, left, right in views:
        obs = det.detect(left, right, _prediction(rig, bands, p_ee, axes_ee))
        assert not obs.seen.any()
