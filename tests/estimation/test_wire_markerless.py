"""The markerless mode (``features: wire``): the whole-image search of estimation/wire_init.py, the wire's
ends (estimation/wire_ends.py) and the tracking step (estimation/wire_track.py), on the synthetic renderer
with no bands drawn (`render_stereo(..., markers=False)`; `SYNTHETIC_WIRE`'s ramps as in test_wire.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from estimation.pipeline import NeedlePipeline
from estimation.reprojection import fit_pose
from estimation.state import TrackStatus
from estimation.synthetic import render_stereo, tissue_background
from estimation.wire_init import WireInitialiser, WireInitStatus
from planner import frames
from tests.estimation.test_wire import normal_error_deg, synthetic_wire, tilted


def in_plane_deg(T: np.ndarray, T_true: np.ndarray) -> float:
    n = T_true[:3, 2]
    return math.degrees(math.atan2(float(np.cross(T_true[:3, 0], T[:3, 0]) @ n), float(T_true[:3, 0] @ T[:3, 0])))


@pytest.fixture
def wire_cfg(config):
    return dataclasses.replace(config, features="wire", wire=synthetic_wire(config))


@pytest.fixture
def initialiser(rig, model, wire_cfg):
    assert wire_cfg.wire is not None
    return WireInitialiser(rig, model, wire_cfg.wire, wire_cfg.tracker, wire_cfg.tracker.pixel_sigma, "bgr")


def plain(rig, model, T, seed=0, backgrounds=None):
    rng = np.random.default_rng(seed)
    bg = backgrounds or (tissue_background(640, 480, rng), tissue_background(640, 480, rng))
    return render_stereo(rig, model, T, bg, rng=rng, markers=False)


@pytest.mark.parametrize(("tilt", "depth"), [(0.0, 0.11), (0.35, 0.13), (0.9, 0.12), (1.2, 0.14)])
def test_the_arc_is_found_in_the_whole_image_without_markers(rig, model, initialiser, tilt, depth):
    T = tilted(tilt, depth=depth)
    res = initialiser.initialise(plain(rig, model, T, seed=int(tilt * 10)))
    assert res.status is WireInitStatus.FOUND, res.detail
    assert res.T_ee_needle is not None
    assert res.covariance is not None
    # Synthetic truth, 120-140 mm: 0.3 mm, 1.5 deg (the face-on tilt is the weakest), 1 deg about the normal.
    assert np.linalg.norm(res.T_ee_needle[:3, 3] - T[:3, 3]) < 0.3e-3
    assert normal_error_deg(res.T_ee_needle, T) < 1.5
    assert abs(in_plane_deg(res.T_ee_needle, T)) < 1.0


def test_an_edge_on_needle_is_refused_and_counted(rig, model, wire_cfg):
    T = tilted(math.radians(88.0), depth=0.12)
    pipe = NeedlePipeline(rig, model, wire_cfg)
    left, right = plain(rig, model, T)
    est = pipe.process(left, right, 0.0)
    assert est.status is TrackStatus.LOST
    assert est.T_ee_needle is None
    assert pipe.counters.init_ambiguous == 1
    assert pipe.counters.initialisations == 0


def test_two_arcs_are_refused(rig, model, initialiser):
    T1 = tilted(0.3, depth=0.12)
    T2 = frames.transform(T1[:3, :3], T1[:3, 3] + np.array([-0.03, 0.02, 0.0]))
    l1, r1 = plain(rig, model, T1)
    both = plain(rig, model, T2, seed=1, backgrounds=(l1, r1))
    res = initialiser.initialise(both)
    assert res.status is WireInitStatus.AMBIGUOUS
    assert res.T_ee_needle is None


def test_no_needle_is_no_arc(rig, model, initialiser):
    rng = np.random.default_rng(4)
    res = initialiser.initialise((tissue_background(640, 480, rng), tissue_background(640, 480, rng)))
    assert res.status is WireInitStatus.NO_ARC


def test_the_ends_fix_the_rotation_about_the_normal(rig, model, initialiser):
    T = tilted(0.5, depth=0.12)
    images = plain(rig, model, T, seed=3)
    T0 = frames.transform(frames.so3_exp(T[:3, 2] * math.radians(4.0)) @ T[:3, :3], T[:3, 3])
    # Jacobian of the ends' frozen residuals against finite differences of the pose (near the truth, inside
    # the Huber corner, where the weights are constant).
    near = initialiser.observations(images, T)
    near.freeze(T)
    r0, J = near.ends.evaluate(T[:3, :3], T[:3, 3])
    assert near.ends.last_used == 4  # both ends in both images
    assert np.abs(r0).max() < 2.0 * 0.3  # within 2 sigma of the truth (in units of pixel_sigma 0.3 px)
    h = 1e-7
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        r1, _ = near.ends.evaluate(frames.so3_exp(d[3:]) @ T[:3, :3], T[:3, 3] + d[:3])
        np.testing.assert_allclose((r1 - r0).reshape(-1) / h, -J[:, k], rtol=1e-3, atol=1e-2)
    obs = initialiser.observations(images, T0)
    obs.freeze(T0)
    ref, _ = initialiser.refine(images, T0) or (None, None)
    assert ref is not None
    assert abs(in_plane_deg(ref.T_ee_needle, T)) < 0.5  # from 4 deg off
    # Without the ends the arc alone leaves the rotation about the normal where it started.
    wire_only = fit_pose(obs.wire, T0, sigma_px=0.3)
    assert abs(in_plane_deg(wire_only.T_ee_needle, T)) > 2.0


def test_the_markerless_pipeline_follows_a_moving_needle(rig, model, wire_cfg):
    pipe = NeedlePipeline(rig, model, wire_cfg)
    rng = np.random.default_rng(5)
    bg = (tissue_background(640, 480, rng), tissue_background(640, 480, rng))
    R0 = tilted(0.4)[:3, :3]
    errs = []
    for k in range(15):
        t = k / 25.0
        # 25 mm/s across, 12 mm/s in depth, ~0.5 rad/s: a hand-held needle.
        T = frames.transform(frames.so3_exp(np.array([0.3 * math.sin(2 * t), 0.2 * t, 0.4 * t])) @ R0,
                             np.array([0.002 + 0.025 * t, -0.003, 0.12 + 0.012 * t]))
        left, right = render_stereo(rig, model, T, bg, rng=rng, markers=False)
        est = pipe.process(left, right, t)
        assert not est.still  # 25 mm/s
        assert est.status is TrackStatus.TRACKING
        assert est.T_ee_needle is not None
        errs.append((np.linalg.norm(est.T_ee_needle[:3, 3] - T[:3, 3]), normal_error_deg(est.T_ee_needle, T),
                     abs(in_plane_deg(est.T_ee_needle, T))))
    e = np.array(errs)
    assert e[:, 0].max() < 0.4e-3
    assert e[:, 1].max() < 1.5
    assert e[:, 2].max() < 1.5
    c = pipe.counters
    assert c.initialisations == 1
    assert c.measurements_accepted == 15
    assert c.measurements_gated == 0


def test_a_still_needle_is_called_still_after_the_dwell(rig, model, wire_cfg):
    pipe = NeedlePipeline(rig, model, wire_cfg)
    T = tilted(0.5, depth=0.12)
    rng = np.random.default_rng(6)
    bg = (tissue_background(640, 480, rng), tissue_background(640, 480, rng))
    still = []
    for k in range(13):
        left, right = render_stereo(rig, model, T, bg, rng=rng, markers=False)
        still.append(pipe.process(left, right, k / 25.0).still)
    # dwell 0.4 s (configs/estimation.yaml), less one 40 ms frame's slack: the first 9 frames (up to 0.32 s
    # of history) cannot be still; the last are.
    assert not any(still[:9])
    assert all(still[-2:])


def test_the_markerless_mode_coasts_through_blown_out_frames(rig, model, wire_cfg):
    """The exposure test guards the markerless step too: a blown-out pair is not searched, the filter
    coasts and the frame is counted; no jump of the pose (`fault_checks.worst_jump`)."""
    from tests.estimation.fault_checks import K_SIGMA, worst_jump
    from tests.estimation.test_faults import EXPOSURE, scaled

    pipe = NeedlePipeline(rig, model, dataclasses.replace(wire_cfg, exposure=EXPOSURE))
    T = tilted(0.4, depth=0.12)
    rng = np.random.default_rng(8)
    bg = (tissue_background(640, 480, rng), tissue_background(640, 480, rng))
    ests = []
    for k in range(14):
        left, right = render_stereo(rig, model, T, bg, rng=rng, markers=False)
        if 8 <= k < 11:
            left, right = scaled(left, 3.0), scaled(right, 3.0)
        est = pipe.process(left, right, k / 25.0)
        ests.append(est)
        assert est.status is (TrackStatus.COASTING if 8 <= k < 11 else TrackStatus.TRACKING)
    assert pipe.counters.frames_overexposed == 3
    assert pipe.counters.lost_events == 0
    assert worst_jump(ests, [T] * len(ests)) < K_SIGMA
    assert np.linalg.norm(est.T_ee_needle[:3, 3] - T[:3, 3]) < 0.5e-3
