"""The paper's §IV-B calibration job (experiments/calibration_experiment.py): config errors, the metrics on
known geometry, and one small run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from experiments.calibration_experiment import CalibrationExperimentConfig
from experiments.calibration_geometry import (
    backproject_to_plane,
    homography_inliers,
    point_errors,
    polyline_at,
    raster_ws,
    subsample,
)
from experiments.cli import JOBS, main
from experiments.config import apply_overrides, build, read_yaml
from planner.errors import ConfigError
from planner.frames import rot_x, rot_z, transform

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "calibration.yaml"


def test_config_is_registered_and_valid() -> None:
    assert JOBS["calibration"][0] is CalibrationExperimentConfig
    cfg = build(CalibrationExperimentConfig, read_yaml(CONFIG))
    assert (cfg.sim_config, cfg.touch_points, cfg.ws_ee_points, cfg.scan.points) == ("sim_gap.yaml", 10, 20, 500)


@pytest.mark.parametrize(("override", "key_path"),
                         [("scan.points=2", "scan.points"), ("ws_ee_method=guess", "ws_ee_method"),
                          ("touch_points=2", "touch_points"), ("scan.speed_m_s=0", "scan.speed_m_s"),
                          ("ws_ee_points=36", "ws_ee_points"),
                          ("ws_ee_board_position_m=[a]", "ws_ee_board_position_m[0]")])
def test_bad_values_name_the_key(override: str, key_path: str) -> None:
    with pytest.raises(ConfigError) as info:
        build(CalibrationExperimentConfig, apply_overrides(read_yaml(CONFIG), [override]))
    assert info.value.key_path == key_path


def test_unknown_keys_are_refused() -> None:
    with pytest.raises(ConfigError) as info:
        build(CalibrationExperimentConfig, {**read_yaml(CONFIG), "scan": {"patch": 0.1}})
    assert info.value.key_path == "scan.patch"


def test_point_errors_on_a_known_transform() -> None:
    rng = np.random.default_rng(3)
    T_rc_ws = transform(rot_z(0.7) @ rot_x(-0.4), np.array([0.05, -0.02, -0.12]))
    p_ws = rng.uniform(-0.02, 0.02, (6, 3))
    p_rc = (T_rc_ws[:3, :3] @ p_ws.T).T + T_rc_ws[:3, 3]
    np.testing.assert_allclose(point_errors(T_rc_ws, p_ws, p_rc), 0.0, atol=1e-15)
    # A point acquired 1 mm off along rc x maps back 1 mm off in ws.
    p_rc[2] += [0.001, 0.0, 0.0]
    e = point_errors(T_rc_ws, p_ws, p_rc)
    assert e[2] == pytest.approx(0.001, abs=1e-12)
    assert np.delete(e, 2).max() < 1e-15


def test_backprojection_recovers_points_on_the_plane() -> None:
    K = np.array([[580.0, 0.0, 319.5], [0.0, 580.0, 239.5], [0.0, 0.0, 1.0]])
    # A camera 120 mm up looking down at 45 deg, as the endoscope looks at the floor.
    T_ws_ee = transform(rot_z(0.3) @ rot_x(math.pi - math.pi / 4), np.array([0.1, 0.1, 0.12]))
    z0 = 0.002
    pts = np.c_[np.random.default_rng(1).uniform(0.0, 0.08, (10, 2)), np.full(10, z0)]
    T_ee_ws = np.linalg.inv(T_ws_ee)
    p_ee = (T_ee_ws[:3, :3] @ pts.T).T + T_ee_ws[:3, 3]
    assert (p_ee[:, 2] > 0).all()
    uv = (K @ p_ee.T).T
    uv = uv[:, :2] / uv[:, 2:]
    np.testing.assert_allclose(backproject_to_plane(uv, K, T_ws_ee, z0), pts, atol=1e-12)
    # The wrong plane height moves every point off its true place.
    assert np.linalg.norm(backproject_to_plane(uv, K, T_ws_ee, z0 + 0.001) - pts, axis=1).min() > 1e-4


def test_homography_inliers_reject_only_the_misplaced_corner() -> None:
    j, i = np.mgrid[0:5, 0:7]
    xy = np.c_[i.ravel(), j.ravel()] * 0.01
    H = np.array([[3000.0, 400.0, 200.0], [-300.0, 2500.0, 150.0], [0.5, 1.5, 1.0]])
    p = (H @ np.c_[xy, np.ones(len(xy))].T).T
    uv = p[:, :2] / p[:, 2:] + np.random.default_rng(0).normal(0.0, 0.05, (len(xy), 2))
    assert homography_inliers(xy, uv, 1.0).all()
    uv[34] += [0.7, -7.5]  # a corner refined onto a square's edge
    keep = homography_inliers(xy, uv, 1.0)
    assert np.flatnonzero(~keep).tolist() == [34]


def test_raster_and_polyline() -> None:
    path = raster_ws(np.array([0.06, 0.06]), 0.04, 0.01)
    assert path.shape == (10, 2)
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    assert length == pytest.approx(5 * 0.04 + 4 * 0.01)
    np.testing.assert_allclose(path[0], [0.04, 0.04])
    np.testing.assert_allclose(polyline_at(path, 0.045), [0.08, 0.045])  # 40 mm along, 5 mm up the turn
    np.testing.assert_allclose(polyline_at(path, 10.0), path[-1])
    assert subsample(np.arange(12000.0)[:, None], 500).shape == (500, 1)
    assert subsample(np.arange(3.0)[:, None], 500).shape == (3, 1)


def test_small_run_on_the_ideal_bench(tmp_path: Path) -> None:
    """No reality gap: the touched registration and the scan are exact to the operator's placement."""
    args = ["run", str(CONFIG), "--out", str(tmp_path), "--set", "sim_config=sim_default.yaml",
            "--set", "stereo_views=4", "--set", "ws_ee_points=5", "--set", "touch_points=3",
            "--set", "heldout_points=2", "--set", "touch_settle_s=0.1", "--set", "scan.patch_m=0.01",
            "--set", "scan.speed_m_s=0.02", "--set", "scan.points=50"]
    assert main(args) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["T_rc_ws_error_mm"]["n_fit"] == 3
    assert s["T_rc_ws_error_mm"]["n_heldout"] == 2
    assert s["T_rc_ws_error_mm"]["max"] < 1e-3
    assert s["T_rc_ws_error_mm"]["fit_max"] < 1e-3
    assert s["plane_scan_mean_mm"]["m"] == 50
    assert s["plane_scan_mean_mm"]["ours"] < 0.01
    assert s["plane_scan_mean_mm"]["paper"] == 0.94
    assert s["T_ws_ee_error_mm"]["n_points"] == 5
    assert s["T_ws_ee_error_mm"]["paper"] == 0.88
    assert 0.0 < s["T_ws_ee_error_mm"]["mean"] < 0.5  # a sub-pixel corner at ~150 mm is ~0.1 mm
    assert s["stereo_rms_px"]["ours"] < 0.5
    assert abs(s["details"]["stereo"]["baseline_error_mm"]) < 0.1
    assert "environment" in s
    assert s["config"]["stereo_views"] == 4
