"""The estimation-accuracy job end to end on a short rendered sequence (slow: renders ~40 stereo pairs)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from experiments.cli import main
from experiments.estimation_accuracy import EstimationAccuracyConfig, estimation_config, run_scenario, true_rig
from experiments.render_sequences import Scenario
from sim_bridge.config import load_sim_config
from sim_bridge.world import SimWorld

pytestmark = pytest.mark.slow


def test_the_harness_scores_the_real_pipeline_and_catches_a_wrong_rig() -> None:
    model = NeedleModel.from_yaml()
    tail, tip = model.points_at(np.array(model.end_angles))
    sim_cfg = load_sim_config("sim_gap.yaml")
    est = estimation_config(EstimationAccuracyConfig(job="estimation_accuracy"))
    rig = true_rig(sim_cfg)
    # The same rig with both focal lengths 5 % too long: every depth comes out 5 % too far (Z = f b / d)
    # while the needle keeps its shape (X = x Z / f), so the estimator tracks it, 6 mm too deep at 125 mm.
    K = np.array(rig.left.K)
    K[0, 0] *= 1.05
    K[1, 1] *= 1.05
    wrong = dataclasses.replace(rig, left=dataclasses.replace(rig.left, K=K), right=dataclasses.replace(rig.right, K=K))
    sc = Scenario(name="s", depth_m=0.125, tilt_deg=30.0, duration_s=0.8)
    with SimWorld(sim_cfg) as world:
        good, rows = run_scenario(world, NeedlePipeline(rig, model, est), sc, 1, tip - tail, 0.4)
        bad, _ = run_scenario(world, NeedlePipeline(wrong, model, est), sc, 1, tip - tail, 0.4)
    w = good["settled"]
    assert len(rows) == good["all"]["frames"] >= 15
    assert w["frames_with_pose"] == w["frames"] > 5
    assert all(math.isfinite(r["normal_deg"]) for r in rows if "normal_deg" in r)
    assert w["centre_mm"]["mean"] < 3.0  # the estimator's own 1-2 mm, with margin
    assert w["normal_deg"]["p99"] < 10.0  # 30 deg from face-on: the markers set the plane well
    assert w["flip_rate"] == 0.0
    assert w["fraction_measured"] > 0.8
    assert w["nees_centre"]["frames"] == w["frames_with_pose"]
    # ... and the harness shows it, on z.
    b = bad["settled"]
    assert b["fraction_measured"] > 0.8
    assert b["centre_z_mm"]["bias"] == pytest.approx(0.05 * 125.0 + w["centre_z_mm"]["bias"], abs=1.5)
    assert b["centre_z_mm"]["mean"] > 5 * max(b["centre_x_mm"]["mean"], b["centre_y_mm"]["mean"])


def test_the_job_runs_from_the_command_line_and_writes_its_report(tmp_path: Path) -> None:
    config = tmp_path / "acc.yaml"
    config.write_text("job: estimation_accuracy\nrig: ground_truth\nsettled_after_s: 0.2\nmarker_visibility: true\n"
                      "scenarios:\n  - {name: face_on, depth_m: 0.12, tilt_deg: 0.0, duration_s: 0.5}\n")
    assert main(["run", str(config), "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    s = summary["scenarios"]["face_on"]
    assert s["all"]["frames"] >= 8
    assert s["tilt_deg"] == 0.0
    assert "| face_on |" in (tmp_path / "out" / "report.md").read_text()
    rows = [json.loads(line) for line in (tmp_path / "out" / "frames.jsonl").read_text().splitlines()]
    assert len(rows) == s["all"]["frames"]
    assert all(min(min(view) for view in r["marker_pixels"]) > 40 for r in rows)  # face-on: every band seen
