"""Automatic initialisation, identity, association, and the handled (counted) special cases."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from estimation.prediction import predict_markers
from estimation.state import MarkerDetection, MarkerId, ViewStatus
from estimation.synthetic import project_detections
from estimation.tracking import MarkerTracker
from planner import frames
from planner.errors import ConfigError
from tests.estimation.helpers import facing_pose


@pytest.fixture
def tracker(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> MarkerTracker:
    return MarkerTracker(rig, model, config.detector, config.tracker)


def _truth_uv(rig: StereoRig, model: NeedleModel, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return rig.project(frames.apply(T, model.marker_points))


def test_initialisation_names_the_markers(tracker: MarkerTracker, rig: StereoRig, model: NeedleModel) -> None:
    rng = np.random.default_rng(0)
    for _ in range(30):
        T = facing_pose(rng, tilt_std=0.6)
        left, right = project_detections(rig, model, T, rng=rng)
        order = rng.permutation(3)  # detections come in no particular order
        fr = tracker.initialise_from([left[i] for i in order], [right[i] for i in order])
        assert fr.init_fit is not None
        assert fr.init_fit.consistent
        ul, ur = _truth_uv(rig, model, T)
        for m in MarkerId:
            o = fr.observations[m]
            assert o.in_both
            assert np.hypot(o.left.u - ul[m, 0], o.left.v - ul[m, 1]) < 2.0
            assert np.hypot(o.right.u - ur[m, 0], o.right.v - ur[m, 1]) < 2.0
        assert np.degrees(frames.angle_between(fr.init_fit.normal, T[:3, 2])) < 40.0
        assert fr.events["full_frame_searches"] == 1


def test_initialisation_ignores_spurious_blobs(tracker: MarkerTracker, rig: StereoRig, model: NeedleModel) -> None:
    rng = np.random.default_rng(1)
    ok = 0
    for _ in range(20):
        T = facing_pose(rng)
        # Five green distractors per image at random places (not a consistent 3-D object).
        extra = tuple((c, rng.uniform(20, 620), rng.uniform(20, 460)) for c in (0, 1) for _ in range(5))
        left, right = project_detections(rig, model, T, rng=rng, extra=extra)
        fr = tracker.initialise_from(left, right)
        if fr.init_fit is None:
            assert fr.events["init_ambiguous"] + fr.events["init_failures"] == 1
            continue
        ok += 1
        assert fr.events["spurious_blobs"] == 10
        ul, _ = _truth_uv(rig, model, T)
        assert all(np.hypot(o.left.u - ul[o.marker, 0], o.left.v - ul[o.marker, 1]) < 2.0 for o in fr.observations)
    assert ok >= 18


def test_two_needles_are_ambiguous_not_guessed(tracker: MarkerTracker, rig: StereoRig, model: NeedleModel) -> None:
    rng = np.random.default_rng(2)
    T = facing_pose(rng, lateral=0.0)
    T2 = T.copy()
    T2[0, 3] += 0.03
    a = project_detections(rig, model, T, rng=rng)
    b = project_detections(rig, model, T2, rng=rng)
    fr = tracker.initialise_from(a[0] + b[0], a[1] + b[1])
    assert fr.init_fit is None
    assert fr.events["init_ambiguous"] == 1
    assert all(o.left_status is ViewStatus.UNKNOWN for o in fr.observations)


def test_too_few_markers_waits(tracker: MarkerTracker, rig: StereoRig, model: NeedleModel) -> None:
    T = facing_pose(np.random.default_rng(3))
    left, right = project_detections(rig, model, T, hide=((1, 2),))
    fr = tracker.initialise_from(left, right)
    assert fr.init_fit is None
    assert fr.events["init_failures"] == 1


def test_symmetric_marker_layout_is_refused(rig: StereoRig, config: EstimationConfig) -> None:
    sym = NeedleModel(0.012, 0.0008, np.pi, (0.35, np.pi / 2, np.pi - 0.35), 0.003)
    with pytest.raises(ConfigError, match="asymmetric"):
        MarkerTracker(rig, sym, config.detector, config.tracker)


def _prediction(rig, model, config, T, sigma=(2e-4, 2e-3)):
    P = np.diag([sigma[0] ** 2] * 3 + [sigma[1] ** 2] * 3)
    return predict_markers(rig, model, T, P, config.tracker)


def test_association_cases_are_handled_and_counted(tracker: MarkerTracker, rig: StereoRig, model: NeedleModel,
                                                    config: EstimationConfig) -> None:
    rng = np.random.default_rng(4)
    T = facing_pose(rng)
    pred = _prediction(rig, model, config, T)
    # Hidden: the middle marker is missing from the left image (the tool covers it).
    left, right = project_detections(rig, model, T, rng=rng, hide=((0, 1),))
    fr = tracker.associate(left, right, pred)
    mid = fr.observations[MarkerId.MIDDLE]
    assert mid.left_status is ViewStatus.HIDDEN
    assert mid.right_status is ViewStatus.SEEN
    assert fr.events["views_hidden"] == 1
    assert fr.events["one_camera_only"] == 1
    assert fr.points.n_points == 5
    assert not fr.points.seen_left[1]
    # Partial: the tail band in the right image is a third of its size.
    left, right = project_detections(rig, model, T, rng=rng)
    tail_r = min(right, key=lambda d: np.hypot(*(d.uv - pred[1].uv[0])))
    right = [dataclasses.replace(d, area=d.area // 3) if d is tail_r else d for d in right]
    fr = tracker.associate(left, right, pred)
    assert fr.observations[MarkerId.TAIL].right_status is ViewStatus.PARTIAL
    assert fr.events["views_partial"] == 1
    # Spurious blob far from the predictions: counted, not used.
    left, right = project_detections(rig, model, T, rng=rng, extra=((0, 40.0, 40.0),))
    fr = tracker.associate(left, right, pred)
    assert fr.events["spurious_blobs"] == 1
    assert fr.points.n_points == 6
    # Epipolar: the right tip centroid 4 px off its row (still inside the gate): one view rejected.
    left, right = project_detections(rig, model, T, rng=rng)
    tip_r = min(right, key=lambda d: np.hypot(*(d.uv - pred[1].uv[2])))
    right = [dataclasses.replace(d, v=d.v + 4.0) if d is tip_r else d for d in right]
    fr = tracker.associate(left, right, pred)
    tip = fr.observations[MarkerId.TIP]
    assert ViewStatus.REJECTED in (tip.left_status, tip.right_status)
    assert fr.events["epipolar_rejections"] == 1


def test_gate_keeps_a_blob_far_from_its_prediction_out(tracker: MarkerTracker, rig: StereoRig, model: NeedleModel,
                                                         config: EstimationConfig) -> None:
    rng = np.random.default_rng(5)
    T = facing_pose(rng)
    pred = _prediction(rig, model, config, T)
    left, right = project_detections(rig, model, T, rng=rng, hide=((0, 0),))
    # A green blob 30 px from where the hidden tail should be: outside its ~8 px gate.
    u, v = pred[0].uv[0]
    left = [*left, MarkerDetection(u + 30.0, v, left[0].area, (int(u) + 25, int(v) - 5, 10, 10))]
    fr = tracker.associate(left, right, pred)
    assert fr.observations[MarkerId.TAIL].left_status is ViewStatus.HIDDEN
    assert fr.events["spurious_blobs"] == 1


def test_area_tests_allow_for_an_uncertain_band_orientation(rig: StereoRig, model: NeedleModel,
                                                            config: EstimationConfig) -> None:
    # Bands painted on the 0.8 mm wire: 3 mm long, a band seen side-on is 3.75x the area of one seen end-on.
    painted = dataclasses.replace(model, band_diameter=0.0)
    tracker = MarkerTracker(rig, painted, config.detector, config.tracker)
    face_on = frames.transform(frames.so3_exp(np.array([np.pi, 0.0, 0.0])), np.array([0.0, 0.0, 0.12]))
    # Predicted: turned 1.3 rad about the radius through the middle marker (60 deg of arc from x), so that
    # the middle band points nearly along the line of sight; seen: face-on, the band side-on.
    radial = np.array([np.cos(np.pi / 3.0), np.sin(np.pi / 3.0), 0.0])
    turned = frames.transform(face_on[:3, :3] @ frames.so3_exp(1.3 * radial), face_on[:3, 3])
    seen = project_detections(rig, painted, face_on, sigma_px=0.0)
    tight = _prediction(rig, painted, config, turned)  # orientation known to 2 mrad
    mid = [min(seen[ci], key=lambda d: np.hypot(d.u - tight[ci].uv[1, 0], d.v - tight[ci].uv[1, 1]))
           for ci in (0, 1)]
    # Centroids at the predicted places: only the areas differ.
    dets = [[dataclasses.replace(mid[ci], u=float(tight[ci].uv[1, 0]), v=float(tight[ci].uv[1, 1]))] for ci in (0, 1)]
    assert dets[0][0].area > config.tracker.merged_area_ratio * tight[0].area_hi[1]  # the set-up is a test
    fr = tracker.associate(dets[0], dets[1], tight)
    assert fr.observations[MarkerId.MIDDLE].left_status is ViewStatus.MERGED
    # Orientation uncertain by 1 rad (two markers seen, or a fast turn): the same blob is plausible, SEEN.
    loose = _prediction(rig, painted, config, turned, sigma=(2e-4, 1.0))
    assert np.all(loose[0].area_hi >= tight[0].area_hi)
    assert np.all(loose[0].extent >= tight[0].extent)
    fr = tracker.associate(dets[0], dets[1], loose)
    assert fr.observations[MarkerId.MIDDLE].left_status is ViewStatus.SEEN
    for p in (tight[0], loose[0]):
        assert np.all(p.area_lo <= p.area)
        assert np.all(p.area <= p.area_hi)


def test_predicted_area_matches_a_rendered_band(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    """The predictor and the renderer use the same band width (`NeedleModel.band_width`)."""
    from estimation.markers import MarkerDetector
    from estimation.synthetic import render_stereo, tissue_background

    rng = np.random.default_rng(7)
    T = facing_pose(rng, tilt_std=0.2)
    bg = (tissue_background(640, 480, rng), tissue_background(640, 480, rng))
    left, _ = render_stereo(rig, model, T, bg, rng=rng)
    blobs = MarkerDetector(config.detector).detect(left)
    pred = _prediction(rig, model, config, T)[0]
    for i in range(3):
        b = min(blobs, key=lambda d: np.hypot(d.u - pred.uv[i, 0], d.v - pred.uv[i, 1]))
        assert 0.7 * pred.area[i] < b.area < 1.5 * pred.area[i]
