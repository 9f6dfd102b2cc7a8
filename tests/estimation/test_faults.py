"""Bad input and faults on synthetic renders (docs/estimation.md, "Bad input and faults"): blown-out and
dark frames, the needle leaving the view, a second green object. Each gives a typed status, a counted
event and no jump of the pose (`fault_checks.worst_jump`). The MuJoCo versions are
tests/experiments/test_faults_on_renders.py."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimation.camera import StereoRig
from estimation.config import EstimationConfig, ExposureConfig
from estimation.exposure import Exposure, exposure
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from estimation.state import TrackStatus
from estimation.synthetic import Blob, render_stereo, tissue_background
from planner import frames
from tests.estimation.fault_checks import K_SIGMA, worst_jump
from tests.estimation.helpers import facing_pose

DT = 1.0 / 25.0
# configs/estimation.yaml's commented `exposure` section.
EXPOSURE = ExposureConfig(stride_px=4, clipped_level=250, overexposed_fraction=0.25, dark_percentile=99.0)


@pytest.fixture
def backgrounds():
    rng = np.random.default_rng(0)
    return tissue_background(640, 480, rng), tissue_background(640, 480, rng)


def scaled(image: np.ndarray, gain: float) -> np.ndarray:
    return np.clip(image.astype(np.float32) * gain, 0, 255).astype(np.uint8)


def with_exposure(config: EstimationConfig) -> EstimationConfig:
    return dataclasses.replace(config, exposure=EXPOSURE)


def test_exposure_verdicts(rig: StereoRig, model: NeedleModel, backgrounds) -> None:
    rng = np.random.default_rng(3)
    left, _ = render_stereo(rig, model, facing_pose(rng), backgrounds, rng=rng)
    assert exposure(left, EXPOSURE, 40) is Exposure.OK
    assert exposure(scaled(left, 3.0), EXPOSURE, 40) is Exposure.OVEREXPOSED
    assert exposure(scaled(left, 0.1), EXPOSURE, 40) is Exposure.UNDEREXPOSED
    assert exposure(np.full_like(left, 255), EXPOSURE, 40) is Exposure.OVEREXPOSED
    assert exposure(np.zeros_like(left), EXPOSURE, 40) is Exposure.UNDEREXPOSED


@pytest.mark.parametrize(("gain", "counter"), [(3.0, "frames_overexposed"), (0.1, "frames_underexposed")])
def test_bad_exposure_coasts_counts_and_does_not_jump(rig: StereoRig, model: NeedleModel, config: EstimationConfig,
                                                      backgrounds, gain: float, counter: str) -> None:
    rng = np.random.default_rng(4)
    T = facing_pose(rng)
    pipe = NeedlePipeline(rig, model, with_exposure(config))
    ests = []
    for k in range(20):
        left, right = render_stereo(rig, model, T, backgrounds, rng=rng)
        if 10 <= k < 14:  # 4 frames (0.16 s, below the lost timeout) blown out / dark; then back
            left, right = scaled(left, gain), scaled(right, gain)
        est = pipe.process(left, right, k * DT)
        ests.append(est)
        if 10 <= k < 14:
            assert est.status is TrackStatus.COASTING
    assert getattr(est.counters, counter) == 4
    assert est.status is TrackStatus.TRACKING
    assert est.counters.lost_events == 0
    assert worst_jump(ests, [T] * len(ests)) < K_SIGMA
    assert np.linalg.norm(est.T_ee_needle[:3, 3] - T[:3, 3]) < 2e-3


def test_a_long_blackout_goes_lost_and_reinitialises(rig: StereoRig, model: NeedleModel, config: EstimationConfig,
                                                     backgrounds) -> None:
    rng = np.random.default_rng(5)
    T = facing_pose(rng)
    pipe = NeedlePipeline(rig, model, with_exposure(config))
    statuses = []
    for k in range(30):
        left, right = render_stereo(rig, model, T, backgrounds, rng=rng)
        if 5 <= k < 20:  # 0.6 s: beyond the 0.5 s lost timeout
            left, right = scaled(left, 0.05), scaled(right, 0.05)
        est = pipe.process(left, right, k * DT)
        statuses.append(est.status)
    assert TrackStatus.LOST in statuses[5:20]
    assert est.status is TrackStatus.TRACKING
    assert est.counters.frames_underexposed == 15
    assert est.counters.lost_events == 1
    assert est.counters.initialisations == 2


def test_needle_leaving_the_view_coasts_then_goes_lost_without_a_jump(rig: StereoRig, model: NeedleModel,
                                                                      config: EstimationConfig, backgrounds) -> None:
    """The needle slides sideways at 100 mm/s out of the image (the right edge is ~50 mm off axis at 125 mm)."""
    rng = np.random.default_rng(6)
    T0 = facing_pose(rng, tilt_std=0.1, lateral=0.0)
    pipe = NeedlePipeline(rig, model, config)
    ests, truths = [], []
    for k in range(30):
        T = T0.copy()
        T[0, 3] += 0.1 * k * DT
        est = pipe.process(*render_stereo(rig, model, T, backgrounds, rng=rng), k * DT)
        ests.append(est)
        truths.append(T)
    c = est.counters
    assert c.needle_out_of_view > 0
    assert c.lost_events == 1
    assert est.status is TrackStatus.LOST
    assert worst_jump(ests, truths) < K_SIGMA
    for e, T in zip(ests, truths, strict=True):  # while it is reported, it is where the needle is
        if e.T_ee_needle is not None:
            assert np.linalg.norm(e.T_ee_needle[:3, 3] - T[:3, 3]) < 3e-3


@pytest.mark.parametrize("where", ["beside", "over_a_marker_gate"])
def test_a_second_green_object_is_not_taken_for_a_marker(rig: StereoRig, model: NeedleModel, config: EstimationConfig,
                                                         backgrounds, where: str) -> None:
    """A green sphere appears beside the needle, or drifts through a marker's search window."""
    rng = np.random.default_rng(7)
    T = facing_pose(rng, tilt_std=0.15, lateral=0.0)
    tail = frames.apply(T, model.marker_points)[0]
    pipe = NeedlePipeline(rig, model, config)
    ests = []
    for k in range(40):
        blobs: tuple[Blob, ...] = ()
        if k >= 10:
            if where == "beside":
                p = T[:3, 3] + np.array([0.018, -0.006, 0.003])
            else:  # from 3 mm beside the tail band to 1.2 mm from it, 2 mm behind the needle
                p = tail + np.array([0.003 - 0.0018 * (k - 10) / 29, 0.0, 0.002])
            blobs = (Blob(tuple(p), 0.0008),)
        ests.append(pipe.process(*render_stereo(rig, model, T, backgrounds, blobs=blobs, rng=rng), k * DT))
    c = ests[-1].counters
    if where == "over_a_marker_gate":  # seen in the search window, and not used (beside: never searched)
        assert c.spurious_blobs + c.fragments + c.views_merged + c.views_dropped_by_consistency > 0
    assert c.lost_events == 0
    # Where the sphere merges with the band, the band is not used: the filter coasts on the others.
    assert all(e.status is not TrackStatus.LOST for e in ests)
    assert worst_jump(ests, [T] * len(ests)) < K_SIGMA
    for e in ests[5:]:
        assert np.linalg.norm(e.T_ee_needle[:3, 3] - T[:3, 3]) < 2e-3


def test_a_second_green_object_at_start_up(rig: StereoRig, model: NeedleModel, config: EstimationConfig,
                                           backgrounds) -> None:
    """A green object in the scene from the first frame: the initialisation still picks the needle."""
    rng = np.random.default_rng(8)
    T = facing_pose(rng, tilt_std=0.15, lateral=0.0)
    blob = Blob(tuple(T[:3, 3] + np.array([-0.004, 0.016, 0.0])), 0.0008)
    pipe = NeedlePipeline(rig, model, config)
    for k in range(10):
        est = pipe.process(*render_stereo(rig, model, T, backgrounds, blobs=(blob,), rng=rng), k * DT)
    assert est.status is TrackStatus.TRACKING
    assert est.counters.spurious_blobs > 0
    assert est.counters.initialisations == 1
    assert np.linalg.norm(est.T_ee_needle[:3, 3] - T[:3, 3]) < 2e-3
