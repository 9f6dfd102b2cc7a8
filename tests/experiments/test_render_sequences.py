"""Rendered sequences (experiments.render_sequences): the scene is where the scenario says, and reproducible."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from experiments.render_sequences import MarkerVisibility, Scenario, render_sequence, scenario_sim_config
from sim_bridge.config import load_sim_config
from sim_bridge.errors import InvalidEnvArgument
from sim_bridge.world import SimWorld

pytestmark = pytest.mark.slow


def test_a_still_scene_is_placed_as_named_and_reproduced_by_its_seed() -> None:
    sc = Scenario(name="s", depth_m=0.11, tilt_deg=35.0, duration_s=0.3)
    with SimWorld(load_sim_config("sim_gap.yaml")) as world:
        a = list(render_sequence(world, sc, episode_seed=7))
        b = list(render_sequence(world, sc, episode_seed=7))
        c = list(render_sequence(world, sc, episode_seed=8))
        K = world.ground_truth.rig.intrinsics
    assert 5 <= len(a) <= 8  # 25 Hz for 0.3 s, less the drops and the 40 ms latency of sim_gap.yaml
    for fa, fb in zip(a, b, strict=True):
        assert fa.t == fb.t
        assert np.array_equal(fa.left, fb.left)
        assert np.array_equal(fa.T_ee_needle, fb.T_ee_needle)
    assert not np.array_equal(a[0].left, c[0].left)  # another episode: other pixel noise
    for f in a:
        T = f.T_ee_needle  # the truth, in the left camera's optical frame
        assert T[:3, 3] == pytest.approx([0.0, 0.0, 0.11], abs=2e-4)  # on the optical axis, 110 mm away
        tilt = math.degrees(math.acos(-T[2, 2]))  # the normal against the line of sight (-z)
        assert tilt == pytest.approx(35.0, abs=0.5)
        u, v = K.project(T[:3, 3][None])[0]
        assert (u, v) == pytest.approx((K.cx, K.cy), abs=1.0)
    assert all(b.t > a_.t for a_, b in itertools.pairwise(a))


def test_a_moved_hold_needs_its_own_world() -> None:
    sc = Scenario(name="o", hold_fraction_from_tip=0.8, duration_s=0.1)
    cfg = load_sim_config("sim_default.yaml")
    assert scenario_sim_config(cfg, sc).grasper.hold_arc_fraction_from_tip == 0.8
    with SimWorld(cfg) as world, pytest.raises(InvalidEnvArgument, match="hold_fraction_from_tip"):
        next(render_sequence(world, sc, 0))


def test_the_band_under_the_grasper_shows_fewer_pixels() -> None:
    sc = Scenario(name="o", tilt_deg=20.0, duration_s=0.2, hold_fraction_from_tip=8.0 / 9.0)
    free = Scenario(name="f", tilt_deg=20.0, duration_s=0.2)
    cfg = load_sim_config("sim_default.yaml")
    counts = {}
    for s in (sc, free):
        with SimWorld(scenario_sim_config(cfg, s)) as world:
            vis = MarkerVisibility(world)
            try:
                counts[s.name] = next(render_sequence(world, s, 0, vis)).marker_pixels
            finally:
                vis.close()
    assert counts["f"].min() > 40  # every band in both views: ~3 mm x 1 mm at 120 mm, f = 579 px
    # The tail band (index 2: MARKER_GEOMS run tip-side first) loses pixels under the grasper's jaws.
    assert (counts["o"][:, 2] < 0.8 * counts["f"][:, 2]).all()
    assert counts["o"][:, :2] == pytest.approx(counts["f"][:, :2], rel=0.15)
