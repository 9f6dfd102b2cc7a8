"""End to end: rendered stereo frames in, needle estimates out (init, accuracy, occlusion, dropouts)."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.errors import InvalidImage, TimestampError
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from estimation.state import MarkerId, TrackStatus, ViewStatus
from estimation.synthetic import Blob, Capsule, project_detections, render_stereo, tissue_background
from planner import frames
from tests.estimation.helpers import facing_pose

DT = 0.04  # 25 Hz, the paper's stream


@pytest.fixture
def backgrounds() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    return tissue_background(640, 480, rng), tissue_background(640, 480, rng)


def _errors(est, T) -> tuple[np.ndarray, float]:
    return est.T_ee_needle[:3, 3] - T[:3, 3], float(np.degrees(frames.angle_between(est.T_ee_needle[:3, 2],
                                                                                       T[:3, 2])))


def test_starts_by_itself_and_meets_the_still_accuracy(rig: StereoRig, model: NeedleModel, config: EstimationConfig,
                                                       backgrounds) -> None:
    """Rendered frames of a still needle: automatic initialisation on frame 0, still after the dwell,
    and after 1 s the pose within the issue's targets (0.5 mm, 2 deg)."""
    rng = np.random.default_rng(0)
    for trial in range(4):
        T = facing_pose(rng)
        pipe = NeedlePipeline(rig, model, config)
        for k in range(26):
            est = pipe.process(*render_stereo(rig, model, T, backgrounds, rng=rng), k * DT)
            if k == 0:
                assert est.status is TrackStatus.TRACKING
                assert est.update.kind == "init"
        e, a = _errors(est, T)
        assert est.still, trial
        assert est.still_frames >= 10, trial
        assert np.linalg.norm(e) < 5e-4, (trial, e)
        assert a < 2.0, (trial, a)
        c = est.counters
        assert c.initialisations == 1
        assert c.full_frame_searches == 1
        assert c.lost_events == 0
        assert c.views_seen == 26 * 6


def test_tool_occlusion_and_spurious_blob_are_handled(rig: StereoRig, model: NeedleModel, config: EstimationConfig,
                                                      backgrounds) -> None:
    """A tool shaft sweeps across the needle in front of it while a green blob sits next to it: the
    hidden and partial marker views are counted and skipped, the blob is never used, tracking holds."""
    rng = np.random.default_rng(1)
    T = facing_pose(rng, tilt_std=0.15, lateral=0.0)
    c = T[:3, 3]
    blob = Blob(tuple(c + np.array([0.016, 0.004, 0.002])), 0.001)
    pipe = NeedlePipeline(rig, model, config)
    worst = 0.0
    for k in range(40):
        x = -0.02 + 0.04 * k / 39  # the shaft moves 40 mm sideways in 1.6 s, 8 mm in front of the needle
        tool = Capsule((c[0] + x, c[1] - 0.03, c[2] - 0.008), (c[0] + x + 0.004, c[1] + 0.03, c[2] - 0.008), 0.002)
        est = pipe.process(*render_stereo(rig, model, T, backgrounds, occluders=(tool,), blobs=(blob,), rng=rng),
                           k * DT)
        assert est.status is not TrackStatus.LOST
        if est.status is TrackStatus.TRACKING and k > 5:
            worst = max(worst, float(np.linalg.norm(est.T_ee_needle[:3, 3] - c)))
    cnt = est.counters
    assert cnt.views_hidden + cnt.views_partial > 0
    assert cnt.spurious_blobs + cnt.fragments > 0
    assert cnt.lost_events == 0
    assert cnt.initialisations == 1
    assert worst < 2e-3


def test_dropout_coasts_goes_lost_and_reinitialises(rig: StereoRig, model: NeedleModel, config: EstimationConfig,
                                                     backgrounds) -> None:
    rng = np.random.default_rng(2)
    T = facing_pose(rng)
    pipe = NeedlePipeline(rig, model, config)
    statuses = []
    for k in range(45):
        if 10 <= k < 30:  # 0.8 s without the needle (the view is blocked)
            left, right = backgrounds[0].copy(), backgrounds[1].copy()
        else:
            left, right = render_stereo(rig, model, T, backgrounds, rng=rng)
        est = pipe.process(left, right, k * DT)
        statuses.append(est.status)
        if est.status is TrackStatus.LOST:
            assert est.T_ee_needle is None
            assert est.covariance is None
            assert not est.still
    coast = [k for k, s in enumerate(statuses) if s is TrackStatus.COASTING]
    lost = [k for k, s in enumerate(statuses) if s is TrackStatus.LOST]
    assert coast[0] == 10
    assert len(coast) == int(np.ceil(config.filter.lost_timeout / DT)) - 1
    assert lost
    assert lost[0] == coast[-1] + 1
    assert lost[-1] == 29
    assert statuses[30] is TrackStatus.TRACKING  # re-initialised by itself on the first frame back
    cnt = est.counters
    assert cnt.lost_events == 1
    assert cnt.initialisations == 2
    assert cnt.init_failures >= 1
    e, _a = _errors(est, T)
    assert np.linalg.norm(e) < 2e-3


def test_marker_in_one_camera_only_keeps_tracking(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    rng = np.random.default_rng(3)
    T = facing_pose(rng)
    pipe = NeedlePipeline(rig, model, config)
    for k in range(30):
        hide = ((1, 2),) if k >= 5 else ()  # from frame 5 the right camera loses the tip
        est = pipe.process_detections(*project_detections(rig, model, T, rng=rng, hide=hide), k * DT)
        assert est.status is TrackStatus.TRACKING
    tip = est.observations[MarkerId.TIP]
    assert tip.left_status is ViewStatus.SEEN
    assert tip.right_status is ViewStatus.HIDDEN
    assert est.counters.one_camera_only == 25
    assert est.update.n_points == 5
    e, _ = _errors(est, T)
    assert np.linalg.norm(e) < 5e-4


def test_moving_needle_is_tracked_and_not_still(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    rng = np.random.default_rng(4)
    T0 = facing_pose(rng, lateral=0.0)
    pipe = NeedlePipeline(rig, model, config)
    err = []
    for k in range(60):
        t = k * DT
        c = T0[:3, 3] + np.array([0.01 * np.sin(np.pi * t), 0.006 * np.sin(2 * t), 0.008 * np.sin(1.3 * t)])
        T = frames.transform(frames.so3_exp(np.array([0.2 * np.sin(t), 0.0, 0.5 * t])) @ T0[:3, :3], c)
        est = pipe.process_detections(*project_detections(rig, model, T, rng=rng), t)
        assert est.status is TrackStatus.TRACKING
        assert not est.still
        if k >= 10:
            err.append(est.T_ee_needle[:3, 3] - c)
    rms = np.sqrt(np.mean(np.square(err), axis=0))
    assert np.all(rms[:2] < 2e-4)
    assert rms[2] < 1e-3
    assert est.counters.measurements_gated == 0


def test_pose_in_rc_and_the_needle_plane(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    T_rc_ee = frames.transform(frames.so3_exp(np.array([0.3, 2.8, -0.2])), np.array([0.02, -0.05, -0.03]))
    pipe = NeedlePipeline(rig, model, config, T_rc_ee=T_rc_ee)
    T = facing_pose(np.random.default_rng(5))
    est = pipe.process_detections(*project_detections(rig, model, T, sigma_px=0.0), 0.0)
    np.testing.assert_allclose(est.T_rc_needle, T_rc_ee @ est.T_ee_needle, atol=1e-15)
    p_rc = frames.apply(T_rc_ee, frames.apply(T, model.marker_points))
    assert np.abs(est.plane_rc.signed_distance(p_rc)).max() < 1e-6
    assert np.abs(est.plane_ee.signed_distance(frames.apply(T, model.marker_points))).max() < 1e-6


def test_bad_frames_raise(rig: StereoRig, model: NeedleModel, config: EstimationConfig, backgrounds) -> None:
    pipe = NeedlePipeline(rig, model, config)
    pipe.process(*backgrounds, 1.0)
    with pytest.raises(TimestampError, match="before"):
        pipe.process(*backgrounds, 0.5)
    with pytest.raises(InvalidImage, match="1280x960"):
        pipe.process(np.zeros((960, 1280, 3), np.uint8), backgrounds[1], 2.0)
    with pytest.raises(TimestampError, match="finite"):
        pipe.process(*backgrounds, float("inf"))


def test_from_files_builds_the_nominal_pipeline() -> None:
    from estimation.config import CONFIG_DIR

    pipe = NeedlePipeline.from_files(CONFIG_DIR / "camera_stereo_nominal.yaml")
    assert pipe.rig.baseline == pytest.approx(0.005)
    assert pipe.model.radius == pytest.approx(0.012)


def _still_accuracy(rig, model, config, trials: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis position errors and normal errors after 1 s of a still needle (projections, 0.3 px)."""
    rng = np.random.default_rng(seed)
    E, A = [], []
    for _ in range(trials):
        T = facing_pose(rng)
        pipe = NeedlePipeline(rig, model, config)
        for k in range(26):
            est = pipe.process_detections(*project_detections(rig, model, T, rng=rng), k * DT)
        assert est.still
        e, a = _errors(est, T)
        E.append(e)
        A.append(a)
    return np.array(E), np.array(A)


def test_still_accuracy_statistics(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    """The issue's targets over random face-on poses at 100-150 mm: <= 0.5 mm RMS and <= 2 deg RMS after
    1 s, the depth axis dominating (as in the paper's Fig. 6a)."""
    E, A = _still_accuracy(rig, model, config, trials=40, seed=10)
    rms = np.sqrt(np.mean(E**2, axis=0))
    assert np.sqrt(np.mean(np.sum(E**2, axis=1))) < 5e-4
    assert np.sqrt(np.mean(A**2)) < 2.0
    assert rms[2] > 3 * max(rms[0], rms[1])


@pytest.mark.slow
def test_still_accuracy_statistics_many(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    E, A = _still_accuracy(rig, model, config, trials=300, seed=11)
    rms = np.sqrt(np.mean(E**2, axis=0))
    assert np.sqrt(np.mean(np.sum(E**2, axis=1))) < 5e-4
    assert np.sqrt(np.mean(A**2)) < 2.0
    assert rms[2] > 3 * max(rms[0], rms[1])


def test_wrong_blob_inside_a_gate_is_caught_by_the_consistency_test(rig: StereoRig, model: NeedleModel,
                                                                      config: EstimationConfig) -> None:
    """The tail is hidden in the left image and a green speck sits 4 px from where it should be (inside
    its gate, marker-sized): the frame's reprojection chi-square fails, leave-one-out drops that view."""
    rng = np.random.default_rng(6)
    T = facing_pose(rng)
    pipe = NeedlePipeline(rig, model, config)
    for k in range(10):
        pipe.process_detections(*project_detections(rig, model, T, rng=rng), k * DT)
    u, v = rig.left.project(frames.apply(T, model.marker_points[:1]))[0]
    left, right = project_detections(rig, model, T, rng=rng, hide=((0, 0),), extra=((0, u + 4.0, v),))
    est = pipe.process_detections(left, right, 10 * DT)
    assert est.observations[MarkerId.TAIL].left_status is ViewStatus.REJECTED
    assert est.counters.inconsistent_fits == 1
    assert est.counters.views_dropped_by_consistency == 1
    assert est.update.n_points == 5
    assert est.update.accepted
    e, _ = _errors(est, T)
    assert np.linalg.norm(e) < 5e-4


@pytest.mark.parametrize("reacquire_timeout", [3.0, 0.0])
def test_lost_track_is_reacquired_from_two_markers(rig: StereoRig, model: NeedleModel, config: EstimationConfig,
                                                   reacquire_timeout: float) -> None:
    """A needle LOST while one marker is hidden (under the jaws) comes back from the other two in stereo."""
    import dataclasses

    cfg = dataclasses.replace(config, filter=dataclasses.replace(config.filter, reacquire_timeout=reacquire_timeout))
    rng = np.random.default_rng(11)
    T = facing_pose(rng)
    pipe = NeedlePipeline(rig, model, cfg)
    statuses = []
    for k in range(45):
        if k < 10:
            hide: tuple[tuple[int, int], ...] = ()
        elif k < 25:  # 0.6 s with nothing seen: LOST after 0.5 s
            hide = tuple((c, m) for c in (0, 1) for m in range(3))
        else:  # then the tail and tip only: the full-image search needs three markers
            hide = ((0, 1), (1, 1))
        est = pipe.process_detections(*project_detections(rig, model, T, rng=rng, hide=hide), k * DT)
        statuses.append(est.status)
    assert statuses[24] is TrackStatus.LOST
    assert est.counters.lost_events == 1
    assert est.counters.initialisations == 1
    if reacquire_timeout == 0.0:
        assert statuses[25:] == [TrackStatus.LOST] * 20
        assert est.counters.reacquisitions == 0
        return
    assert statuses[25:] == [TrackStatus.TRACKING] * 20
    assert est.counters.reacquisitions == 1
    e, _ = _errors(est, T)
    assert np.linalg.norm(e) < 2e-3
    assert est.observations[MarkerId.TIP].in_both
    assert est.observations[MarkerId.TAIL].in_both


def test_a_nudged_still_needle_restarts_the_batch(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    """A still needle nudged 0.3 mm (the jaws closing on it), too little to count as motion: the still-pose
    batch no longer fits one pose; it restarts instead of re-seeding the filter at a pose between the two."""
    rng = np.random.default_rng(12)
    T0 = facing_pose(rng)
    T1 = T0.copy()
    T1[:3, 3] += np.array([3e-4, 0.0, 0.0])
    pipe = NeedlePipeline(rig, model, config)
    for k in range(80):
        T = T0 if k < 40 else T1
        est = pipe.process_detections(*project_detections(rig, model, T, rng=rng), k * DT)
        if k == 39:
            assert est.still
            assert est.counters.batch_restarts == 0
    assert est.counters.batch_restarts >= 1
    assert est.counters.mirror_flips == 0
    e, _ = _errors(est, T1)
    assert np.linalg.norm(e) < 1.5e-4
