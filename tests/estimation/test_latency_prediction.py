"""Latency-aware estimates: `NeedleEstimate.predicted_to` is the filter's own prediction, and exact for a
needle moving at constant linear and angular velocity (docs/estimation.md#latency-aware-estimates)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.errors import TimestampError
from estimation.kalman import NeedleKalmanFilter
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from estimation.state import NeedleEstimate, TrackerCounters, TrackStatus
from estimation.synthetic import project_detections
from planner import frames
from tests.estimation.helpers import facing_pose

DT = 0.04  # 25 Hz


def _truth(T0: np.ndarray, v: np.ndarray, w: np.ndarray, t: float) -> np.ndarray:
    """A constant twist in ee about the needle centre: c(t) = c0 + v t, R(t) = exp(w t) R0."""
    return frames.transform(frames.so3_exp(w * t) @ T0[:3, :3], T0[:3, 3] + v * t)


def test_prediction_is_exact_for_a_constant_velocity_needle() -> None:
    T0 = frames.transform(frames.so3_exp(np.array([3.0, 0.2, 0.1])), np.array([0.01, -0.005, 0.12]))
    v, w = np.array([0.02, -0.01, 0.005]), np.array([0.3, -0.2, 0.6])
    T_rc_ee = frames.transform(frames.rot_x(2.5), np.array([0.05, -0.02, -0.1]))
    est = NeedleEstimate(1.0, TrackStatus.TRACKING, False, T0, T_rc_ee @ T0, np.eye(6) * 1e-8, v, w, (), None, 0,
                         TrackerCounters())
    for latency in (0.04, 0.1, 0.2, 0.5):
        p = est.predicted_to(1.0 + latency)
        T = _truth(T0, v, w, latency)
        np.testing.assert_allclose(p.T_ee_needle, T, atol=1e-14)
        np.testing.assert_allclose(p.T_rc_needle, T_rc_ee @ T, atol=1e-14)
        assert p.timestamp == 1.0
        assert p.pose_time == 1.0 + latency
        assert p.time_of_pose == 1.0 + latency
        assert p.status is TrackStatus.TRACKING
    # Predicting in two steps is predicting in one (a constant twist composes).
    np.testing.assert_allclose(est.predicted_to(1.1).predicted_to(1.3).T_ee_needle, est.predicted_to(1.3).T_ee_needle,
                               atol=1e-14)
    with pytest.raises(TimestampError, match="before"):
        est.predicted_to(0.9)
    lost = dataclasses.replace(est, status=TrackStatus.LOST, T_ee_needle=None, T_rc_needle=None)
    assert lost.predicted_to(2.0) is lost


def test_prediction_equals_the_filters_own(config: EstimationConfig) -> None:
    """Pose and covariance of a predicted estimate are those of the filter predicted to the same time."""
    kf = NeedleKalmanFilter(config.filter)
    T0 = frames.transform(frames.so3_exp(np.array([3.0, 0.2, 0.1])), np.array([0.01, -0.005, 0.12]))
    kf.initialise(0.0, T0, np.diag([1e-8, 1e-8, 4e-8, 1e-4, 1e-4, 4e-5]))
    for k, T in enumerate([_truth(T0, np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.2, 0.0]), k * DT)
                           for k in range(1, 6)]):
        kf.predict((k + 1) * DT)
        assert kf.update(T, np.eye(6) * 1e-8)[0]
    est = NeedleEstimate(kf.time, TrackStatus.TRACKING, False, kf.pose, None, kf.pose_covariance, kf.velocity,
                         kf.angular_velocity, (), None, 0, TrackerCounters(), kf.covariance, kf.process_noise)
    p = est.predicted_to(kf.time + 0.2)
    kf.predict(kf.time + 0.2)
    np.testing.assert_allclose(p.T_ee_needle, kf.pose, atol=1e-15)
    np.testing.assert_allclose(p.covariance, kf.pose_covariance, rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(p.state_covariance, kf.covariance, rtol=1e-12, atol=1e-20)
    assert np.trace(p.covariance) > np.trace(est.covariance)  # the prediction grows the covariance


def test_pipeline_estimate_predicted_over_the_latency_meets_the_truth(rig: StereoRig, model: NeedleModel,
                                                                      config: EstimationConfig) -> None:
    """A needle moving at constant velocity, noise-free marker detections: the pipeline's estimate of the
    last frame, predicted 0.1 s and 0.2 s ahead (a camera latency), is where the needle then is."""
    rng = np.random.default_rng(3)
    T0 = facing_pose(rng)
    T0[:3, :3] = frames.so3_exp(np.array([0.6, 0.0, 0.0])) @ T0[:3, :3]  # tilted: well observed
    v, w = np.array([0.01, -0.006, 0.003]), np.array([0.05, -0.1, 0.3])
    pipe = NeedlePipeline(rig, model, config)
    for k in range(75):  # 3 s: the velocities converge
        est = pipe.process_detections(*project_detections(rig, model, _truth(T0, v, w, k * DT), sigma_px=0.0),
                                      k * DT)
        assert est.status is TrackStatus.TRACKING
    assert not est.still
    for latency in (0.1, 0.2):
        p = est.predicted_to(est.timestamp + latency)
        T = _truth(T0, v, w, est.timestamp + latency)
        assert np.linalg.norm(p.T_ee_needle[:3, 3] - T[:3, 3]) < 2e-5  # 0.02 mm, against 1-2 mm moved
        assert np.degrees(frames.rotation_angle(p.T_ee_needle[:3, :3] @ T[:3, :3].T)) < 0.05
        # Without the prediction the estimate lags by the motion over the latency.
        assert np.linalg.norm(est.T_ee_needle[:3, 3] - T[:3, 3]) > 0.9 * np.linalg.norm(v) * latency
