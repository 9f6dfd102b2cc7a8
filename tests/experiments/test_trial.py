"""The end-to-end pick-up trial (experiments/trial/): pure helpers quickly, the whole job through the CLI (slow).

The quick suite's closed-loop trial is tests/experiments/test_main_job.py."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from estimation.needle import NeedleModel
from experiments.calibration import reorder_board_corners
from experiments.cli import JOBS, main
from experiments.config import apply_overrides, build, read_yaml
from experiments.stats import printable
from experiments.trial import (
    TrialConfig,
    sim_config_for,
    sim_marker_fractions,
    state_durations,
    summarise,
    task_time,
)
from planner.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
TRIAL = REPO / "configs" / "default.yaml"

TRANSITIONS = [(0.0, "home", "follow", "started"), (3.0, "follow", "plan", "still"),
               (3.1, "plan", "follow", "unreachable"), (4.0, "follow", "plan", "still"),
               (4.0, "plan", "pregrasp", "planned"), (5.0, "pregrasp", "grasp", ""), (5.5, "grasp", "close", ""),
               (6.5, "close", "verify", ""), (8.0, "verify", "return", "verified"), (9.0, "return", "done", "")]


def test_trial_config_is_registered_and_valid() -> None:
    assert JOBS["pickup_trial"][0] is TrialConfig
    cfg = build(TrialConfig, read_yaml(TRIAL))
    assert cfg.servo.control_rate_hz == 500.0
    assert cfg.calibration.registration == "touch"


def test_trial_config_errors_name_the_key() -> None:
    doc = apply_overrides(read_yaml(TRIAL), ["calibration.registration=guess"])
    with pytest.raises(ConfigError, match=r"calibration\.registration"):
        build(TrialConfig, doc)


def test_needle_features_are_markers_and_wire_by_default_and_checked() -> None:
    assert build(TrialConfig, read_yaml(TRIAL)).needle_features == "markers+wire"
    assert build(TrialConfig, {**read_yaml(TRIAL), "needle_features": "markers"}).needle_features == "markers"
    with pytest.raises(ConfigError, match="needle_features"):
        build(TrialConfig, {**read_yaml(TRIAL), "needle_features": "wire+magic"})


def test_the_markerless_mode_paints_no_bands() -> None:
    from experiments.trial.sim import painted_for, prepare_sim

    cfg = build(TrialConfig, {**read_yaml(TRIAL), "needle_features": "wire"})
    assert prepare_sim(cfg).needle.markers.painted is False
    sim = prepare_sim(build(TrialConfig, read_yaml(TRIAL)))
    assert sim.needle.markers.painted is True
    assert painted_for(sim, "markers+wire") is sim  # unchanged: the same object


def test_a_servo_rate_other_than_the_sims_is_refused(tmp_path: Path) -> None:
    assert main(["run", str(TRIAL), "--set", "servo.control_rate_hz=1000", "--out", str(tmp_path)]) == 2


def test_sim_markers_paint_the_estimators_needle() -> None:
    model = NeedleModel.from_yaml()
    f = sim_marker_fractions(model)
    assert list(f) == sorted(f)
    # Band centres from the tail end [rad] back from fractions from the tip.
    assert sorted((1.0 - x) * model.arc_span for x in f) == pytest.approx(list(model.marker_arc))


def test_a_sim_needle_unlike_the_estimators_is_refused(tmp_path: Path) -> None:
    """The shipped sim configs paint configs/needle.yaml's bands; another layout or thickness is a named error."""
    model = NeedleModel.from_yaml()
    for name in ("sim_default.yaml", "sim_gap.yaml"):
        sim_config_for(model, name)  # agrees: no error
    text = (REPO / "configs" / "sim_default.yaml").read_text()
    bad = tmp_path / "sim_bad.yaml"
    bad.write_text(re.sub(r"arc_fractions_from_tip: \[[^]]*\]", "arc_fractions_from_tip: [0.15, 0.5, 0.85]", text))
    with pytest.raises(ConfigError) as info:
        sim_config_for(model, str(bad))
    assert info.value.key_path == "sim_config.needle.markers.arc_fractions_from_tip"
    thick = tmp_path / "sim_thick.yaml"  # 1.4 mm sleeves: blobs ~1.8x the painted bands the tracker expects
    thick.write_text(re.sub(r"\n    diameter: 0.0010", "\n    diameter: 0.0014", text))
    with pytest.raises(ConfigError) as info:
        sim_config_for(model, str(thick))
    assert info.value.key_path == "sim_config.needle.markers.diameter"


@pytest.mark.parametrize("flip", ["none", "rows", "cols", "both"])
def test_board_corners_are_put_back_in_the_labelled_order(flip: str) -> None:
    cols, rows = 4, 3
    truth = np.array([[10.0 * i + 1.0, 7.0 * j] for j in range(rows) for i in range(cols)])
    g = truth.reshape(rows, cols, 2)
    g = {"none": g, "rows": g[::-1], "cols": g[:, ::-1], "both": g[::-1, ::-1]}[flip]
    out = reorder_board_corners(g.reshape(-1, 2), cols, rows, truth[0] + 0.3, truth[1] - 0.2)
    np.testing.assert_array_equal(out, truth)


def test_task_time_runs_from_the_last_follow_to_the_verified_grasp() -> None:
    assert task_time(TRANSITIONS) == pytest.approx(4.0)
    assert task_time(TRANSITIONS[:8]) is None


def test_state_durations_add_up_to_the_trial() -> None:
    d = state_durations(TRANSITIONS, 9.5)
    assert d["follow"] == pytest.approx(3.0 + 0.9)
    assert d["done"] == pytest.approx(0.5)
    assert sum(d.values()) == pytest.approx(9.5)


def test_summary_counts_classes_and_prints_flat() -> None:
    cfg = build(TrialConfig, read_yaml(TRIAL))
    recs = [{"trial": 0, "controller": "mpc", "outcome": "success", "task_completed": True,
             "tip_error_ws_mm": [1.0, -2.0, 2.0], "tip_error_mm": 3.0, "task_time_s": 4.0,
             "calibration": {"stereo_rms_px": 0.1}},
            {"trial": 1, "controller": "mpc", "outcome": "miss", "task_completed": False, "tip_error_ws_mm": None,
             "tip_error_mm": None, "task_time_s": None, "calibration": {}}]
    s = summarise(recs, cfg)
    assert (s["n_trials"], s["n_success"], s["n_miss"], s["n_fail"]) == (2, 1, 1, 0)
    assert s["success_rate"] == 0.5
    assert s["tip_error_mm"]["per_axis"]["y"] == {"mean": 2.0, "max": 2.0}
    assert s["task_time_s"] == {"mean": 4.0, "max": 4.0}
    flat = printable(s)
    for key, value in flat.items():
        if isinstance(value, dict):
            assert all(isinstance(v, int | float) for v in value.values()), key
    json.dumps(s, allow_nan=False)


def test_ablation_summary_has_one_block_per_controller_on_the_same_trials() -> None:
    cfg = dataclasses.replace(build(TrialConfig, read_yaml(TRIAL)), controller="both")
    servo = {"tracking_rms_mm": 1.0, "settle_time_s": 0.5, "limit_violations": 0, "clamps": 3, "fallbacks": 1,
             "solve_time_ms": {"median": 0.4, "p99": 1.5}}
    recs = [{"trial": i, "controller": c, "outcome": "success" if c == "mpc" or i == 0 else "fail",
             "task_completed": True, "tip_error_ws_mm": None, "tip_error_mm": None, "task_time_s": 4.0 + i,
             "servo": {**servo, "tracking_rms_mm": 1.0 + i}, "calibration": {}}
            for i in range(3) for c in ("dls", "mpc")]
    s = summarise(recs, cfg)
    assert set(s["controllers"]) == {"mpc", "dls"}
    mpc, dls = s["controllers"]["mpc"], s["controllers"]["dls"]
    assert (mpc["n_trials"], mpc["n_success"], dls["n_success"], dls["n_fail"]) == (3, 3, 1, 2)
    assert mpc["servo"]["tracking_rms_mm"] == {"mean": 2.0, "median": 2.0, "min": 1.0, "max": 3.0}
    assert mpc["servo"]["clamps"] == 9
    assert mpc["servo"]["solve_time_ms"] == {"median": 0.4, "p99": 1.5}
    assert s["n_trials"] == 6
    json.dumps(s, allow_nan=False)


@pytest.mark.slow
def test_one_trial_end_to_end(tmp_path: Path) -> None:
    """The whole job through the CLI on the ideal bench, at full render quality: the needle is picked up at the
    desired place and held by friction through the lift, the task verifies it, and the files are written."""
    # 4 touched corners instead of 10 (the registration is exact on the ideal bench either way); the 12
    # stereo views stay: 6 gave a 1.5 mm T_ws_ee error.
    args = ["run", str(TRIAL), "--out", str(tmp_path), "--set", "calibration.touch_points=4"]
    assert main(args) == 0
    rec = json.loads((tmp_path / "trials.jsonl").read_text().splitlines()[0])
    assert rec["error"] is None, rec["error"]
    assert rec["outcome"] == "success", (rec["outcome"], rec["end_reason"])
    assert rec["task_completed"], rec["end_reason"]
    assert rec["final_state"] == "done"
    # Held by friction: the assistant let go as VERIFY began, both blades touch the wire, and the needle
    # rose with the 10 mm lift.
    assert rec["held"]
    assert rec["hold"]["held"]
    assert rec["assistant_released_at_s"] is not None
    assert min(rec["hold"]["contacts_a"], rec["hold"]["contacts_b"]) > 0
    assert rec["true_needle_rise_ws_mm"][2] == pytest.approx(10.0, abs=1.0)
    assert rec["tip_error_mm"] < 4.0  # inside the paper's 4 mm miss radius
    assert rec["sim_time_s"] < 40.0
    assert rec["calibration"]["T_ws_ee_position_error_mm"] < 1.0
    assert rec["calibration"]["T_rc_ws_position_error_mm"] < 1.0
    assert rec["estimation_error_tracking"]["frames_with_pose"] > 0
    assert not math.isnan(rec["estimation_error_tracking"]["position_mm"]["median"])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (summary["n_trials"], summary["n_success"]) == (1, 1)
    assert summary["controller"] == "mpc"
    assert (tmp_path / "trial_000.png").stat().st_size > 10_000


# Record fields that are wall-clock measurements, not results: they differ between identical runs.
WALL_CLOCK = {"wall_time_s"}


def _results_only(record: dict) -> dict:
    out = {k: v for k, v in record.items() if k not in WALL_CLOCK}
    out["plan"] = {k: v for k, v in (record.get("plan") or {}).items() if k != "solve_time_s"}
    out["servo"] = {k: v for k, v in (record.get("servo") or {}).items() if k != "solve_time_ms"}
    return out


@pytest.mark.slow
def test_parallel_run_is_reproducible_and_resumes(tmp_path: Path) -> None:
    """Two trials of the reality-gap config in one process (trial 1 runs after trial 0 in the same world),
    then trial 1 again (its line removed, --resume) first in a fresh worker of a 2-process pool: the same
    results field for field (no dependence on history or on the worker), and the summary has every field
    the issue asks for."""
    config = REPO / "configs" / "approach_grasp_40.yaml"
    base = ["run", str(config), "--out", str(tmp_path), "--set", "trials=2", "--set", "video_trials=1",
            "--set", "calibration.touch_points=4"]
    assert main(base) == 0
    first = {r["trial"]: r for r in map(json.loads, (tmp_path / "trials.jsonl").read_text().splitlines())}
    assert sorted(first) == [0, 1]
    assert all(r["error"] is None for r in first.values()), [r["error"] for r in first.values()]
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("n_trials", "n_success", "n_miss", "n_fail", "success_rate", "tip_error_mm", "task_time_s",
                "controller"):
        assert key in summary, key
    assert {"mean", "median", "max", "per_axis"} <= set(summary["tip_error_mm"])
    assert set(summary["tip_error_mm"]["per_axis"]) == {"x", "y", "z"}
    assert (tmp_path / "trial_000.gif").stat().st_size > 10_000
    assert (tmp_path / "fig_tip_error_per_axis.png").stat().st_size > 1_000
    assert "| success / trials | 32 / 40" in (tmp_path / "report.md").read_text()

    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    (tmp_path / "trials.jsonl").write_text(next(x for x in lines if json.loads(x)["trial"] == 0) + "\n")
    assert main([*base, "--resume", "--workers", "2"]) == 0
    again = {r["trial"]: r for r in map(json.loads, (tmp_path / "trials.jsonl").read_text().splitlines())}
    assert sorted(again) == [0, 1]
    assert _results_only(again[1]) == _results_only(first[1])
    assert again[0] == first[0]  # a kept trial is not rewritten
    assert main(["report", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "summary.json").read_text())["n_trials"] == 2


def test_a_per_episode_registration_only_where_the_gap_draws_per_episode() -> None:
    """The run's one touch registration holds unless the gap draws hidden offsets per episode (SRC)."""
    from types import SimpleNamespace

    from experiments.trial.pickup import _register_episode

    cal = SimpleNamespace(T_rc_ws=np.eye(4))
    fixed_gap = SimpleNamespace(cfg=SimpleNamespace(reality_gap=SimpleNamespace(random_offsets=(0.0, 0.0, 0.0))))
    cfg = build(TrialConfig, read_yaml(TRIAL))
    assert _register_episode(fixed_gap, cal, cfg, 7) is cal  # type: ignore[arg-type]
    src_gap = SimpleNamespace(cfg=SimpleNamespace(reality_gap=SimpleNamespace(random_offsets=(0.08, 0.08, 0.005))))
    shortcut = dataclasses.replace(cfg, calibration=dataclasses.replace(cfg.calibration, registration="ground_truth"))
    assert _register_episode(src_gap, cal, shortcut, 7) is cal  # type: ignore[arg-type]
