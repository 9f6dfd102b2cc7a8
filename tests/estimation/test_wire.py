"""The wire's evidence and the joint markers + wire fit (estimation/wire.py), on the synthetic renderer.

The synthetic wire is drawn unsaturated grey (BGR 175, 175, 180) over a red tissue texture, not bluish
steel over grey boards as in MuJoCo: `SYNTHETIC_WIRE` sets the score's ramps for it (tissue blue - red
is below -65, the wire's -5; the grey tools' value is 115, the wire's 180).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimation.config import EstimationConfig, WireConfig
from estimation.measurement import mirror_pose
from estimation.pipeline import NeedlePipeline
from estimation.reprojection import PoseObservations, fit_pose
from estimation.state import StereoPoints
from estimation.synthetic import render_stereo, tissue_background
from estimation.wire import sample_angles, wire_observations
from estimation.wire_fit import JointObservations, refine_with_wire
from planner import frames
from planner.errors import ConfigError

PIXEL_SIGMA = 0.3


def synthetic_wire(config: EstimationConfig) -> WireConfig:
    assert config.wire is not None
    return dataclasses.replace(config.wire, blue_minus_red_min=-40, blue_minus_red_full=-20, value_min=130,
                               value_full=160)


def tilted(tilt: float, axis: tuple[float, float, float] = (1.0, 0.3, 0.0), depth: float = 0.13) -> np.ndarray:
    """A needle tilted by `tilt` [rad] from facing the camera, `depth` [m] away."""
    a = np.asarray(axis) / np.linalg.norm(axis)
    R = frames.so3_exp(a * tilt) @ frames.so3_exp(np.array([np.pi, 0.0, 0.0]))
    return frames.transform(R, np.array([0.002, -0.003, depth]))


def normal_error_deg(T: np.ndarray, T_true: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(T[:3, 2] @ T_true[:3, 2], -1.0, 1.0))))


@pytest.fixture
def images(rig, model):
    def make(T: np.ndarray, seed: int = 0, **kw):
        rng = np.random.default_rng(seed)
        bg = (tissue_background(640, 480, rng), tissue_background(640, 480, rng))
        return render_stereo(rig, model, T, bg, rng=rng, **kw)
    return make


def marker_points(rig, model, T: np.ndarray, bias_px: float = 0.0, seed: int = 0,
                  hide: tuple[int, ...] = ()) -> StereoPoints:
    """Ideal marker projections with 0.1 px noise, each shifted by `bias_px` in a random direction (the
    shading bias of MuJoCo's sleeves, ~0.5 px); markers in `hide` are not seen."""
    rng = np.random.default_rng(seed)
    ul, ur = rig.project_ideal(frames.apply(T, model.marker_points))
    d = rng.normal(size=(2, 3, 2))
    d *= bias_px / np.linalg.norm(d, axis=2, keepdims=True)
    seen = np.array([i not in hide for i in range(3)])
    return StereoPoints(ul + d[0] + rng.normal(0, 0.1, (3, 2)), ur + d[1] + rng.normal(0, 0.1, (3, 2)), seen,
                        seen.copy())


def test_samples_avoid_the_bands_and_the_ends(model):
    theta = sample_angles(model, 48, 0.0006)
    assert 24 <= theta.size < 48
    half = 0.5 * model.band_length / model.radius + 0.0006 / model.radius
    for c in model.marker_angles:
        assert np.all(np.abs(theta - c) > half)


def test_the_wire_is_found_where_the_model_projects_it(rig, model, config, images):
    T = tilted(0.4)
    left, right = images(T)
    w = wire_observations(rig, model, (left, right), T, synthetic_wire(config), PIXEL_SIGMA)
    r, ok, _ = w.measure(T[:3, :3], T[:3, 3])
    assert ok.mean() > 0.9  # every sample between the bands finds its wire
    assert np.sqrt(np.mean(r[ok] ** 2)) < 0.25  # [px] the profile centroids sit on the drawn centre line


def test_jacobian_matches_finite_differences(rig, model, config, images):
    T = tilted(0.5)
    left, right = images(T)
    w = wire_observations(rig, model, (left, right), T, synthetic_wire(config), PIXEL_SIGMA)
    R, c = T[:3, :3], T[:3, 3]
    _, n, _, good, J = w.predict(R, c)
    assert good.all()
    h = np.array([1e-6] * 3 + [1e-5] * 3)
    for i in range(6):
        dx = np.zeros(6)
        dx[i] = h[i]
        up = w.predict(frames.so3_exp(dx[3:]) @ R, c + dx[:3])[0]
        um = w.predict(frames.so3_exp(-dx[3:]) @ R, c - dx[:3])[0]
        fd = np.sum(n * (up - um), axis=1) / (2.0 * h[i])  # d (n . uv) with the normal held
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())
    # The measured residual (measured minus predicted) then moves by -J dx (~0.15 px here), up to the
    # drawn wire's pixel texture.
    r0, ok0, Jm = w.measure(R, c)
    dx = np.array([2e-5, -1e-5, 0.0, 0.0, 0.0, 0.0])
    r1, ok1, _ = w.measure(R, c + dx[:3])
    both = ok0 & ok1
    err = np.abs((r1 - r0) + Jm @ dx)[both]
    assert np.median(err) < 0.02
    assert np.mean(err < 0.05) > 0.9


def test_markers_plus_wire_beat_biased_markers_on_a_tilted_needle(rig, model, config, images):
    # Marker centroids biased by 0.5 px (the MuJoCo sleeves' shading) tilt the markers-only plane by
    # degrees; the wire's 50-60 samples hold it.
    T = tilted(0.35)
    left, right = images(T, seed=3)
    wire_cfg = synthetic_wire(config)
    err_m, err_w = [], []
    for seed in range(4):
        pts = marker_points(rig, model, T, bias_px=0.5, seed=seed)
        mo = PoseObservations.from_points(rig, model, pts)
        ref = fit_pose(mo, T, sigma_px=PIXEL_SIGMA)
        w = wire_observations(rig, model, (left, right), ref.T_ee_needle, wire_cfg, PIXEL_SIGMA)
        joint = refine_with_wire(mo, w, ref.T_ee_needle, sigma_px=PIXEL_SIGMA, max_iterations=10,
                                 marker_sigma_px=wire_cfg.marker_sigma_px)
        err_m.append(normal_error_deg(ref.T_ee_needle, T))
        err_w.append(normal_error_deg(joint.T_ee_needle, T))
        assert np.linalg.norm(joint.T_ee_needle[:3, 3] - T[:3, 3]) < 0.3e-3
    assert np.mean(err_w) < 1.0
    assert np.mean(err_w) < 0.5 * np.mean(err_m)


def test_the_silhouette_resolves_the_face_on_mirror(rig, model, config, images):
    # 12 deg from face-on at 140 mm: the mirrored pose (24 deg away) projects the markers almost the same.
    T = tilted(0.21, axis=(0.4, 1.0, 0.0), depth=0.14)
    left, right = images(T, seed=5)
    wire_cfg = synthetic_wire(config)
    pts = marker_points(rig, model, T, bias_px=0.3, seed=1)
    mo = PoseObservations.from_points(rig, model, pts)
    T_mirror = fit_pose(mo, mirror_pose(T), sigma_px=PIXEL_SIGMA).T_ee_needle
    assert normal_error_deg(T_mirror, T) > 15.0  # the markers alone leave it at the mirror optimum
    w = wire_observations(rig, model, (left, right), T_mirror, wire_cfg, PIXEL_SIGMA)
    joint = refine_with_wire(mo, w, T_mirror, sigma_px=PIXEL_SIGMA, max_iterations=10,
                             marker_sigma_px=wire_cfg.marker_sigma_px)
    assert normal_error_deg(joint.T_ee_needle, T) < 1.5


def test_the_wire_keeps_the_orientation_with_one_marker_hidden(rig, model, config, images):
    # Two markers in stereo leave the rotation about their chord free; the wire fixes it.
    T = tilted(0.5)
    left, right = images(T, seed=7)
    wire_cfg = synthetic_wire(config)
    pts = marker_points(rig, model, T, seed=2, hide=(2,))
    mo = PoseObservations.from_points(rig, model, pts)
    chord = frames.apply(T, model.marker_points)
    axis = (chord[1] - chord[0]) / np.linalg.norm(chord[1] - chord[0])
    T0 = T.copy()
    T0[:3, :3] = frames.so3_exp(axis * 0.15) @ T[:3, :3]  # 8.6 deg off about the chord
    T0[:3, 3] = chord[0] + frames.so3_exp(axis * 0.15) @ (T[:3, 3] - chord[0])
    assert not fit_pose(mo, T0, sigma_px=PIXEL_SIGMA).well_determined
    w = wire_observations(rig, model, (left, right), T0, wire_cfg, PIXEL_SIGMA)
    joint = refine_with_wire(mo, w, T0, sigma_px=PIXEL_SIGMA, max_iterations=10,
                             marker_sigma_px=wire_cfg.marker_sigma_px)
    assert joint.well_determined
    assert normal_error_deg(joint.T_ee_needle, T) < 1.0
    assert np.linalg.norm(joint.T_ee_needle[:3, 3] - T[:3, 3]) < 0.3e-3


def test_joint_observations_weigh_the_markers_by_their_sigma(rig, model, config, images):
    T = tilted(0.3)
    left, right = images(T)
    pts = marker_points(rig, model, T, bias_px=0.5)
    mo = PoseObservations.from_points(rig, model, pts)
    w = wire_observations(rig, model, (left, right), T, synthetic_wire(config), PIXEL_SIGMA)
    r1, J1 = mo.evaluate(T[:3, :3], T[:3, 3])
    r, J = JointObservations(mo, w, 1.0 / 3.0).evaluate(T[:3, :3], T[:3, 3])
    assert r.shape == (mo.n_points + w.n_points, 2)
    assert J.shape == (2 * r.shape[0], 6)
    np.testing.assert_allclose(r[: mo.n_points], r1 / 3.0)
    np.testing.assert_allclose(J[: 2 * mo.n_points], J1 / 3.0)


def test_features_default_to_markers_and_wire_needs_its_section(config):
    assert config.features == "markers"
    with pytest.raises(ConfigError, match="features"):
        dataclasses.replace(config, features="markers+wire", wire=None)


def test_the_markerless_mode_has_its_own_step(rig, model, config):
    pipe = NeedlePipeline(rig, model, dataclasses.replace(config, features="wire", wire=config.wire))
    assert pipe.wire is None
    assert pipe.markerless is not None


def test_pipeline_with_the_wire_tracks_a_still_tilted_needle(rig, model, config, images):
    T = tilted(0.3, depth=0.12)
    cfg = dataclasses.replace(config, features="markers+wire", wire=synthetic_wire(config))
    pipe = NeedlePipeline(rig, model, cfg)
    rng = np.random.default_rng(11)
    bg = (tissue_background(640, 480, rng), tissue_background(640, 480, rng))
    errs = []
    for k in range(8):
        left, right = render_stereo(rig, model, T, bg, rng=rng)
        est = pipe.process(left, right, k / 25.0)
        assert est.T_ee_needle is not None
        errs.append(normal_error_deg(est.T_ee_needle, T))
    assert est.covariance is not None
    assert max(errs) < 1.0
    assert np.linalg.norm(est.T_ee_needle[:3, 3] - T[:3, 3]) < 0.3e-3


@pytest.mark.parametrize("depth", [0.10, 0.15])
def test_the_wire_shows_an_arc_up_to_its_sagitta_limit(rig, model, config, depth):
    from estimation.wire_fit import MIN_SAGITTA_WIRE_WIDTHS, WireFeature
    feature = WireFeature.for_config(rig, model, dataclasses.replace(config, features="markers+wire"))
    assert feature is not None
    limit = np.degrees(np.arccos(MIN_SAGITTA_WIRE_WIDTHS * model.wire_diameter / model.radius))
    assert 75.0 < limit < 85.0  # the renders: the wire helped at 75 deg, and hurt at 90 deg
    # Tilted about the image's x axis, the needle centred on the optical axis: the tilt is exact.
    at = [frames.transform(frames.so3_exp(np.array([np.radians(t), 0.0, 0.0])), np.array([0.0, 0.0, depth]))
          for t in (0.0, limit - 0.5, limit + 0.5, 90.0)]
    assert [feature.sees_arc(T) for T in at] == [True, True, False, False]


def test_an_edge_on_needle_is_fitted_on_the_markers_alone(rig, model, config):
    """Near edge-on the markers+wire pipeline is the markers-only one, to the last digit, and counts it."""
    T = frames.transform(frames.so3_exp(np.array([np.radians(86.0), 0.0, 0.0])), np.array([0.002, -0.003, 0.12]))
    plain = NeedlePipeline(rig, model, config)
    wired = NeedlePipeline(rig, model, dataclasses.replace(config, features="markers+wire",
                                                           wire=synthetic_wire(config)))
    rng = np.random.default_rng(5)
    bg = (tissue_background(640, 480, rng), tissue_background(640, 480, rng))
    for k in range(6):
        left, right = render_stereo(rig, model, T, bg, rng=rng)
        a, b = plain.process(left, right, k / 25.0), wired.process(left, right, k / 25.0)
        assert (a.T_ee_needle is None) == (b.T_ee_needle is None)
        if a.T_ee_needle is not None:
            np.testing.assert_array_equal(a.T_ee_needle, b.T_ee_needle)
    assert a.T_ee_needle is not None
    assert wired.counters.wire_edge_on >= 6
    assert plain.counters.wire_edge_on == 0


@pytest.mark.parametrize("start_on_mirror", [True, False])
def test_a_track_left_on_the_mirror_is_turned_back_and_a_right_one_is_kept(rig, model, config, images,
                                                                           start_on_mirror):
    """`WireFeature.mirror_check`: a filter holding the face-on mirror of a 14 deg needle (the optimum an
    update never leaves) is re-initialised on the truth after `MIRROR_WINS_NEEDED` checks; one holding the
    truth never is."""
    from estimation.kalman import NeedleKalmanFilter
    from estimation.wire_fit import MIRROR_CHECK_EVERY_FRAMES, MIRROR_WINS_NEEDED, WireFeature

    T = tilted(0.25, depth=0.12)
    feature = WireFeature.for_config(rig, model, dataclasses.replace(config, features="markers+wire",
                                                                    wire=synthetic_wire(config)))
    assert feature is not None
    kf = NeedleKalmanFilter(config.filter)
    T0 = mirror_pose(T) if start_on_mirror else T
    assert normal_error_deg(T0, T) > 25.0 if start_on_mirror else True
    kf.initialise(0.0, T0, np.diag([1e-8] * 3 + [1e-4] * 3))
    left, right = images(T)
    switched = [feature.mirror_check(kf, marker_points(rig, model, T, seed=k), (left, right))
                for k in range(2 * MIRROR_CHECK_EVERY_FRAMES * MIRROR_WINS_NEEDED)]
    if start_on_mirror:
        assert switched.index(True) == MIRROR_CHECK_EVERY_FRAMES * MIRROR_WINS_NEEDED - 1  # the first chance
        assert normal_error_deg(kf.pose, T) < 2.0
    else:
        assert not any(switched)
        np.testing.assert_array_equal(kf.pose, T0)
