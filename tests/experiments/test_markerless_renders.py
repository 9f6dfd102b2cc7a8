"""The markerless mode (``features: wire``) on MuJoCo renders of a needle with no painted bands."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from estimation.state import TrackStatus
from experiments.estimation_accuracy import true_rig
from experiments.render_sequences import Scenario, render_sequence
from experiments.trial.sim import sim_config_for
from sim_bridge.world import SimWorld

pytestmark = pytest.mark.slow


def test_the_wire_alone_finds_and_holds_a_plain_needle_on_renders() -> None:
    model = NeedleModel.from_yaml()
    cfg = sim_config_for(model, "sim_gap.yaml")
    cfg = dataclasses.replace(cfg, needle=dataclasses.replace(
        cfg.needle, markers=dataclasses.replace(cfg.needle.markers, painted=False)))
    est = EstimationConfig.from_yaml()
    est = dataclasses.replace(est, features="wire", detector=dataclasses.replace(est.detector, colour_order="rgb"))
    errs = []
    with SimWorld(cfg) as world:
        pipe = NeedlePipeline(true_rig(cfg), model, est)
        for f in render_sequence(world, Scenario(name="m", depth_m=0.125, tilt_deg=40.0, duration_s=0.5), 3):
            # Plain steel: no green band pixels anywhere in the image.
            g = f.left.astype(int)
            assert not np.any((g[:, :, 1] - np.maximum(g[:, :, 0], g[:, :, 2])) > 60)
            e = pipe.process(f.left, f.right, f.t)
            assert e.status is TrackStatus.TRACKING
            assert e.T_ee_needle is not None
            n = math.degrees(math.acos(min(1.0, float(e.T_ee_needle[:3, 2] @ f.T_ee_needle[:3, 2]))))
            errs.append((float(np.linalg.norm(e.T_ee_needle[:3, 3] - f.T_ee_needle[:3, 3])), n))
    e_arr = np.array(errs)
    assert len(errs) >= 8
    # The markerless targets (docs/estimation.md, "Markerless"): 1 mm, 4 deg.
    assert e_arr[:, 0].mean() < 1.0e-3
    assert e_arr[:, 1].mean() < 4.0
    assert pipe.counters.init_ambiguous == 0
