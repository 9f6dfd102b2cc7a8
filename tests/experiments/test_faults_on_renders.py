"""Bad input and faults on MuJoCo renders (docs/estimation.md, "Bad input and faults"), markers and
markers + wire: a still needle rendered once (`experiments.render_sequences`, sim_gap.yaml), then
perturbed in image space: blown-out and dark frames (intensity x3, x0.1), the needle leaving the view
(both images shifted sideways, as a panning endoscope), a second green object drifting through a
marker's search window. Each: a typed status, a counted event, no jump of the pose
(tests/estimation/fault_checks.py). ~60-90 s on a loaded core (75 renders, 8 pipeline runs)."""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import cv2
import numpy as np
import pytest

from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from estimation.state import TrackStatus
from experiments.estimation_accuracy import true_rig
from experiments.render_sequences import Scenario, render_sequence
from planner import frames
from sim_bridge.config import load_sim_config
from tests.estimation.fault_checks import K_SIGMA, worst_jump
from tests.estimation.test_faults import EXPOSURE, scaled

pytestmark = pytest.mark.slow

FEATURES = ("markers", "markers+wire")
# The renders' band colour (RGB) as sim_default.yaml paints it, lit: hue ~60, saturated.
GREEN_RGB = (40, 170, 40)
# The panning endoscope's image shift [px per frame]: 200 px/s, ~40 mm/s at 120 mm; the needle (~80 px
# across, at the image centre) is out of view after ~50 of the ~70 frames (25 Hz, 5 % dropped).
SHIFT_PX = 8.0


@pytest.fixture(scope="module")
def scene():
    from sim_bridge.world import SimWorld

    sim_cfg = load_sim_config("sim_gap.yaml")
    sc = Scenario(name="still", depth_m=0.12, tilt_deg=20.0, duration_s=3.0)
    with SimWorld(sim_cfg) as world:
        seq = [(f.left, f.right, f.t, f.T_ee_needle) for f in render_sequence(world, sc, 11)]
    return true_rig(sim_cfg), seq


def config(features: str) -> EstimationConfig:
    base = EstimationConfig.from_yaml()
    return dataclasses.replace(base, features=features, exposure=EXPOSURE,
                               detector=dataclasses.replace(base.detector, colour_order="rgb"))


def run(rig, features: str, seq, perturb) -> tuple[list, list]:
    pipe = NeedlePipeline(rig, NeedleModel.from_yaml(), config(features))
    ests, truths = [], []
    for k, (left, right, t, T) in enumerate(seq):
        left, right = perturb(k, left, right, T)
        ests.append(pipe.process(left, right, t))
        truths.append(T)
    return ests, truths


@pytest.mark.parametrize("features", FEATURES)
def test_blown_out_and_dark_frames_coast(scene, features: str) -> None:
    rig, seq = scene

    def perturb(k, left, right, T):
        if 30 <= k < 34:
            return scaled(left, 3.0), scaled(right, 3.0)
        if 45 <= k < 49:
            return scaled(left, 0.1), scaled(right, 0.1)
        return left, right

    ests, truths = run(rig, features, seq, perturb)
    c = ests[-1].counters
    assert c.frames_overexposed == 4
    assert c.frames_underexposed == 4
    assert all(ests[k].status is TrackStatus.COASTING for k in (*range(30, 34), *range(45, 49)))
    assert c.lost_events == 0
    assert ests[-1].status is TrackStatus.TRACKING
    assert worst_jump(ests[5:], truths[5:]) < K_SIGMA


@pytest.mark.parametrize("features", FEATURES)
def test_the_needle_leaving_the_view(scene, features: str) -> None:
    rig, seq = scene

    def perturb(k, left, right, T):
        dx = SHIFT_PX * k  # from the first frame (a still needle that starts moving is another case)
        M = np.float32([[1.0, 0.0, dx], [0.0, 1.0, 0.0]])
        return tuple(cv2.warpAffine(img, M, (img.shape[1], img.shape[0]), borderMode=cv2.BORDER_REPLICATE)
                     for img in (left, right))

    ests, _ = run(rig, features, seq, perturb)
    c = ests[-1].counters
    assert c.needle_out_of_view > 0
    # The track may be lost early and re-initialised on the needle's still visible part.
    assert c.lost_events >= 1
    assert ests[-1].status is TrackStatus.LOST
    # The truth of the shifted images: the needle turned with the panning camera (x ~ z * dx / f).
    truths = []
    for k, (_, _, _, T) in enumerate(seq):
        a = np.arctan(SHIFT_PX * k / rig.left.fx)
        truths.append(frames.transform(frames.so3_exp(np.array([0.0, a, 0.0])), np.zeros(3)) @ T)
    assert worst_jump(ests[5:], truths[5:]) < K_SIGMA


@pytest.mark.parametrize("features", FEATURES)
def test_a_second_green_object(scene, features: str) -> None:
    rig, seq = scene
    model = NeedleModel.from_yaml()

    def perturb(k, left, right, T):
        if k < 20:
            return left, right
        # A green disc 2 mm across, at the tail band's disparity, drifting from 4 mm to 1.5 mm beside it.
        p = frames.apply(T, model.marker_points)[0] + np.array([0.004 - 0.0025 * min(1.0, (k - 20) / 40), 0.0, 0.0])
        uvl, uvr = rig.project_ideal(p[None])
        r_px = round(rig.left.fx * 0.001 / p[2])
        out = []
        for img, uv in ((left, uvl[0]), (right, uvr[0])):
            img = img.copy()
            cv2.circle(img, (round(uv[0]), round(uv[1])), r_px, GREEN_RGB, -1, cv2.LINE_AA)
            out.append(img)
        return out[0], out[1]

    ests, truths = run(rig, features, seq, perturb)
    c = ests[-1].counters
    assert c.spurious_blobs + c.fragments + c.views_merged + c.views_dropped_by_consistency > 0
    assert all(e.status is not TrackStatus.LOST for e in ests)
    assert worst_jump(ests[5:], truths[5:]) < K_SIGMA
    for e, T in zip(ests[10:], truths[10:], strict=True):
        assert np.linalg.norm(e.T_ee_needle[:3, 3] - T[:3, 3]) < 4e-3
