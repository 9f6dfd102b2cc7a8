"""A partly covered band's centroid from its visible end (estimation/partial.py): synthetic occlusion with
a known answer (the band's true projected centre)."""

from __future__ import annotations

import dataclasses

import numpy as np

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from estimation.prediction import predict_markers
from estimation.state import ViewStatus
from estimation.synthetic import Capsule, render_stereo, tissue_background
from estimation.tracking import MarkerTracker
from planner import frames
from tests.estimation.helpers import facing_pose

# The tracking prior of a still needle: 0.2 mm and 5 mrad standard deviations.
PRIOR = np.diag([2e-4**2] * 3 + [5e-3**2] * 3)


def _cover(model: NeedleModel, T: np.ndarray, marker: int, start: float) -> Capsule:
    """A tool shaft 3 mm in front of the needle across the band, from `start` (of its length) to past its end."""
    a0, a1 = model.band_angles(marker)
    a = a0 + (a1 - a0) * (start + 0.5 * (1.0 - start) + 0.15)
    p = frames.apply(T, model.points_at(np.array([a])))[0]
    t = T[:3, :3] @ np.array([-np.sin(a), np.cos(a), 0.0])
    across = np.cross(t, T[:3, :3] @ np.array([0.0, 0.0, 1.0]))
    r = 0.5 * (1.0 - start) * model.band_length + 0.15 * model.band_length
    p = p - np.array([0.0, 0.0, 0.003])
    return Capsule(tuple(p - 0.01 * across), tuple(p + 0.01 * across), r)


def test_a_band_half_under_a_tool_gets_its_true_centre(rig: StereoRig, model: NeedleModel,
                                                       config: EstimationConfig) -> None:
    cfg = dataclasses.replace(config.tracker, partial_correction=True, partial_max_sigma_px=1.5)
    tracker = MarkerTracker(rig, model, config.detector, cfg)
    plain = MarkerTracker(rig, model, config.detector, config.tracker)
    rng = np.random.default_rng(0)
    bg = (tissue_background(640, 480, rng), tissue_background(640, 480, rng))
    errs_fixed, errs_naive, n_fixed = [], [], 0
    for _ in range(6):
        T = facing_pose(rng, tilt_std=0.2, lateral=0.005)
        for marker in (0, 2):
            tool = _cover(model, T, marker, 0.45)  # ~55 % of the band covered, from one end
            left, right = render_stereo(rig, model, T, bg, occluders=(tool,), rng=rng)
            pred = predict_markers(rig, model, T, PRIOR, config.tracker)
            truth = rig.project_ideal(frames.apply(T, model.marker_points))[0][marker]  # left, no distortion
            o0 = plain.track(left, right, pred).observations[marker]
            if o0.left is None:
                continue
            errs_naive.append(float(np.hypot(o0.left.u - truth[0], o0.left.v - truth[1])))
            fixed = tracker.track(left, right, pred)
            o = fixed.observations[marker]
            if o.left_status is ViewStatus.SEEN:
                n_fixed += 1
                errs_fixed.append(float(np.hypot(o.left.u - truth[0], o.left.v - truth[1])))
    assert fixed.events["views_partial_corrected"] >= 1
    assert len(errs_naive) >= 6  # the set-up does cover the bands
    assert n_fixed >= len(errs_naive) // 2
    assert np.median(errs_naive) > 3.0  # the blob centroid is off by ~ a quarter band (and still SEEN)
    assert max(errs_fixed) < 1.0
    assert np.median(errs_fixed) < 0.5


def test_a_band_cut_at_both_ends_is_not_corrected(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    """Both ends of the band covered (two tools): no visible true end, so the centre is not determined."""
    cfg = dataclasses.replace(config.tracker, partial_correction=True, partial_max_sigma_px=1.5)
    tracker = MarkerTracker(rig, model, config.detector, cfg)
    rng = np.random.default_rng(1)
    bg = (tissue_background(640, 480, rng), tissue_background(640, 480, rng))
    T = facing_pose(rng, tilt_std=0.1, lateral=0.0)
    tools = (_cover(model, T, 1, 0.7), _cover_start(model, T, 1, 0.3))
    left, right = render_stereo(rig, model, T, bg, occluders=tools, rng=rng)
    frame = tracker.track(left, right, predict_markers(rig, model, T, PRIOR, config.tracker))
    assert frame.observations[1].left is not None  # the middle of the band is seen ...
    assert frame.events["views_partial_corrected"] == 0  # ... and not corrected


def _cover_start(model: NeedleModel, T: np.ndarray, marker: int, stop: float) -> Capsule:
    """`_cover` mirrored: from before the band's start to `stop` (of its length)."""
    a0, a1 = model.band_angles(marker)
    a = a0 + (a1 - a0) * (0.5 * stop - 0.15)
    p = frames.apply(T, model.points_at(np.array([a])))[0]
    t = T[:3, :3] @ np.array([-np.sin(a), np.cos(a), 0.0])
    across = np.cross(t, T[:3, :3] @ np.array([0.0, 0.0, 1.0]))
    r = 0.5 * stop * model.band_length + 0.15 * model.band_length
    p = p - np.array([0.0, 0.0, 0.003])
    return Capsule(tuple(p - 0.01 * across), tuple(p + 0.01 * across), r)
