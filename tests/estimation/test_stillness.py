"""The stillness decision (hysteresis on the markers' image motion) and the still-pose batch fit."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.errors import InvalidInput
from estimation.needle import NeedleModel
from estimation.state import StereoPoints
from estimation.stillness import StillnessDetector, StillPoseBatch
from planner import frames
from tests.estimation.helpers import facing_pose

DT = 0.04
SEEN = np.ones(3, dtype=bool)


def _points(rig: StereoRig, model: NeedleModel, T: np.ndarray, rng: np.random.Generator,
            sigma: float = 0.3) -> StereoPoints:
    ul, ur = rig.project_ideal(frames.apply(T, model.marker_points))
    return StereoPoints(ul + rng.normal(0, sigma, ul.shape), ur + rng.normal(0, sigma, ur.shape), SEEN, SEEN)


def _run(rig, model, config, poses, rng, filter_speed: float = 0.0) -> list[bool]:
    det = StillnessDetector(config.stillness)
    return [det.update(k * DT, _points(rig, model, T, rng), T[2, 3] / rig.left.fx, filter_speed)
            for k, T in enumerate(poses)]


def test_still_needle_becomes_still_after_the_dwell(rig, model, config: EstimationConfig) -> None:
    rng = np.random.default_rng(0)
    dwell_frames = int(np.ceil(0.9 * config.stillness.dwell / DT))
    for _ in range(30):
        T = facing_pose(rng)
        flags = _run(rig, model, config, [T] * 40, rng)
        assert not any(flags[:dwell_frames])  # never before a full window
        first = flags.index(True)
        assert first <= dwell_frames + 1
        assert all(flags[first:])  # and it stays still (no chatter)


def test_moving_needle_is_never_still(rig, model, config: EstimationConfig) -> None:
    """Drifting sideways at 3 mm/s (3x the enter threshold) in any direction of the image plane, or
    turning about the line of sight at 0.1 rad/s (the markers then move 1.2 mm/s)."""
    rng = np.random.default_rng(1)
    for k in range(20):
        T0 = facing_pose(rng)
        a = rng.uniform(0, 2 * np.pi)
        d = np.array([np.cos(a), np.sin(a), 0.0])
        if k % 2:
            poses = [frames.transform(T0[:3, :3], T0[:3, 3] + 0.003 * d * i * DT) for i in range(40)]
        else:
            axis = T0[:3, 3] / np.linalg.norm(T0[:3, 3])
            poses = [frames.transform(frames.so3_exp(0.1 * axis * i * DT) @ T0[:3, :3], T0[:3, 3])
                     for i in range(40)]
        assert not any(_run(rig, model, config, poses, rng))


def test_fast_depth_motion_is_caught_by_the_filter_speed(rig, model, config: EstimationConfig) -> None:
    """Toward the camera at 30 mm/s the image barely changes; the filter's speed says it moves."""
    rng = np.random.default_rng(5)
    T0 = facing_pose(rng, lateral=0.0)
    poses = [frames.transform(T0[:3, :3], T0[:3, 3] - np.array([0, 0, 0.03 * i * DT])) for i in range(40)]
    assert not any(_run(rig, model, config, poses, rng, filter_speed=0.03))


def test_hysteresis_stop_and_go(rig, model, config: EstimationConfig) -> None:
    """Still -> a slow drift between the enter and exit speeds keeps it still -> a real motion ends it."""
    rng = np.random.default_rng(2)
    T0 = facing_pose(rng, tilt_std=0.0)
    e = config.stillness
    drift = 0.5 * (e.speed_enter + e.speed_exit)  # 1.5 mm/s lateral: between the two thresholds
    poses, c = [], T0[:3, 3].copy()
    for i in range(90):
        if 30 <= i < 60:
            c = c + np.array([drift * DT, 0, 0])
        elif i >= 60:
            c = c + np.array([0.01 * DT, 0, 0])  # 10 mm/s: clearly moving
        poses.append(frames.transform(T0[:3, :3], c.copy()))
    flags = _run(rig, model, config, poses, rng)
    assert all(flags[15:60]), "entered still, and the slow drift did not end it"
    assert not any(flags[66:]), "the 10 mm/s motion ended it within 0.24 s"


def test_a_slow_drift_never_becomes_still(rig, model, config: EstimationConfig) -> None:
    rng = np.random.default_rng(3)
    T0 = facing_pose(rng, tilt_std=0.0)
    drift = 0.5 * (config.stillness.speed_enter + config.stillness.speed_exit)
    poses = [frames.transform(T0[:3, :3], T0[:3, 3] + np.array([drift * i * DT, 0, 0])) for i in range(60)]
    assert not any(_run(rig, model, config, poses, rng))


def test_batch_fit_of_a_still_needle(rig, model, config: EstimationConfig) -> None:
    """Fitting 25 frames at once: errors ~1/5 of one frame's; the covariance says so."""
    rng = np.random.default_rng(4)
    cfg = config.tracker
    errs, angs = [], []
    for _ in range(30):
        T = facing_pose(rng)
        batch = StillPoseBatch(rig, model, cfg.pixel_sigma, config.stillness.batch_frames, cfg.max_iterations,
                               cfg.alternative_tilt)
        for k in range(25):
            batch.add(k * DT, _points(rig, model, T, rng))
        start = frames.transform(frames.so3_exp(np.array([0.1, -0.1, 0.05])) @ T[:3, :3], T[:3, 3] + 0.002)
        fit = batch.estimate(start)
        assert fit is not None
        assert fit.well_determined
        assert batch.count == 25
        errs.append(fit.T_ee_needle[:3, 3] - T[:3, 3])
        angs.append(np.degrees(frames.angle_between(fit.T_ee_needle[:3, 2], T[:3, 2])))
    rms = np.sqrt(np.mean(np.square(errs), axis=0))
    assert rms[2] < 2.5e-4
    assert np.all(rms[:2] < 3e-5)
    assert np.sqrt(np.mean(np.square(angs))) < 1.5
    batch.keep_since(10 * DT)
    assert batch.count == 15


def test_bad_scale_is_refused(config: EstimationConfig) -> None:
    det = StillnessDetector(config.stillness)
    pts = StereoPoints(np.zeros((3, 2)), np.zeros((3, 2)), SEEN, SEEN)
    with pytest.raises(InvalidInput, match="metres_per_px"):
        det.update(0.0, pts, 0.0)
