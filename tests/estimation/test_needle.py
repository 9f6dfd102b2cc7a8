"""Needle model, triangulate-then-fit pose, and the reprojection refinement (and its gain)."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.camera import StereoRig
from estimation.errors import DegenerateGeometry, InvalidInput
from estimation.measurement import mirror_pose
from estimation.needle import NeedleModel, circumcircle, estimate_pose
from estimation.reprojection import refine_pose
from estimation.triangulation import triangulate
from planner import frames
from planner.errors import ConfigError
from tests.estimation.helpers import facing_pose

SIGMA_PX = 0.3
ALL = np.ones(3, dtype=bool)


def test_model_geometry(model: NeedleModel) -> None:
    p = model.marker_points
    # The needle frame: centre at the origin, x toward the tail marker, markers in the z = 0 plane.
    assert p[0, 1] == pytest.approx(0.0)
    assert p[0, 0] > 0.0
    np.testing.assert_allclose(p[:, 2], 0.0)
    # Band centroids sit inside the arc by r (1 - sinc(phi / 2)), phi = band / r.
    half = 0.5 * model.band_length / model.radius
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), model.radius * np.sin(half) / half)
    # Tail -> middle -> tip turns positively about z (the arc direction is in the normal's sign).
    assert np.cross(p[1] - p[0], p[2] - p[0])[2] > 0.0
    d = np.linalg.norm(p[[0, 1, 0]] - p[[1, 2, 2]], axis=1)
    np.testing.assert_allclose(model.chords, d)
    assert model.identity_margin == pytest.approx(abs(d[0] - d[1]))
    ends = model.arc_points(50)
    np.testing.assert_allclose(np.linalg.norm(ends, axis=1), model.radius)
    assert np.degrees(np.arctan2(ends[-1, 1], ends[-1, 0]) - np.arctan2(ends[0, 1], ends[0, 0])) % 360 == \
        pytest.approx(180.0)


def test_model_config_errors_name_the_key() -> None:
    good = {"radius": 0.012, "wire_diameter": 0.0008, "arc_span": 3.14159, "marker_arc": [0.3, 1.4, 2.9],
            "band_length": 0.003, "band_diameter": 0.0}
    with pytest.raises(ConfigError, match=r"needle\.radius"):
        NeedleModel.from_dict({**good, "radius": -1.0})
    with pytest.raises(ConfigError, match=r"needle\.marker_arc"):
        NeedleModel.from_dict({**good, "marker_arc": [1.4, 0.3, 2.9]})
    with pytest.raises(ConfigError, match=r"needle\.band_length"):
        NeedleModel.from_dict({k: v for k, v in good.items() if k != "band_length"})
    with pytest.raises(ConfigError, match=r"needle\.colour"):
        NeedleModel.from_dict({**good, "colour": "green"})
    # A band is painted (0) or a sleeve at least as thick as the wire and thinner than the needle's radius.
    for bad in (0.0005, 0.012, -0.001):
        with pytest.raises(ConfigError, match=r"band_diameter"):
            NeedleModel.from_dict({**good, "band_diameter": bad})


def test_band_width_is_the_wire_for_painted_bands_and_the_sleeve_otherwise() -> None:
    good = {"radius": 0.012, "wire_diameter": 0.0008, "arc_span": 3.14159, "marker_arc": [0.3, 1.4, 2.9],
            "band_length": 0.003, "band_diameter": 0.0}
    assert NeedleModel.from_dict(good).band_width == 0.0008
    sleeve = NeedleModel.from_dict({**good, "band_diameter": 0.0014})
    assert sleeve.band_width == 0.0014
    # Straight sleeves tangent to the arc at their midpoint: their centroids lie on the arc.
    np.testing.assert_allclose(np.linalg.norm(sleeve.marker_points, axis=1), 0.012)


def test_circumcircle_and_pose_noise_free(model: NeedleModel) -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        T = facing_pose(rng, tilt_std=1.0)
        X = frames.apply(T, model.marker_points)
        fit = estimate_pose(X, model)
        np.testing.assert_allclose(fit.T_ee_needle, T, atol=1e-9)
        assert fit.rms < 1e-12
        assert fit.consistent
        np.testing.assert_allclose(fit.circle_centre, T[:3, 3], atol=1e-12)
        assert fit.circle_radius == pytest.approx(model.marker_radius)
        np.testing.assert_allclose(fit.circle_normal, T[:3, 2], atol=1e-12)
        assert fit.plane.signed_distance(X) == pytest.approx(np.zeros(3), abs=1e-12)


def test_fit_flags_markers_that_are_not_this_needle(model: NeedleModel) -> None:
    X = model.marker_points.copy()
    # The tip marker 10 mm off toward the tail: the chords no longer match (3 points have only their 3
    # chord lengths as shape; the rigid fit absorbs the rest).
    X[2] += np.array([-0.010, 0.0, 0.0])
    fit = estimate_pose(X + np.array([0, 0, 0.12]), model)
    assert not fit.consistent
    assert fit.rms > 3e-3
    with pytest.raises(DegenerateGeometry, match="collinear"):
        circumcircle(np.zeros(3), np.array([0.01, 0, 0]), np.array([0.02, 0, 1e-9]))
    with pytest.raises(InvalidInput, match="markers_ee"):
        estimate_pose(np.zeros((2, 3)), model)


def test_refinement_is_exact_on_noise_free_images(rig: StereoRig, model: NeedleModel) -> None:
    rng = np.random.default_rng(1)
    T = facing_pose(rng)
    ul, ur = rig.project_ideal(frames.apply(T, model.marker_points))
    start = frames.transform(frames.so3_exp(np.array([0.05, -0.04, 0.03])) @ T[:3, :3], T[:3, 3] + 0.002)
    r = refine_pose(rig, model, start, ul, ur, ALL, ALL, sigma_px=SIGMA_PX)
    np.testing.assert_allclose(r.T_ee_needle, T, atol=1e-8)
    assert r.converged
    assert r.well_determined
    assert r.chi2 < 1e-12
    assert r.dof == 6


def test_refinement_beats_triangulate_then_fit(rig: StereoRig, model: NeedleModel) -> None:
    """0.3 px noise, needle facing the camera at 100-150 mm (the paper's set-up): fitting the pose to the
    images weighs depth correctly; it should roughly halve the depth error and the normal error."""
    rng = np.random.default_rng(2)
    e_fit, e_ref, a_fit, a_ref = [], [], [], []
    for _ in range(300):
        T = facing_pose(rng)
        ul, ur = rig.project_ideal(frames.apply(T, model.marker_points))
        ul = ul + rng.normal(0, SIGMA_PX, ul.shape)
        ur = ur + rng.normal(0, SIGMA_PX, ur.shape)
        fit = estimate_pose(triangulate(rig.P_left, rig.P_right, ul, ur), model)
        # The better of the fit's and its mirror's optimum (the per-frame two-fold tilt ambiguity).
        cands = [refine_pose(rig, model, T0, ul, ur, ALL, ALL, sigma_px=SIGMA_PX)
                 for T0 in (fit.T_ee_needle, mirror_pose(fit.T_ee_needle))]
        ref = min(cands, key=lambda c: c.chi2)
        e_fit.append(fit.T_ee_needle[:3, 3] - T[:3, 3])
        e_ref.append(ref.T_ee_needle[:3, 3] - T[:3, 3])
        a_fit.append(frames.angle_between(fit.T_ee_needle[:3, 2], T[:3, 2]))
        a_ref.append(frames.angle_between(ref.T_ee_needle[:3, 2], T[:3, 2]))
    rms_fit = np.sqrt(np.mean(np.square(e_fit), axis=0))
    rms_ref = np.sqrt(np.mean(np.square(e_ref), axis=0))
    assert rms_ref[2] < 0.7 * rms_fit[2]  # depth
    assert np.all(rms_ref[:2] < 0.5 * rms_fit[:2])  # lateral
    assert np.median(a_ref) < 0.5 * np.median(a_fit)


def test_refinement_covariance_is_consistent_when_well_conditioned(rig: StereoRig, model: NeedleModel) -> None:
    """Tilted 35-50 deg away from face-on the optimum is unique and the Gauss-Newton covariance is
    right: the NEES of the 6-D pose error averages 6."""
    rng = np.random.default_rng(3)
    nees = []
    for _ in range(400):
        tilt = frames.so3_exp(np.array([rng.uniform(0.6, 0.9) * rng.choice([-1, 1]), rng.normal(0, 0.2), 0.0]))
        T = facing_pose(rng, tilt_std=0.0)
        T[:3, :3] = tilt @ T[:3, :3]
        ul, ur = rig.project_ideal(frames.apply(T, model.marker_points))
        ul = ul + rng.normal(0, SIGMA_PX, ul.shape)
        ur = ur + rng.normal(0, SIGMA_PX, ur.shape)
        r = refine_pose(rig, model, T, ul, ur, ALL, ALL, sigma_px=SIGMA_PX)
        e = np.concatenate([r.T_ee_needle[:3, 3] - T[:3, 3], frames.so3_log(r.T_ee_needle[:3, :3] @ T[:3, :3].T)])
        nees.append(e @ np.linalg.solve(r.covariance, e))
    assert np.mean(nees) == pytest.approx(6.0, rel=0.15)


def test_one_camera_markers_still_determine_the_pose(rig: StereoRig, model: NeedleModel) -> None:
    rng = np.random.default_rng(4)
    T = facing_pose(rng)
    ul, ur = rig.project_ideal(frames.apply(T, model.marker_points))
    # Tip hidden from the right camera, tail hidden from the left: 4 image points, still determined.
    sl, sr = np.array([False, True, True]), np.array([True, True, False])
    start = T @ frames.transform(frames.so3_exp(np.array([0.02, 0.02, 0.02])), np.zeros(3))
    r = refine_pose(rig, model, start, ul, ur, sl, sr, sigma_px=SIGMA_PX)
    assert r.well_determined
    np.testing.assert_allclose(r.T_ee_needle, T, atol=1e-7)
    # Two markers in stereo leave the rotation about their chord free: not determined.
    r2 = refine_pose(rig, model, T, ul, ur, np.array([True, True, False]), np.array([True, True, False]),
                     sigma_px=SIGMA_PX)
    assert not r2.well_determined
    assert r2.covariance is None
    with pytest.raises(InvalidInput, match=">= 3 image points"):
        refine_pose(rig, model, T, ul, ur, np.array([True, False, False]), np.array([True, False, False]),
                    sigma_px=SIGMA_PX)
