"""Markers vs markers + wire on MuJoCo renders (sim_gap.yaml: pixel noise 2 levels), still needles.

The accuracy figures of estimation/wire.py's weights (configs/estimation.yaml ``wire``): six poses from
face-on to 60 deg tilted at 100-145 mm, 10 frames each (~40 s: the world, 60 renders, both pipelines).
"""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import numpy as np
import pytest

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from planner.frames import inverse, so3_exp, transform

pytestmark = pytest.mark.slow

# (tilt [deg], in-plane tilt axis angle [rad], depth [m]): face-on cases, where the markers alone err most.
CASES = ((0.0, 0.0, 0.12), (3.0, 1.0, 0.145), (10.0, 2.0, 0.10), (20.0, 0.5, 0.12), (40.0, 2.5, 0.145),
         (60.0, 4.0, 0.12))
FRAMES = 10


def normal_error_deg(T: np.ndarray, T_true: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(T[:3, 2] @ T_true[:3, 2], -1.0, 1.0))))


@pytest.fixture(scope="module")
def renders():
    from sim_bridge.world import SimWorld

    with SimWorld("configs/sim_gap.yaml") as world:
        world.reset(episode_seed=7)
        gt = world.ground_truth
        T0, TL = gt.T_world_needle(), gt.T_world_camera("left")
        out = []
        for tilt, phi, depth in CASES:
            axis = np.array([np.cos(phi), np.sin(phi), 0.0])
            R = T0[:3, :3] @ so3_exp(axis * np.radians(tilt))
            c = (TL @ np.array([0.003, -0.002, depth, 1.0]))[:3]
            world.grasper.move_needle_to(transform(R, c), world.time, 0.1)
            world.run_for(0.3)
            T_true = inverse(TL) @ gt.T_world_needle()
            pairs = []
            for _ in range(FRAMES):
                world.run_for(0.04)
                f = world.camera.capture_now()
                pairs.append((f.left, f.right))
            out.append((T_true, pairs))
        rig = StereoRig.parallel(640, 480, gt.rig.intrinsics.fx, gt.rig.baseline)
    return rig, out


def run(rig: StereoRig, config: EstimationConfig, cases) -> tuple[list[float], list[float]]:
    model = NeedleModel.from_yaml()
    normal, centre = [], []
    for T_true, pairs in cases:
        pipe = NeedlePipeline(rig, model, config)
        est = None
        for k, (left, right) in enumerate(pairs):
            est = pipe.process(left, right, k / 25.0)
        assert est is not None
        assert est.T_ee_needle is not None
        normal.append(normal_error_deg(est.T_ee_needle, T_true))
        centre.append(float(np.linalg.norm(est.T_ee_needle[:3, 3] - T_true[:3, 3])))
    return normal, centre


def test_the_wire_sets_the_plane_on_mujoco_renders(renders):
    rig, cases = renders
    base = EstimationConfig.from_yaml()
    markers = dataclasses.replace(base, detector=dataclasses.replace(base.detector, colour_order="rgb"))
    wire = dataclasses.replace(markers, features="markers+wire")
    n_m, c_m = run(rig, markers, cases)
    n_w, c_w = run(rig, wire, cases)
    print(f"normal error [deg] markers {np.round(n_m, 2)} -> markers+wire {np.round(n_w, 2)}")
    print(f"centre error [mm] markers {np.round(np.array(c_m) * 1e3, 2)} -> markers+wire "
          f"{np.round(np.array(c_w) * 1e3, 2)}")
    assert np.mean(n_w) < 2.0  # the still-needle target (markers alone: ~5 deg mean, up to 20)
    assert max(n_w) < 5.0
    assert np.mean(n_w) < 0.5 * np.mean(n_m)
    assert np.mean(c_w) < 0.8e-3  # measured 0.49 mm (markers alone 1.34 mm)
