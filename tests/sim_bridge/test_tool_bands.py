"""The tool bands (issue 15): drawn from the kinematic config's `tool_features` only with ``arm.tool_bands``,
where planner's FK puts them, and seen as orange-yellow in the endoscope's image."""

from __future__ import annotations

import dataclasses

import cv2
import mujoco
import numpy as np
import pytest

from planner.errors import ConfigError
from planner.frames import apply, inverse
from planner.kinematics import PSM
from planner.psm_params import load_psm_params
from sim_bridge.config import SimConfig, load_sim_config
from sim_bridge.psm_mjcf import (
    SHAFT_RADIUS,
    TOOL_BAND_PREFIX,
    TOOL_BAND_RGBA,
    WRIST_RADIUS,
    check_arm_config,
    tool_band_geom,
)
from sim_bridge.world import SimWorld

POSE_TOL = 1e-9  # [m] and [-]: MuJoCo's chain and planner's FK are the same MDH numbers
# OpenCV HSV (hue 0-180): orange-yellow, far from the needle's green (35-85) (issue 15's design).
HUE_RANGE = (10, 30)
MIN_SATURATION = 120
SURFACE_PX = 2.0  # [px] how near the band's visible surface point an orange pixel must be (anti-aliasing)


def banded(cfg: SimConfig) -> SimConfig:
    return dataclasses.replace(cfg, arm=dataclasses.replace(cfg.arm, tool_bands=True))


@pytest.fixture(scope="module")
def bands_world():
    cfg = load_sim_config("sim_default.yaml")
    assert cfg.reality_gap.is_zero  # the reality gap is off: MuJoCo's joints are the nominal ones
    w = SimWorld(banded(cfg))
    yield w
    w.close()


def _geom_ids(world: SimWorld) -> list[int]:
    prefix = world.env.robots[0].robot_model.naming_prefix
    m = world.env.mj.model
    return [m.geom(prefix + tool_band_geom(f.name)).id for f in world.params.tool_features]


def orange_mask(image: np.ndarray) -> np.ndarray:
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    return (hsv[..., 0] >= HUE_RANGE[0]) & (hsv[..., 0] <= HUE_RANGE[1]) & (hsv[..., 1] > MIN_SATURATION)


def test_tool_bands_are_off_by_default() -> None:
    assert load_sim_config("sim_default.yaml").arm.tool_bands is False


def test_band_geoms_sit_where_planner_fk_puts_the_features(bands_world: SimWorld) -> None:
    """Random joint vectors written straight into MuJoCo: each band geom's centre and axis equal
    `PSM.tool_feature_points/axes` mapped through the sim's rc frame; its size is the feature's."""
    w = bands_world
    psm = PSM(w.params)
    m, d = w.env.mj.model, w.env.mj.data
    ids = _geom_ids(w)
    features = w.params.tool_features
    for g, f in zip(ids, features, strict=True):
        np.testing.assert_allclose(m.geom_size[g][:2], [0.5 * f.diameter_m, 0.5 * f.length_m], rtol=1e-12)
        np.testing.assert_allclose(m.geom_rgba[g], [float(v) for v in TOOL_BAND_RGBA.split()])
        assert (m.geom_contype[g], m.geom_conaffinity[g], m.geom_group[g]) == (0, 0, 1)
    qadr = w.env.ids.arm_qpos_adr
    rng = np.random.default_rng(15)
    try:
        for _ in range(20):
            q = rng.uniform(psm.lower, psm.upper)
            d.qpos[qadr] = q
            mujoco.mj_kinematics(m, d)
            T_world_rc = w.ground_truth.T_world_rc()
            p_world = apply(T_world_rc, psm.tool_feature_points(q))
            a_world = psm.tool_feature_axes(q) @ T_world_rc[:3, :3].T
            np.testing.assert_allclose(d.geom_xpos[ids], p_world, rtol=0, atol=POSE_TOL)
            np.testing.assert_allclose(d.geom_xmat[ids].reshape(-1, 3, 3)[:, :, 2], a_world, rtol=0, atol=POSE_TOL)
            # Ground truth reads the same points from the link bodies' poses.
            np.testing.assert_allclose(w.ground_truth.tool_feature_points_world(), p_world, rtol=0, atol=POSE_TOL)
            np.testing.assert_allclose(apply(inverse(T_world_rc), w.ground_truth.tool_feature_points_world()),
                                       psm.tool_feature_points(q), rtol=0, atol=POSE_TOL)
    finally:
        w.reset()


def test_band_diameters_sit_on_the_drawn_tool(bands_world: SimWorld) -> None:
    """Each band is wider than the geom it is painted on (else it is hidden inside it), by 0.2 mm."""
    under = {"tool_roll": SHAFT_RADIUS, "wrist_pitch": WRIST_RADIUS}
    for f in bands_world.params.tool_features:
        assert 0.5 * f.diameter_m - under[f.link] == pytest.approx(0.0001, abs=1e-12)


def test_tool_bands_without_tool_features_are_refused() -> None:
    cfg = banded(load_sim_config("sim_default.yaml"))
    params = dataclasses.replace(load_psm_params(cfg.arm.kinematics), tool_features=())
    with pytest.raises(ConfigError) as info:
        check_arm_config(params, cfg.arm)
    assert info.value.key_path == "arm.tool_bands"


def test_without_tool_bands_no_band_geom_exists(world: SimWorld) -> None:
    assert world.cfg.arm.tool_bands is False
    m = world.env.mj.model
    prefix = world.env.robots[0].robot_model.naming_prefix
    for f in world.params.tool_features:
        with pytest.raises(KeyError):
            m.geom(prefix + tool_band_geom(f.name))
    assert not any(TOOL_BAND_PREFIX in m.geom(g).name for g in range(m.ngeom))
    # Ground truth of the features does not need them drawn.
    assert world.ground_truth.tool_feature_points_world().shape == (len(world.params.tool_features), 3)


def _visible_surface_points(w: SimWorld) -> np.ndarray:
    """The middle of each band's surface on the camera's side: centre + radius x (the direction to the left
    camera, made perpendicular to the axis). An oblique view sees the band there, not at its axis centre,
    whose ray hits the shaft's surface up to a few mm along the axis (docs/psm.md "Tool features")."""
    gt = w.ground_truth
    prefix = w.env.robots[0].robot_model.naming_prefix
    m, d = w.env.mj.model, w.env.mj.data
    eye = gt.T_world_camera("left")[:3, 3]
    out = []
    for f, c in zip(w.params.tool_features, gt.tool_feature_points_world(), strict=True):
        a = d.geom_xmat[m.geom(prefix + tool_band_geom(f.name)).id].reshape(3, 3)[:, 2]
        v = eye - c
        v -= (v @ a) * a
        out.append(c + 0.5 * f.diameter_m * v / np.linalg.norm(v))
    return np.array(out)


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.14, 0.0, 0.0, 0.0), (0.05, 0.0, 0.14, 0.8, 0.3, -0.3)])
def test_left_image_shows_orange_where_the_bands_project(bands_world: SimWorld, q: tuple[float, ...]) -> None:
    w = bands_world
    w.reset()
    w.arm.move_jp(np.array(q))
    while w.arm.is_busy():
        w.tick()
    image = w.camera.capture_now(apply_faults=False).left
    mask = orange_mask(image)
    ys, xs = np.nonzero(mask)
    gt = w.ground_truth
    centres, depth = gt.rig.project(gt.tool_feature_points_world(), "left")
    surface, _ = gt.rig.project(_visible_surface_points(w), "left")
    f_px = gt.rig.intrinsics.fy
    h, w_px = image.shape[:2]
    for k, f in enumerate(w.params.tool_features):
        assert 0 <= centres[k, 0] < w_px, f.name
        assert 0 <= centres[k, 1] < h, f.name
        d_surface = np.hypot(xs - surface[k, 0], ys - surface[k, 1]).min()
        assert d_surface <= SURFACE_PX, f"{f.name}: no orange pixel within {SURFACE_PX} px of {surface[k]}"
        # The axis centre itself is inside the band's outline: within its projected radius of orange.
        radius_px = 0.5 * f.diameter_m * f_px / depth[k]
        d_centre = np.hypot(xs - centres[k, 0], ys - centres[k, 1]).min()
        assert d_centre <= radius_px, f"{f.name}: nearest orange {d_centre:.1f} px > radius {radius_px:.1f} px"
    # The needle's green markers are not orange: the mask stays on the tool.
    far = np.min([np.hypot(xs - c[0], ys - c[1]) for c in gt.marker_pixels("left")], axis=0)
    assert far.min() > 3.0


def test_orange_appears_only_with_tool_bands(world: SimWorld) -> None:
    world.reset()
    world.arm.move_jp(np.array([0.0, 0.0, 0.14, 0.0, 0.0, 0.0]))
    while world.arm.is_busy():
        world.tick()
    assert orange_mask(world.camera.capture_now(apply_faults=False).left).sum() == 0


def test_the_tool_occlusion_fault_hides_bands_in_streamed_frames() -> None:
    """`camera.faults.tool_occlusion_probability`: a hidden band shows no orange where it projects, the others
    still do; the bands are hidden for `marker_occlusion_frames` frames in a row."""
    cfg = banded(load_sim_config("sim_default.yaml"))
    faults = dataclasses.replace(cfg.camera.faults, tool_occlusion_probability=0.3, marker_occlusion_frames=2)
    w = SimWorld(dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, faults=faults)))
    try:
        w.reset()
        w.arm.move_jp(np.array([0.0, 0.0, 0.14, 0.0, 0.0, 0.0]))
        while w.arm.is_busy():
            w.tick()
        gt = w.ground_truth
        centres, depth = gt.rig.project(gt.tool_feature_points_world(), "left")
        radius_px = [0.5 * f.diameter_m * gt.rig.intrinsics.fy / z for f, z in zip(w.params.tool_features, depth,
                                                                                 strict=True)]
        seen_hidden, seen_visible, last = 0, 0, None
        for _ in range(round(40 / (cfg.camera.rate * w.period))):  # 40 frames
            w.tick()
            frame = w.camera.latest()
            if frame is None or frame is last:
                continue
            last = frame
            hidden = set(w.camera.occluded_tool_bands)
            ys, xs = np.nonzero(orange_mask(frame.left))
            for k in range(len(w.params.tool_features)):
                near = bool(np.hypot(xs - centres[k, 0], ys - centres[k, 1]).min(initial=np.inf) <= radius_px[k])
                assert near is (k not in hidden), (k, hidden)
                seen_hidden += k in hidden
                seen_visible += k not in hidden
        assert seen_hidden >= 5
        assert seen_visible >= 5
    finally:
        w.close()
