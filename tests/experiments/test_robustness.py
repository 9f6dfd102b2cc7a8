"""The robustness job: its schema, each factor's change, and the sweep's bookkeeping (trials faked)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from experiments import robustness
from experiments.calibration import Calibration
from experiments.config import build, read_yaml
from experiments.results import TRIALS_FILE
from experiments.robustness import FACTORS, RobustnessConfig, displace_T_rc_ws, point_dir
from experiments.runner import RunOptions
from planner.errors import ConfigError
from sim_bridge.config import load_sim_config

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "robustness.yaml"


def test_the_shipped_config_is_valid() -> None:
    cfg = build(RobustnessConfig, read_yaml(CONFIG))
    # Every factor but the tool bands' occlusion, which needs painted bands (robustness_tool_feedback.yaml).
    assert set(cfg.sweeps) == set(FACTORS) - {"tool_occlusion_probability"}


@pytest.mark.parametrize("name", ["robustness_tool_feedback.yaml", "tool_feedback_stress_40.yaml"])
def test_the_tool_feedback_sweeps_are_valid_and_their_arms_apply(name: str) -> None:
    cfg = build(RobustnessConfig, read_yaml(REPO / "configs" / name))
    variants = robustness._variants(cfg)
    assert {arm for _, arm, _ in variants} == {"on", "off"}
    for _, arm, base in variants:
        assert base.servo.tool_feedback is (arm == "on")
        assert base.task.correct_at_grasp is (arm == "on")
        assert base.task.replan_at_pregrasp is (arm == "on")
        assert base.seed == cfg.seed


@pytest.mark.parametrize(("sweeps", "key"), [
    ({"warp_factor": [1.0]}, "sweeps.warp_factor"),
    ({"latency_s": [0.0, 5.0]}, "sweeps.latency_s[1]"),
    ({"drop_probability": ["a lot"]}, "sweeps.drop_probability[0]"),
    ({"drop_probability": [0.95]}, "sweeps.drop_probability[0]"),  # beyond the sim's camera.faults range
])
def test_bad_sweeps_name_the_key(sweeps: dict[str, Any], key: str) -> None:
    doc = {"job": "robustness", "sweeps": sweeps}
    with pytest.raises(ConfigError) as info:
        build(RobustnessConfig, doc)
    assert info.value.key_path == key


def test_factors_change_only_what_they_name() -> None:
    base = load_sim_config("sim_gap.yaml")
    s = FACTORS["pixel_noise_sigma"].sim(base, 7.0)  # type: ignore[misc]
    assert s.camera.faults.pixel_noise_sigma == 7.0
    assert s.camera.faults.latency == base.camera.faults.latency
    assert s.reality_gap == base.reality_gap
    assert FACTORS["latency_s"].sim(base, 0.2).camera.faults.latency == 0.2  # type: ignore[misc]
    assert FACTORS["drop_probability"].sim(base, 0.3).camera.faults.drop_probability == 0.3  # type: ignore[misc]
    k0 = FACTORS["kinematic_error_scale"].sim(base, 0.0)  # type: ignore[misc]
    assert k0.reality_gap.is_zero
    k3 = FACTORS["kinematic_error_scale"].sim(base, 3.0)  # type: ignore[misc]
    np.testing.assert_allclose(k3.reality_gap.joint_offsets, 3.0 * np.array(base.reality_gap.joint_offsets))
    assert k3.reality_gap.insertion_scale - 1.0 == pytest.approx(3.0 * (base.reality_gap.insertion_scale - 1.0))


def test_calibration_error_moves_T_rc_ws_by_exactly_that_much() -> None:
    T = np.eye(4)
    T[:3, 3] = [0.01, -0.02, 0.1]
    cal = Calibration(rig=None, T_ws_ee=np.eye(4), T_rc_ws=T, report={})  # type: ignore[arg-type]
    moved = displace_T_rc_ws(cal, 3.0, seed=5)
    assert np.linalg.norm(moved.T_rc_ws[:3, 3] - T[:3, 3]) == pytest.approx(0.003, rel=1e-12)
    np.testing.assert_array_equal(moved.T_rc_ws[:3, :3], T[:3, :3])
    np.testing.assert_array_equal(displace_T_rc_ws(cal, 3.0, seed=5).T_rc_ws, moved.T_rc_ws)  # seeded
    assert not np.array_equal(displace_T_rc_ws(cal, 3.0, seed=6).T_rc_ws, moved.T_rc_ws)
    np.testing.assert_array_equal(cal.T_rc_ws, T)  # the original is untouched


def test_sweep_runs_every_point_in_its_own_folder_and_tabulates(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[float, float, bool]] = []

    def fake_run_on(cfg, sim_cfg, out, options, perturb=None):
        calls.append((sim_cfg.camera.faults.pixel_noise_sigma, sim_cfg.camera.faults.latency, perturb is not None))
        out.mkdir(parents=True, exist_ok=True)
        # Success falls with the noise: trial i succeeds iff i >= noise (a known answer for the table).
        with (out / TRIALS_FILE).open("w") as f:
            for i in range(cfg.trials):
                ok = i >= sim_cfg.camera.faults.pixel_noise_sigma
                f.write(json.dumps({"trial": i, "controller": cfg.controller, "outcome": "success" if ok else "fail",
                                    "task_completed": ok, "tip_error_mm": 1.0, "tip_error_ws_mm": [1.0, 0.0, 0.0],
                                    "task_time_s": 4.0}) + "\n")
        return {}

    monkeypatch.setattr(robustness, "run_on", fake_run_on)
    cfg = build(RobustnessConfig, {"job": "robustness", "trials": 4,
                                   "sweeps": {"pixel_noise_sigma": [0.0, 2.0], "calibration_error_mm": [1.0]}})
    robustness.run(cfg, tmp_path, RunOptions())
    summary = json.loads((tmp_path / "summary.json").read_text())
    rows = summary["sweeps"]["pixel_noise_sigma"]
    assert [(r["value"], r["n_success"], r["n_trials"]) for r in rows] == [(0.0, 4, 4), (2.0, 2, 4)]
    assert summary["sweeps"]["calibration_error_mm"][0]["n_success"] == 2  # the base noise (2) applies there
    assert calls == [(0.0, 0.04, False), (2.0, 0.04, False), (2.0, 0.04, True)]
    assert point_dir(tmp_path, "pixel_noise_sigma", 2.0).is_dir()
    assert (tmp_path / "fig_robustness.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| pixel_noise_sigma [intensity levels] | 2 | - | 2 / 4 |" in (tmp_path / "report.md").read_text()


def test_kinematic_scale_scales_every_part_of_a_preset() -> None:
    base = load_sim_config("sim_gap_src.yaml")
    gap = base.reality_gap
    assert not gap.is_rigid  # the preset has non-rigid parts, or this test proves nothing
    k2 = FACTORS["kinematic_error_scale"].sim(base, 2.0).reality_gap  # type: ignore[misc]
    for name in ("joint_offsets", "backlash", "servo_stop_short", "grip_deflection", "random_offsets"):
        np.testing.assert_allclose(getattr(k2, name), 2.0 * np.array(getattr(gap, name)), err_msg=name)
    assert k2.shaft_sag_m == pytest.approx(2.0 * gap.shaft_sag_m)
    assert FACTORS["kinematic_error_scale"].sim(base, 0.0).reality_gap.is_zero  # type: ignore[misc]


def test_sim_config_replaces_the_bases_preset() -> None:
    cfg = build(RobustnessConfig, read_yaml(REPO / "configs" / "robustness_bench.yaml"))
    assert robustness._base_trial_config(cfg).sim_config == "sim_bench_dvrk.yaml"  # the base's own
    moved = build(RobustnessConfig, {**read_yaml(REPO / "configs" / "robustness_bench.yaml"),
                                     "sim_config": "sim_bench_src.yaml"})
    base = robustness._base_trial_config(moved)
    assert base.sim_config == "sim_bench_src.yaml"
    assert base.trials == moved.trials
    assert base.calibration.operator == "human"


def test_a_point_whose_setup_raises_counts_its_trials_as_errors_and_the_sweep_goes_on(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def fake_run_on(cfg, sim_cfg, out, options, perturb=None):
        if sim_cfg.camera.faults.pixel_noise_sigma > 5.0:
            raise ConfigError("calibration.extrinsic_board", None, "a board the corner detector finds")
        out.mkdir(parents=True, exist_ok=True)
        with (out / TRIALS_FILE).open("w") as f:
            for i in range(cfg.trials):
                f.write(json.dumps({"trial": i, "controller": cfg.controller, "outcome": "success",
                                    "task_completed": True, "tip_error_mm": 1.0, "tip_error_ws_mm": [1.0, 0.0, 0.0],
                                    "task_time_s": 4.0}) + "\n")
        return {}

    monkeypatch.setattr(robustness, "run_on", fake_run_on)
    cfg = build(RobustnessConfig, {"job": "robustness", "trials": 3, "sweeps": {"pixel_noise_sigma": [0.0, 9.0, 2.0]}})
    robustness.run(cfg, tmp_path, RunOptions())
    rows = json.loads((tmp_path / "summary.json").read_text())["sweeps"]["pixel_noise_sigma"]
    assert [(r["value"], r["n_success"], r["n_error"]) for r in rows] == [(0.0, 3, 0), (9.0, 0, 3), (2.0, 3, 0)]
    assert "extrinsic_board" in rows[1]["setup_error"]
    assert "calibration.extrinsic_board" in (tmp_path / "report.md").read_text()


def test_an_interrupt_is_not_a_failed_point(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from experiments.errors import Interrupted

    def interrupted(*args, **kwargs):
        raise Interrupted("interrupted by the user (Ctrl-C); --resume continues")

    monkeypatch.setattr(robustness, "run_on", interrupted)
    cfg = build(RobustnessConfig, {"job": "robustness", "trials": 1, "sweeps": {"pixel_noise_sigma": [0.0]}})
    with pytest.raises(Interrupted):
        robustness.run(cfg, tmp_path, RunOptions())


def test_presets_and_arms_multiply_the_points_on_identical_seeds(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """`sim_configs` x `arms` (issue 15's tool-feedback sweep): every point once per preset and arm, in its own
    folder, the arm's overrides applied to the base and nothing else changed."""
    calls: list[tuple[str, bool, bool, float, int]] = []

    def fake_run_on(cfg, sim_cfg, out, options, perturb=None):
        calls.append((cfg.sim_config, cfg.servo.tool_feedback, cfg.task.correct_at_grasp,
                      sim_cfg.camera.faults.tool_occlusion_probability, cfg.seed))
        out.mkdir(parents=True, exist_ok=True)
        with (out / TRIALS_FILE).open("w") as f:
            for i in range(cfg.trials):  # feedback on succeeds everywhere, off on every other trial
                ok = cfg.servo.tool_feedback or i % 2 == 0
                f.write(json.dumps({"trial": i, "controller": cfg.controller, "outcome": "success" if ok else "fail",
                                    "task_completed": ok, "tip_error_mm": 1.0, "tip_error_ws_mm": [1.0, 0.0, 0.0],
                                    "task_time_s": 4.0}) + "\n")
        return {}

    monkeypatch.setattr(robustness, "run_on", fake_run_on)
    cfg = build(RobustnessConfig, read_yaml(REPO / "configs" / "robustness_tool_feedback.yaml"))
    cfg = dataclasses.replace(cfg, trials=2, sweeps={"tool_occlusion_probability": (0.0, 0.2)})
    robustness.run(cfg, tmp_path, RunOptions())
    presets = [Path(p).stem for p in cfg.sim_configs]
    assert len(presets) == 2
    assert len(calls) == 2 * len(cfg.arms) * 2
    assert {c[4] for c in calls} == {cfg.seed}
    for preset, sim in zip(presets, cfg.sim_configs, strict=True):
        for arm, on in (("on", True), ("off", False)):
            assert [c for c in calls if c[0] == sim and c[1] is on] == [(sim, on, on, 0.0, 0), (sim, on, on, 0.2, 0)]
            assert point_dir(tmp_path, "tool_occlusion_probability", 0.2, preset, arm).is_dir()
    rows = json.loads((tmp_path / "summary.json").read_text())["sweeps"]["tool_occlusion_probability"]
    assert {(r["preset"], r["arm"], r["value"]): r["n_success"] for r in rows} == {
        (p, a, v): (2 if a == "on" else 1) for p in presets for a in ("on", "off") for v in (0.0, 0.2)}
    report = (tmp_path / "report.md").read_text()
    assert f"| tool_occlusion_probability [-] | 0.2 | {presets[1]}/off | 1 / 2 |" in report


def test_an_arm_overriding_a_key_the_base_lacks_is_refused_before_any_trial(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(robustness, "run_on", lambda *a, **k: pytest.fail("ran a trial"))
    cfg = build(RobustnessConfig, {"job": "robustness", "trials": 1, "sweeps": {"latency_s": [0.0]},
                                   "arms": {"on": [], "off": ["servo.no_such_switch=false"]}})
    with pytest.raises(ConfigError) as info:
        robustness.run(cfg, tmp_path, RunOptions())
    assert info.value.key_path == "servo.no_such_switch"
