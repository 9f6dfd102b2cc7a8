"""The lumped-error filter on T_corr (estimation/lumped_error.py): numerical truth on synthetic projections."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from estimation.errors import EstimationError, InvalidInput, TimestampError
from estimation.lumped_error import LumpedErrorFilter, chart, compose, feature_model, repivot
from estimation.tool_correction import ToolCorrectionStatus
from estimation.tool_features import ToolFeatureObservations
from planner import frames
from tests.estimation.tool_scene import BANDS, correction, observe, tool_points

DT = 0.04  # 25 Hz camera frames


@pytest.fixture
def tool(config):
    return config.tool


def _wide(tool):
    """A prior that says nothing and no step bound: one update is the measurement's own solution."""
    return dataclasses.replace(tool, initial_position_std=0.1, initial_rotation_std=1.0, max_step_m=0.1,
                               max_step_rad=1.0, plausible_position_m=0.1, plausible_rotation_rad=1.6)


def _errors(T_est, T_true, p):
    """Position error at the features' centroid [m] and rotation error [rad]."""
    c = p.mean(axis=0)
    return (float(np.linalg.norm(frames.apply(T_est, c) - frames.apply(T_true, c))),
            frames.rotation_angle(T_est[:3, :3].T @ T_true[:3, :3]))


def test_exact_projections_of_three_points_are_recovered(rig, tool) -> None:
    # Three points spread over ~20 mm (a well-conditioned triangle), T_corr of a few mm and degrees.
    p = np.array([[0.01, -0.005, 0.11], [-0.008, 0.006, 0.12], [0.004, 0.012, 0.125]])
    T_true = correction((0.003, -0.002, 0.004), (0.03, -0.05, 0.04))
    f = LumpedErrorFilter(rig, _wide(tool))
    c = f.update(0.0, observe(rig, T_true, p), p)
    assert c.status is ToolCorrectionStatus.UPDATED
    assert c.iterations <= 6
    assert c.step_scale == 1.0
    assert np.abs(c.T_corr - T_true).max() < 1e-5  # one frame: only the (wide) prior's pull is left ...
    for k in range(1, 10):
        c = f.update(k * DT, observe(rig, T_true, p), p)
    assert np.abs(c.T_corr - T_true).max() < 1e-6  # ... and it fades over frames (as 1 / frames)
    # The shipped config (prior, step bound) gets there too, over frames of the same exact data.
    f = LumpedErrorFilter(rig, tool)
    for k in range(200):
        c = f.update(k * DT, observe(rig, T_true, p), p)
    assert np.abs(c.T_corr - T_true).max() < 1e-6


def test_exact_projections_with_the_band_model_are_recovered(rig, tool) -> None:
    # Centroids through the visible-band model (offsets of 5-20 px): bands on a well-conditioned triangle ...
    p = np.array([[0.01, -0.005, 0.11], [-0.008, 0.006, 0.12], [0.004, 0.012, 0.125]])
    axes = np.array([[0.7, 0.3, 0.35], [0.2, -0.9, 0.4], [0.6, 0.6, -0.5]])
    T_true = correction((0.002, 0.001, -0.003), (0.02, 0.03, -0.01))
    f = LumpedErrorFilter(rig, _wide(tool), BANDS)
    for k in range(10):
        c = f.update(k * DT, observe(rig, T_true, p, axes=axes, bands=BANDS), p, axes)
    assert np.abs(c.T_corr - T_true).max() < 1e-6
    point_only = LumpedErrorFilter(rig, _wide(tool)).update(0.0, observe(rig, T_true, p, axes=axes, bands=BANDS), p)
    assert _errors(point_only.T_corr, T_true, p)[0] > 1e-4  # without the band model the bands bias it
    # ... and on the tool's own, nearly collinear layout, where the roll about the shaft is seen only through
    # the clevis band's 2.2 mm offset from the axis: the position is exact, the roll the slow direction.
    p, axes = tool_points()
    f = LumpedErrorFilter(rig, _wide(tool), BANDS)
    for k in range(10):
        c = f.update(k * DT, observe(rig, T_true, p, axes=axes, bands=BANDS), p, axes)
    pos, rot = _errors(c.T_corr, T_true, p)
    assert pos < 1e-6
    assert rot < 0.1 * c.rotation_std_rad


def test_jacobian_matches_central_differences(rig) -> None:
    p, _ = tool_points()
    T = correction((0.002, -0.001, 0.003), (0.02, -0.04, 0.03))
    pivot = frames.apply(T, p).mean(axis=0) + np.array([0.001, 0.002, -0.001])
    _, H, in_front = feature_model(rig, T, p, pivot)
    assert in_front.all()
    h = 1e-6
    H_fd = np.zeros_like(H)
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        up = feature_model(rig, compose(e, T, pivot), p, pivot)[0]
        down = feature_model(rig, compose(-e, T, pivot), p, pivot)[0]
        H_fd[..., k] = (up - down) / (2 * h)
    assert np.abs(H - H_fd).max() < 1e-6 * np.abs(H).max()


def test_chart_inverts_compose_and_repivot_keeps_the_physical_covariance() -> None:
    rng = np.random.default_rng(3)
    T = correction((0.002, -0.001, 0.003), (0.02, -0.04, 0.03))
    a, b = np.array([0.01, 0.0, 0.12]), np.array([-0.01, 0.02, 0.10])
    delta = np.array([0.001, -0.002, 0.0005, 0.01, -0.02, 0.015])
    assert np.allclose(chart(compose(delta, T, a), T, a), delta, atol=1e-14)
    L = rng.normal(size=(6, 6))
    P = L @ L.T * 1e-6
    P_b = repivot(P, a, b)
    for x in (np.array([0.0, 0.0, 0.11]), np.array([0.02, -0.01, 0.13])):
        J_a = np.hstack([np.eye(3), -frames.skew(x - a)])  # displacement of point x under the perturbation
        J_b = np.hstack([np.eye(3), -frames.skew(x - b)])
        assert np.allclose(J_a @ P @ J_a.T, J_b @ P_b @ J_b.T, rtol=1e-12, atol=1e-20)


def test_one_camera_features_converge_more_slowly_and_are_counted(rig, tool) -> None:
    p, _ = tool_points()
    T_true = correction((0.002, -0.002, 0.003), (0.02, -0.02, 0.01))
    left_only = np.array([[True, True, True], [False, False, False]])
    mixed = np.array([[True, False, True], [False, True, True]])  # clevis in stereo, the shaft bands one each
    final, std = {}, {}
    for name, seen in (("stereo", None), ("mixed", mixed), ("left", left_only)):
        f = LumpedErrorFilter(rig, tool)
        for k in range(400):
            c = f.update(k * DT, observe(rig, T_true, p, seen=seen), p)
            if k == 40:
                std[name] = c.position_std_m
        final[name] = _errors(c.T_corr, T_true, p)[0]
        expected_one = {"stereo": 0, "mixed": 2, "left": 3}[name] * 400
        assert c.counters.features_one_camera == expected_one
        assert c.counters.updates == 400
    assert final["left"] < 1e-5  # converged
    assert final["mixed"] < 1e-5
    assert std["left"] > 1.2 * std["stereo"]  # ... more slowly: less information per frame
    assert std["mixed"] > std["stereo"]


def test_step_bound_holds_on_a_large_error_and_converges(rig, tool) -> None:
    p, _ = tool_points()
    T_true = compose(np.array([0.006, -0.004, 0.003, 0.05, -0.06, 0.04]), np.eye(4), p.mean(axis=0))  # 7.8 mm, 5 deg
    f = LumpedErrorFilter(rig, tool)
    prev = f.T_corr
    limited = 0
    for k in range(100):
        c = f.update(k * DT, observe(rig, T_true, p), p)
        assert c.status is ToolCorrectionStatus.UPDATED
        step = chart(c.T_corr, prev, c.pivot_ee)
        assert np.linalg.norm(step[:3]) <= tool.max_step_m * (1 + 1e-9)
        assert np.linalg.norm(step[3:]) <= tool.max_step_rad * (1 + 1e-9)
        limited += c.step_scale < 1.0
        prev = c.T_corr
    assert limited >= 15
    assert c.counters.steps_limited == limited  # 7.8 mm / 0.5 mm
    pos, rot = _errors(c.T_corr, T_true, p)
    assert pos < 1e-5
    assert rot < 2e-3  # the roll about the shaft, seen through the clevis' 2.2 mm offset only, is the slow one


def test_a_correction_beyond_the_plausibility_bound_is_refused(rig, tool) -> None:
    p, _ = tool_points()
    T_far = compose(np.array([0.020, 0.0, 0.0, 0.0, 0.0, 0.0]), np.eye(4), p.mean(axis=0))  # 20 mm
    bounded = dataclasses.replace(_wide(tool), plausible_position_m=tool.plausible_position_m,
                                  plausible_rotation_rad=tool.plausible_rotation_rad)
    f = LumpedErrorFilter(rig, bounded)
    f.predict(0.0)
    T0, P0 = f.T_corr, f.covariance
    c = f.update(0.0, observe(rig, T_far, p), p)
    assert c.status is ToolCorrectionStatus.IMPLAUSIBLE
    assert "plausibility bound" in c.reason
    assert "15.00 mm" in c.reason
    assert np.array_equal(c.T_corr, T0)
    assert np.array_equal(f.T_corr, T0)
    assert np.array_equal(f.covariance, P0)
    assert c.counters.implausible_refusals == 1
    assert c.counters.updates == 0
    # The shipped bounded steps creep up to the bound, then every further step is refused.
    f = LumpedErrorFilter(rig, tool)
    for k in range(45):
        c = f.update(k * DT, observe(rig, T_far, p), p)
        shift = float(np.linalg.norm(c.displacement_at(p.mean(axis=0))))
        assert shift <= tool.plausible_position_m + 1e-12
    assert c.status is ToolCorrectionStatus.IMPLAUSIBLE
    assert c.counters.implausible_refusals >= 10
    assert c.counters.updates <= 30


def test_coasting_grows_the_covariance_then_goes_lost(rig, tool) -> None:
    p, _ = tool_points()
    T_true = correction((0.001, 0.0, -0.001), (0.0, 0.01, 0.0))
    f = LumpedErrorFilter(rig, tool)
    assert f.correction.status is ToolCorrectionStatus.INITIAL
    for k in range(50):
        c = f.update(k * DT, observe(rig, T_true, p), p)
    t_u, T_u = c.time, c.T_corr
    Q = np.diag([tool.position_psd] * 3 + [tool.rotation_psd] * 3)
    none = ToolFeatureObservations.from_pixels(np.zeros((3, 2)), np.zeros((3, 2)), [False] * 3, [False] * 3)
    first = f.update(50 * DT, none, p)  # (its pivot moved with the last update: re-expressed once)
    k = 51
    while True:
        t = k * DT
        c = f.update(t, none, p)
        if t - t_u > tool.lost_timeout:
            break
        assert c.status is ToolCorrectionStatus.COASTING
        assert c.reason == "no feature seen"
        assert np.allclose(c.covariance, first.covariance + Q * (t - first.time), rtol=1e-9, atol=1e-18)  # grows
        assert np.array_equal(c.T_corr, T_u)  # the correction itself is kept
        k += 1
    assert c.status is ToolCorrectionStatus.LOST
    assert "lost_timeout" in c.reason
    P0 = np.diag([tool.initial_position_std**2] * 3 + [tool.initial_rotation_std**2] * 3)
    assert np.allclose(c.covariance, first.covariance + Q * (t - first.time) + P0, rtol=1e-9)  # widened
    assert c.counters.lost_events == 1
    assert c.counters.coasting_frames == k - 49
    c = f.coast(t + DT)
    assert c.status is ToolCorrectionStatus.LOST
    assert c.counters.lost_events == 1
    c = f.update(t + 2 * DT, observe(rig, T_true, p), p)
    assert c.status is ToolCorrectionStatus.UPDATED


def test_slow_drift_is_followed_and_pixel_noise_is_not_chased(rig, tool) -> None:
    rng = np.random.default_rng(11)
    p, _ = tool_points()
    T0 = correction((0.002, -0.001, 0.003), (0.02, -0.03, 0.01))
    pivot = frames.apply(T0, p).mean(axis=0)
    v = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9]) * 0.5e-3 / 5.0  # 0.5 mm in 5 s [m/s]
    w = np.array([0.2, 0.9, -0.3]) / np.linalg.norm([0.2, 0.9, -0.3]) * math.radians(0.5) / 5.0  # 0.5 deg in 5 s
    f = LumpedErrorFilter(rig, tool)
    est, err = [], []
    for k in range(250):  # 10 s
        t = k * DT
        T_true = compose(np.concatenate([v * t, w * t]), T0, pivot)
        c = f.update(t, observe(rig, T_true, p, 0.3, rng), p)
        est.append(c.displacement_at(p.mean(axis=0)))
        err.append(_errors(c.T_corr, T_true, p)[0])
    err_s = np.array(err[50:])  # after 2 s
    assert np.sqrt(np.mean(err_s**2)) < 0.2e-3  # followed to within 0.2 mm RMS
    # The single-frame error: the measurement alone, frame by frame (wide prior, no step bound).
    single = []
    for _ in range(60):
        c = LumpedErrorFilter(rig, _wide(tool)).update(0.0, observe(rig, T0, p, 0.3, rng), p)
        single.append(_errors(c.T_corr, T0, p)[0])
    single_rms = float(np.sqrt(np.mean(np.square(single))))
    jitter = np.linalg.norm(np.diff(np.array(est[50:]), axis=0), axis=1)  # frame-to-frame motion of the estimate
    assert np.sqrt(np.mean(err_s**2)) < 0.35 * single_rms
    assert np.sqrt(np.mean(jitter**2)) < 0.1 * single_rms


def test_nees_is_consistent_with_the_configured_noise(rig, tool) -> None:
    rng = np.random.default_rng(5)
    p, _ = tool_points()
    Q = np.diag([tool.position_psd] * 3 + [tool.rotation_psd] * 3)
    P0 = np.diag([tool.initial_position_std**2] * 3 + [tool.initial_rotation_std**2] * 3)
    runs, frames_per_run = 24, 100
    nees = []
    for _ in range(runs):
        while True:  # a start drawn from the initial covariance, within the plausibility bound
            d0 = rng.multivariate_normal(np.zeros(6), P0)
            if np.linalg.norm(d0[:3]) < 0.6 * tool.plausible_position_m and np.linalg.norm(d0[3:]) < 0.6 * \
                    tool.plausible_rotation_rad:
                break
        T = compose(d0, np.eye(4), p.mean(axis=0))
        f = LumpedErrorFilter(rig, tool)
        for k in range(frames_per_run):
            if k:  # the model's own random walk
                T = compose(rng.multivariate_normal(np.zeros(6), Q * DT), T, frames.apply(T, p).mean(axis=0))
            c = f.update(k * DT, observe(rig, T, p, tool.pixel_sigma, rng), p)
        e = chart(T, c.T_corr, c.pivot_ee)
        nees.append(float(e @ np.linalg.solve(c.covariance, e)))
    lo, hi = chi2.ppf([0.005, 0.995], 6 * runs) / runs  # the mean of `runs` independent chi2(6): 99 %
    assert lo < np.mean(nees) < hi, (np.mean(nees), lo, hi)


def test_corrected_calibration_and_bad_input(rig, tool) -> None:
    p, _ = tool_points()
    T_true = correction((0.002, -0.001, 0.003), (0.02, -0.03, 0.01))
    f = LumpedErrorFilter(rig, _wide(tool))
    c = f.update(0.0, observe(rig, T_true, p), p)
    T_rc_ee = correction((0.1, -0.05, 0.2), (0.3, -1.0, 2.0))
    # A point seen in ee maps, through the corrected calibration, to the rc point whose nominal FK puts the
    # tool on it: p_rc_nominal = T_rc_ee @ p_nominal_ee, seen at T_corr @ p_nominal_ee.
    p_rc_nominal = frames.apply(T_rc_ee, p)
    assert np.allclose(frames.apply(c.T_rc_ee_corrected(T_rc_ee), frames.apply(c.T_corr, p)), p_rc_nominal,
                       atol=1e-12)
    assert np.allclose(frames.apply(c.T_rc_ee_corrected(T_rc_ee), frames.apply(T_true, p)), p_rc_nominal, atol=1e-5)
    assert np.allclose(f.T_rc_ee_corrected(T_rc_ee), c.T_rc_ee_corrected(T_rc_ee))
    obs = observe(rig, T_true, p)
    with pytest.raises(TimestampError, match="backwards"):
        f.update(-0.1, obs, p)
    with pytest.raises(TimestampError, match="finite"):
        f.update(float("nan"), obs, p)
    with pytest.raises(InvalidInput, match=r"p_nominal_ee must have shape \(N, 3\)"):
        f.update(0.1, obs, p[:, :2])
    with pytest.raises(InvalidInput, match="p_nominal_ee must be finite"):
        f.update(0.1, obs, np.where(np.eye(3, dtype=bool), np.nan, p))
    with pytest.raises(InvalidInput, match="same features"):
        f.update(0.1, obs, p[:2])
    with pytest.raises(InvalidInput, match="axes_nominal_ee is required"):
        LumpedErrorFilter(rig, tool, BANDS).update(0.0, obs, p)
    with pytest.raises(EstimationError, match=r"T_rc_ee rotation is not a proper rotation"):
        c.T_rc_ee_corrected(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(InvalidInput, match=r"uv_right must have shape \(3, 2\)"):
        ToolFeatureObservations.from_pixels(np.zeros((3, 2)), np.zeros((2, 2)))


def test_the_random_walk_grows_with_the_features_travel(rig, tool) -> None:
    """``P += Q_per_m s`` for the s [m] the nominal centroid travelled between frames, on top of ``Q dt``."""
    p, _ = tool_points()
    f = LumpedErrorFilter(rig, tool)
    none = ToolFeatureObservations.from_pixels(np.zeros((3, 2)), np.zeros((3, 2)), [False] * 3, [False] * 3)
    f.update(0.0, none, p)
    P0 = f.covariance
    step = np.array([0.003, -0.004, 0.0])  # 5 mm
    f.update(DT, none, p + step)
    Q = np.diag([tool.position_psd] * 3 + [tool.rotation_psd] * 3)
    Q_m = np.diag([tool.position_psd_per_m] * 3 + [tool.rotation_psd_per_m] * 3)
    # The pivot moved with the features: the grown covariance is re-expressed about the new one.
    expected = repivot(P0 + Q * DT + Q_m * 0.005, p.mean(axis=0), p.mean(axis=0) + step)
    np.testing.assert_allclose(f.covariance, expected, rtol=1e-9, atol=1e-18)


def test_an_error_that_changes_with_a_move_is_taken_up_at_the_new_configuration(rig, tool) -> None:
    """The lumped error jumps by 0.8 mm over a 15 mm move (the bench's pre-grasp to grasp): with the travel
    term the filter has it to within 0.15 mm after 0.3 s (8 frames) at rest; with the clock's walk alone it
    is still > 0.3 mm off (0.03 and 0.41 mm on this seed)."""
    rng = np.random.default_rng(3)
    p0, _ = tool_points()
    T_a = correction((0.001, -0.0005, 0.0015), (0.01, -0.01, 0.005))
    move = np.array([0.0, 0.0, 0.015])
    errors = {}
    for name, cfg in (("travel", tool), ("clock", dataclasses.replace(tool, position_psd_per_m=0.0,
                                                                       rotation_psd_per_m=0.0))):
        f = LumpedErrorFilter(rig, cfg)
        t = 0.0
        for _ in range(125):  # 5 s at rest at the pre-grasp: converged on T_a
            f.update(t, observe(rig, T_a, p0, 0.3, rng), p0)
            t += DT
        p1 = p0 + move
        T_b = frames.transform(np.eye(3), [0.0003, 0.0002, -0.0007]) @ T_a  # 0.8 mm more, mostly depth
        for k in range(1, 16):  # the move, 0.6 s, the error changing along it
            w = k / 15
            T_k = frames.transform(np.eye(3), w * (T_b[:3, 3] - T_a[:3, 3])) @ T_a
            f.update(t, observe(rig, T_k, p0 + w * move, 0.3, rng), p0 + w * move)
            t += DT
        for _ in range(8):  # 0.3 s at rest at the grasp
            c = f.update(t, observe(rig, T_b, p1, 0.3, rng), p1)
            t += DT
        errors[name] = _errors(c.T_corr, T_b, p1)[0]
    assert errors["travel"] < 0.15e-3, errors
    assert errors["clock"] > 0.3e-3, errors
