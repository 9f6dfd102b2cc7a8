"""The constant-velocity needle filter: analytic cases, NEES consistency, gating, coasting and LOST."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from estimation.camera import StereoRig
from estimation.config import EstimationConfig, FilterConfig
from estimation.errors import InvalidInput, TimestampError
from estimation.kalman import NeedleKalmanFilter
from estimation.needle import NeedleModel
from estimation.reprojection import PoseObservations
from estimation.state import StereoPoints, TrackStatus
from planner import frames
from tests.estimation.helpers import facing_pose

DT = 0.04  # 25 Hz


def _R_meas() -> np.ndarray:
    """A measurement covariance like the refinement's: depth and tilt worst, correlated."""
    A = np.diag([1e-4, 1e-4, 6e-4, 0.01, 0.01, 0.004])
    A[2, 3] = A[3, 2] = 0.3 * np.sqrt(A[2, 2] * A[3, 3])
    return A @ A.T


def test_prediction_is_the_constant_velocity_model(config: EstimationConfig) -> None:
    cfg = config.filter
    kf = NeedleKalmanFilter(cfg)
    T0 = frames.transform(frames.so3_exp(np.array([3.0, 0.2, 0.1])), np.array([0.01, -0.005, 0.12]))
    kf.initialise(0.0, T0, np.eye(6) * 1e-8)
    v, w = np.array([0.01, -0.02, 0.005]), np.array([0.1, -0.3, 0.2])
    kf._kf.x[6:9, 0] = v  # white-box: set a known velocity
    kf._kf.x[9:12, 0] = w
    P0 = kf.covariance
    kf.predict(0.1)
    np.testing.assert_allclose(kf.pose[:3, 3], T0[:3, 3] + v * 0.1, atol=1e-15)
    np.testing.assert_allclose(kf.pose[:3, :3], frames.so3_exp(w * 0.1) @ T0[:3, :3], atol=1e-12)
    # P' = F P F^T + Q with the discretised white-noise-acceleration Q.
    dt = 0.1
    F = np.eye(12)
    F[:6, 6:] = np.eye(6) * dt
    Q = np.zeros((12, 12))
    for i, q in ((0, cfg.accel_psd), (3, cfg.angular_accel_psd)):
        for k in range(3):
            a, b = i + k, i + k + 6
            Q[a, a], Q[a, b], Q[b, a], Q[b, b] = q * dt**3 / 3, q * dt**2 / 2, q * dt**2 / 2, q * dt
    np.testing.assert_allclose(kf.covariance, F @ P0 @ F.T + Q, atol=1e-15)


def test_converges_to_an_analytic_constant_velocity_track(config: EstimationConfig) -> None:
    """Noise-free pose measurements of a needle moving at constant linear and angular velocity: the filter
    recovers both velocities and the pose."""
    kf = NeedleKalmanFilter(config.filter)
    c0, v = np.array([0.0, 0.0, 0.12]), np.array([0.02, -0.01, 0.005])
    R0, w = frames.so3_exp(np.array([3.0, 0.1, 0.0])), np.array([0.2, 0.1, -0.4])
    Rm = np.eye(6) * 1e-10
    for k in range(60):
        t = k * DT
        T = frames.transform(frames.so3_exp(w * t) @ R0, c0 + v * t)
        if k == 0:
            kf.initialise(t, T, Rm)
            continue
        kf.predict(t)
        ok, _ = kf.update(T, Rm)
        assert ok
    np.testing.assert_allclose(kf.velocity, v, atol=1e-6)
    np.testing.assert_allclose(kf.angular_velocity, w, atol=1e-5)
    np.testing.assert_allclose(kf.pose, T, atol=1e-9)


def test_nees_within_chi_square_bounds_on_simulated_tracks(config: EstimationConfig) -> None:
    """Monte-Carlo tracks drawn from the filter's own model (white-noise acceleration, pose
    measurements with covariance R): the run-averaged NEES of the 12-D state lies in the two-sided 95 %
    chi-square interval at (about) 95 % of the time steps, and its overall mean is 12."""
    cfg = dataclasses.replace(config.filter, gate_probability=0.999999)
    rng = np.random.default_rng(0)
    runs, steps, n = 60, 60, 12
    Rm = _R_meas()
    Lr = np.linalg.cholesky(Rm)
    q = (cfg.accel_psd, cfg.angular_accel_psd)
    Qb = np.array([[DT**3 / 3, DT**2 / 2], [DT**2 / 2, DT]])
    Lq = [np.linalg.cholesky(qq * Qb) for qq in q]
    nees = np.zeros((runs, steps))
    for r in range(runs):
        kf = NeedleKalmanFilter(cfg)
        c = np.array([0.0, 0.0, 0.12])
        R = frames.so3_exp(np.array([np.pi, 0.0, 0.0]))
        v = rng.normal(0, cfg.initial_velocity_std, 3)
        w = rng.normal(0, cfg.initial_angular_velocity_std, 3)
        for k in range(steps):
            if k > 0:
                # Truth: exact discretisation of the continuous white-noise acceleration model.
                for axis in range(3):
                    dp, dv = Lq[0] @ rng.normal(size=2)
                    c[axis] += v[axis] * DT + dp
                    v[axis] += dv
                dth = np.zeros(3)
                for axis in range(3):
                    da, dw = Lq[1] @ rng.normal(size=2)
                    dth[axis] = w[axis] * DT + da
                    w[axis] += dw
                R = frames.so3_exp(dth) @ R
            nz = Lr @ rng.normal(size=6)
            T_meas = frames.transform(frames.so3_exp(nz[3:]) @ R, c + nz[:3])
            if k == 0:
                kf.initialise(0.0, T_meas, Rm)
                # The initial velocity prior matches the truth's draw.
            else:
                kf.predict(k * DT)
                ok, _ = kf.update(T_meas, Rm)
                assert ok
            e = np.concatenate([kf.pose[:3, 3] - c, frames.so3_log(kf.pose[:3, :3] @ R.T), kf.velocity - v,
                                kf.angular_velocity - w])
            nees[r, k] = e @ np.linalg.solve(kf.covariance, e)
    avg = nees.mean(axis=0)
    lo, hi = chi2.ppf(0.025, runs * n) / runs, chi2.ppf(0.975, runs * n) / runs
    inside = np.mean((avg >= lo) & (avg <= hi))
    assert inside >= 0.85, f"only {inside:.0%} of the steps inside [{lo:.2f}, {hi:.2f}]"
    assert nees.mean() == pytest.approx(n, rel=0.06)


def test_gate_rejects_an_injected_outlier(config: EstimationConfig) -> None:
    kf = NeedleKalmanFilter(config.filter)
    T = frames.transform(np.eye(3), np.array([0.0, 0.0, 0.12]))
    Rm = _R_meas()
    rng = np.random.default_rng(1)
    L = np.linalg.cholesky(Rm)
    for k in range(30):
        nz = L @ rng.normal(size=6)
        Tm = frames.transform(frames.so3_exp(nz[3:]), T[:3, 3] + nz[:3])
        if k == 0:
            kf.initialise(0.0, Tm, Rm)
        else:
            kf.predict(k * DT)
            assert kf.update(Tm, Rm)[0]
    before = kf.covariance, kf.pose
    kf.predict(30 * DT)
    outlier = frames.transform(np.eye(3), T[:3, 3] + np.array([0.01, 0.0, 0.0]))  # 10 mm sideways
    ok, d2 = kf.update(outlier, Rm)
    assert not ok
    assert d2 > kf.gate_threshold
    assert np.linalg.norm(kf.pose[:3, 3] - T[:3, 3]) < 1e-3  # not pulled toward the outlier
    assert kf.status() is TrackStatus.COASTING
    assert before[0].shape == (12, 12)


def test_dropout_coasts_then_goes_lost(config: EstimationConfig) -> None:
    cfg = config.filter
    kf = NeedleKalmanFilter(cfg)
    assert kf.status() is TrackStatus.LOST
    kf.initialise(0.0, frames.transform(np.eye(3), np.array([0, 0, 0.12])), np.eye(6) * 1e-8)
    assert kf.status() is TrackStatus.TRACKING
    traces, statuses = [], []
    for k in range(1, 30):
        kf.predict(k * DT)
        traces.append(np.trace(kf.pose_covariance))
        statuses.append(kf.status())
    assert np.all(np.diff(traces) > 0)  # the covariance grows while coasting
    n_coast = sum(s is TrackStatus.COASTING for s in statuses)
    assert n_coast == int(np.ceil(cfg.lost_timeout / DT)) - 1  # frames with 0 < t - t_last < timeout
    assert statuses[-1] is TrackStatus.LOST
    assert all(s is TrackStatus.LOST for s in statuses[n_coast:])


def test_time_and_state_errors(config: EstimationConfig) -> None:
    kf = NeedleKalmanFilter(config.filter)
    with pytest.raises(InvalidInput, match="not initialised"):
        kf.predict(0.0)
    kf.initialise(1.0, np.eye(4) @ frames.transform(np.eye(3), np.array([0, 0, 0.1])), np.eye(6) * 1e-6)
    with pytest.raises(TimestampError, match="back"):
        kf.predict(0.5)
    with pytest.raises(TimestampError, match="finite"):
        kf.predict(float("nan"))
    with pytest.raises(InvalidInput, match="positive definite"):
        kf.update(kf.pose, -np.eye(6))
    with pytest.raises(InvalidInput, match="covariance"):
        kf.initialise(0.0, kf.pose, np.eye(5))


def test_pixel_update_tracks_a_moving_needle(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    """The iterated EKF on image points (what the pipeline uses) follows a moving needle and gates a
    frame whose points belong to another pose."""
    rng = np.random.default_rng(2)
    T0 = facing_pose(rng)
    T0[:3, :3] = frames.so3_exp(np.array([0.7, 0.0, 0.0])) @ T0[:3, :3]  # tilted 40 deg: well observed
    v, w = np.array([0.01, 0.005, -0.004]), np.array([0.0, 0.0, 0.3])
    kf = NeedleKalmanFilter(config.filter)
    seen = np.ones(3, bool)
    err = []
    for k in range(50):
        t = k * DT
        T = frames.transform(frames.so3_exp(w * t) @ T0[:3, :3], T0[:3, 3] + v * t)
        ul, ur = rig.project_ideal(frames.apply(T, model.marker_points))
        ul, ur = ul + rng.normal(0, 0.3, ul.shape), ur + rng.normal(0, 0.3, ur.shape)
        obs = PoseObservations.from_points(rig, model, StereoPoints(ul, ur, seen, seen))
        if k == 0:
            kf.initialise(t, T, np.diag([1e-8] * 3 + [1e-4] * 3))
            continue
        kf.predict(t)
        ok, d2, _chi2_post = kf.update_pixels(obs, 0.3)
        assert ok
        if k > 25:
            err.append(np.linalg.norm(kf.pose[:3, 3] - T[:3, 3]))
    assert np.sqrt(np.mean(np.square(err))) < 3e-4
    ev = kf.velocity - v  # within the filter's own velocity uncertainty (depth is ~25x less certain)
    assert ev @ np.linalg.solve(kf.covariance[6:9, 6:9], ev) < chi2.ppf(0.999, 3)
    # Points of the needle 5 mm to the side: gated, state unchanged.
    kf.predict(50 * DT)
    T_wrong = frames.transform(T[:3, :3], T[:3, 3] + np.array([0.005, 0.0, 0.0]))
    ul, ur = rig.project_ideal(frames.apply(T_wrong, model.marker_points))
    pose_before = kf.pose
    ok, d2, _ = kf.update_pixels(PoseObservations.from_points(rig, model, StereoPoints(ul, ur, seen, seen)), 0.3)
    assert not ok
    assert d2 > chi2.ppf(config.filter.gate_probability, 12)
    np.testing.assert_array_equal(kf.pose, pose_before)


def test_filter_config_is_validated() -> None:
    from estimation.config import load_section
    from planner.errors import ConfigError

    good = {"accel_psd": 1e-3, "angular_accel_psd": 1.0, "gate_probability": 0.9999, "lost_timeout": 0.5,
            "reacquire_timeout": 3.0, "initial_velocity_std": 0.05, "initial_angular_velocity_std": 1.0}
    assert load_section(FilterConfig, good, "filter").lost_timeout == 0.5
    with pytest.raises(ConfigError, match=r"filter.lost_timeout.*\(0, 60\] s"):
        load_section(FilterConfig, {**good, "lost_timeout": -1.0}, "filter")
