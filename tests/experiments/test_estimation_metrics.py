"""The estimation-accuracy job's metric maths on known answers, and its config (quick: no world, no render)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from estimation.needle import NeedleModel
from experiments.config import build, read_yaml
from experiments.estimation_accuracy import (
    EstimationAccuracyConfig,
    default_scenarios,
    episode_seed,
    estimation_config,
)
from experiments.estimation_metrics import nees_summary, pose_error, summarise_errors
from experiments.render_sequences import Scenario
from planner.errors import ConfigError
from planner.frames import rot_axis_angle, rot_x, rot_z, transform

MODEL = NeedleModel.from_yaml()
TAIL, TIP = MODEL.points_at(np.array(MODEL.end_angles))
CHORD = TIP - TAIL
# A tilted needle 125 mm in front of the camera.
T_TRUE = transform(rot_axis_angle(np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5]), 2.5),
                   np.array([0.004, -0.003, 0.125]))


def _rotated(R_needle: np.ndarray, dp: np.ndarray | None = None) -> np.ndarray:
    """T_TRUE turned by `R_needle` in the needle's own frame, its centre moved by `dp` [m] in ee."""
    T = T_TRUE.copy()
    T[:3, :3] = T_TRUE[:3, :3] @ R_needle
    if dp is not None:
        T[:3, 3] += dp
    return T


def test_the_true_pose_scores_zero() -> None:
    e = pose_error(T_TRUE, T_TRUE, np.eye(6) * 1e-6, CHORD)
    assert np.allclose(e.centre_ee, 0.0)
    assert e.normal_deg == pytest.approx(0.0, abs=1e-6)
    assert e.rotation_deg == pytest.approx(0.0, abs=1e-6)
    assert e.in_plane_deg == pytest.approx(0.0, abs=1e-6)
    assert not e.normal_flipped
    assert not e.tip_tail_reversed
    assert e.nees_pose == pytest.approx(0.0, abs=1e-9)


def test_a_flipped_plane_scores_180_deg_and_counts_as_a_flip() -> None:
    # 180 deg about the needle's x (its tail-marker axis): the normal reversed, the tail-to-tip chord (along
    # x, the half circle's ends being diametric) kept.
    e = pose_error(_rotated(rot_x(math.pi)), T_TRUE, None, CHORD)
    assert e.normal_deg == pytest.approx(180.0, abs=1e-6)
    assert e.normal_flipped
    assert not e.tip_tail_reversed
    assert e.in_plane_deg == pytest.approx(0.0, abs=1e-6)
    assert math.isnan(e.nees_centre)
    assert math.isnan(e.nees_pose)


def test_a_half_turn_in_the_plane_reverses_tip_and_tail_with_the_normal_kept() -> None:
    e = pose_error(_rotated(rot_z(math.pi)), T_TRUE, None, CHORD)
    assert e.normal_deg == pytest.approx(0.0, abs=1e-6)
    assert not e.normal_flipped
    assert e.tip_tail_reversed
    assert abs(e.in_plane_deg) == pytest.approx(180.0, abs=1e-6)


def test_tilt_and_in_plane_errors_are_told_apart() -> None:
    tilt = pose_error(_rotated(rot_x(math.radians(7.0))), T_TRUE, None, CHORD)
    assert tilt.normal_deg == pytest.approx(7.0, abs=1e-9)
    assert tilt.in_plane_deg == pytest.approx(0.0, abs=1e-9)  # a turn about x leaves x where it was
    spin = pose_error(_rotated(rot_z(math.radians(-4.0))), T_TRUE, None, CHORD)
    assert spin.normal_deg == pytest.approx(0.0, abs=1e-6)
    assert spin.in_plane_deg == pytest.approx(-4.0, abs=1e-9)
    assert spin.rotation_deg == pytest.approx(4.0, abs=1e-9)


def test_a_known_offset_gives_that_centre_error_per_axis_and_its_nees() -> None:
    dp = np.array([0.001, -0.002, 0.003])  # [m] in ee: x right, y down, z depth
    sigma = np.array([0.5e-3, 0.5e-3, 2e-3, 0.01, 0.01, 0.01])
    e = pose_error(_rotated(np.eye(3), dp), T_TRUE, np.diag(sigma**2), CHORD)
    assert np.allclose(e.centre_ee, dp)
    assert e.nees_centre == pytest.approx(2.0**2 + 4.0**2 + 1.5**2)
    assert e.nees_pose == pytest.approx(e.nees_centre)  # no rotation error
    s = summarise_errors([e, e], ["tracking", "coasting"])
    assert s["centre_mm"]["mean"] == pytest.approx(math.sqrt(14.0))
    assert s["centre_x_mm"]["mean"] == pytest.approx(1.0)
    assert s["centre_y_mm"]["bias"] == pytest.approx(-2.0)
    assert s["centre_z_mm"]["rms"] == pytest.approx(3.0)
    assert s["fraction_measured"] == 0.5
    assert s["fraction_coasted"] == 0.5
    assert s["fraction_lost"] == 0.0


def test_the_nees_of_a_rotation_error_uses_the_filters_convention() -> None:
    # R_true = exp(dtheta) R_est: an estimate turned by -w (in ee) has dtheta = +w.
    w = np.array([0.0, 0.02, 0.0])
    T_est = T_TRUE.copy()
    T_est[:3, :3] = rot_axis_angle(w / np.linalg.norm(w), -np.linalg.norm(w)) @ T_TRUE[:3, :3]
    P = np.diag([1e-6, 1e-6, 1e-6, 1e-4, 4e-4, 1e-4])
    e = pose_error(T_est, T_TRUE, P, CHORD)
    assert e.nees_pose == pytest.approx(0.02**2 / 4e-4, rel=1e-6)


def test_a_persisting_flip_is_one_event_and_lost_frames_have_no_pose() -> None:
    good = pose_error(T_TRUE, T_TRUE, None, CHORD)
    flip = pose_error(_rotated(rot_x(math.pi)), T_TRUE, None, CHORD)
    errors = [good, flip, flip, flip, good, None, flip]
    s = summarise_errors(errors, ["tracking"] * 5 + ["lost", "tracking"])
    assert s["frames"] == 7
    assert s["frames_with_pose"] == 6
    assert s["flip_frames"] == 4
    assert s["flip_events"] == 2
    assert s["flip_rate"] == pytest.approx(4 / 6)
    assert s["normal_deg"]["max"] == pytest.approx(180.0)
    assert s["fraction_lost"] == pytest.approx(1 / 7)
    assert summarise_errors([None], ["lost"]) == {"frames": 1, "frames_with_pose": 0, "fraction_measured": 0.0,
                                                  "fraction_coasted": 0.0, "fraction_lost": 1.0}


def test_nees_of_a_consistent_estimator_falls_inside_its_bounds_and_an_overconfident_one_does_not() -> None:
    rng = np.random.default_rng(0)
    consistent = nees_summary(list(rng.chisquare(3, 400)), 3)
    # The mean of 400 chi2(3) draws is ~N(3, 6/400): 95 % within 3 +- 1.96 x 0.122.
    half = 1.96 * math.sqrt(6 / 400)
    assert consistent["mean_bounds"] == pytest.approx([3.0 - half, 3.0 + half], abs=0.01)
    assert consistent["consistent"]
    assert consistent["fraction_above"] == pytest.approx(0.025, abs=0.02)
    over = nees_summary(list(10.0 * rng.chisquare(3, 400)), 3)  # covariance 10x too small
    assert not over["consistent"]
    assert over["fraction_above"] > 0.5


def test_the_config_refuses_duplicate_scenarios_and_bad_scenes() -> None:
    with pytest.raises(ConfigError, match="distinct names"):
        EstimationAccuracyConfig(job="estimation_accuracy",
                                 scenarios=(Scenario(name="a"), Scenario(name="a", tilt_deg=10.0)))
    with pytest.raises(ConfigError, match="tilt_deg"):
        Scenario(name="a", tilt_deg=95.0)
    with pytest.raises(ConfigError, match="depth_m"):
        Scenario(name="a", depth_m=0.5)
    names = [s.name for s in default_scenarios()]
    assert len(names) == len(set(names))
    assert {"grasp", "follow_wander", "tail_band_under_grasper"} <= set(names)


def test_estimation_overrides_and_features_reach_the_estimator_config() -> None:
    cfg = EstimationAccuracyConfig(job="estimation_accuracy", estimation={"tracker": {"pixel_sigma": 0.5}})
    est = estimation_config(cfg)
    assert est.tracker.pixel_sigma == 0.5
    assert est.detector.colour_order == "rgb"
    with pytest.raises(ConfigError, match="no_such_key"):
        estimation_config(EstimationAccuracyConfig(job="estimation_accuracy", estimation={"no_such_key": 1}))
    assert est.features == "markers+wire"  # the trials' default (issue 14)
    markers = estimation_config(EstimationAccuracyConfig(job="estimation_accuracy", needle_features="markers"))
    assert markers.features == "markers"


def test_the_shipped_config_runs_the_default_scenarios_with_seeds_from_their_names() -> None:
    path = Path(__file__).resolve().parents[2] / "configs" / "estimation_accuracy.yaml"
    cfg = build(EstimationAccuracyConfig, read_yaml(path))
    assert cfg.scenarios == default_scenarios()
    assert cfg.sim_config == "sim_gap.yaml"
    assert cfg.needle_features == "markers+wire"
    assert episode_seed(0, "grasp") == episode_seed(0, "grasp") != episode_seed(0, "grasp_face_on")
    assert episode_seed(1, "grasp") != episode_seed(0, "grasp")


def test_the_sequence_generator_does_not_import_the_estimator() -> None:
    import ast

    import experiments.render_sequences as rs

    tree = ast.parse(Path(rs.__file__).read_text())
    imported = {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not any(m == "estimation" or m.startswith("estimation.") for m in imported)
    assert "sim_bridge.world" in imported  # the check sees the module's imports
