"""Every shipped config in configs/ loads through the one schema library, and `--set` and `base:` work."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from experiments import bench
from experiments.assistant import AssistantConfig, start_pose
from experiments.cli import JOBS, main
from experiments.config import apply_overrides, as_dict, build, read_yaml
from planner.errors import ConfigError
from planner.frames import so3_exp
from planner.grasp.config import load_grasp_config
from planner.psm_params import load_psm_params
from sim_bridge.config import load_sim_config
from sim_bridge.grasper import RandomWander

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
# Files in configs/ that are data, not configs: OpenCV camera calibration, the paper's numbers, demos.
NOT_CONFIGS = {"camera_stereo_nominal.yaml", "paper_reference.yaml"}
LOADERS = {"estimation.yaml": EstimationConfig.from_yaml, "needle.yaml": NeedleModel.from_yaml,
           "grasp.yaml": load_grasp_config, "psm_lnd400006.yaml": load_psm_params}


def _job_files() -> list[Path]:
    return [p for p in sorted(CONFIGS.glob("*.yaml")) if p.name not in NOT_CONFIGS and "job" in read_yaml(p)]


def test_every_yaml_in_configs_is_covered() -> None:
    covered = {p.name for p in CONFIGS.glob("sim_*.yaml")} | set(LOADERS) | {p.name for p in _job_files()}
    assert {p.name for p in CONFIGS.glob("*.yaml")} - NOT_CONFIGS == covered


@pytest.mark.parametrize("name", sorted(p.name for p in CONFIGS.glob("sim_*.yaml")))
def test_sim_configs_load(name: str) -> None:
    cfg = load_sim_config(name)
    assert cfg.source == str(CONFIGS / name)
    assert cfg.physics.substeps >= 1


@pytest.mark.parametrize("name", sorted(LOADERS))
def test_component_configs_load(name: str) -> None:
    LOADERS[name](CONFIGS / name)


@pytest.mark.parametrize("path", _job_files(), ids=lambda p: p.name)
def test_experiment_configs_load_and_round_trip(path: Path) -> None:
    doc = read_yaml(path)
    schema = bench.BenchConfig if doc["job"] == "bench" else JOBS[doc["job"]][0]
    cfg = build(schema, doc)
    if doc["job"] in JOBS:  # the resolved config a run saves (config.yaml) builds the same object again
        assert build(schema, as_dict(cfg)) == cfg
    if getattr(cfg, "sim_config", None) is not None:  # robustness: None keeps the base's preset
        load_sim_config(cfg.sim_config)


def test_set_overrides_a_nested_key_and_is_validated() -> None:
    doc = read_yaml(CONFIGS / "approach_grasp_40.yaml")
    cfg = build(JOBS["pickup_trial"][0], apply_overrides(doc, ["task.still_hold_s=0.7", "trials=3"]))
    assert (cfg.task.still_hold_s, cfg.trials) == (0.7, 3)
    with pytest.raises(ConfigError) as info:
        build(JOBS["pickup_trial"][0], apply_overrides(doc, ["task.still_hold_s=100"]))
    assert (info.value.key_path, info.value.value, info.value.allowed) == ("task.still_hold_s", 100,
                                                                         "a number in [0, 60]")
    with pytest.raises(ConfigError) as info:
        apply_overrides(doc, ["task.still_hold=0.7"])  # --set changes keys the file has, never adds one
    assert info.value.key_path == "task.still_hold"


def test_cli_error_names_a_nested_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(CONFIGS / "default.yaml"), "--set", "assistant.wander_s=-1", "--out", str(tmp_path)]) == 2
    assert "'assistant.wander_s' = -1: expected a number in [0, 60]" in capsys.readouterr().err


def test_base_inheritance_of_the_shipped_sim_configs() -> None:
    base, gap, fast = (load_sim_config(n) for n in ("sim_default.yaml", "sim_gap.yaml", "sim_gap_fast.yaml"))
    assert base.reality_gap.is_zero
    assert fast.reality_gap == gap.reality_gap != base.reality_gap  # sim_gap_fast.yaml -> sim_gap.yaml -> default
    assert (fast.camera.msaa_samples, gap.camera.msaa_samples) == (0, base.camera.msaa_samples)
    assert gap.needle.radius == base.needle.radius


def test_start_offsets_move_trial_k_by_offset_k_mod_n_and_change_nothing_else() -> None:
    """`assistant.start_offsets_ws_m` (configs/limits_edge.yaml): trial k's start pose is the same random draw
    plus offsets[k % n] along ws axes; without offsets the pose is bit-identical to the random spread alone."""
    T0 = np.eye(4)
    T0[:3, 3] = (0.01, -0.02, 0.03)
    R_world_ws = so3_exp(np.array([0.1, -0.4, 0.7]))
    offsets = [(-0.02, 0.0, 0.0), (0.0, -0.02, 0.005)]
    plain = AssistantConfig(present_s=1.0, start_position_spread_m=0.008, start_angle_spread_rad=0.25)
    chosen = AssistantConfig(present_s=1.0, start_position_spread_m=0.008, start_angle_spread_rad=0.25,
                             start_offsets_ws_m=offsets)
    for k in range(4):
        a = start_pose(T0, R_world_ws, plain, np.random.default_rng([0, k]), k)
        b = start_pose(T0, R_world_ws, chosen, np.random.default_rng([0, k]), k)
        np.testing.assert_array_equal(a[:3, :3], b[:3, :3])  # the same rotation draw
        np.testing.assert_allclose(R_world_ws.T @ (b[:3, 3] - a[:3, 3]), offsets[k % 2], atol=1e-15)
    # The default draws as before the option existed (the trial index does not enter the draw).
    np.testing.assert_array_equal(start_pose(T0, R_world_ws, plain, np.random.default_rng([0, 3]), 3),
                                  start_pose(T0, R_world_ws, plain, np.random.default_rng([0, 3])))
    with pytest.raises(ConfigError) as info:
        AssistantConfig(present_s=0.0, start_offsets_ws_m=offsets)  # never carried there
    assert info.value.key_path == "start_offsets_ws_m"  # relative to the object, as every config's own check
    with pytest.raises(ConfigError) as info:
        build(JOBS["pickup_trial"][0], {"job": "pickup_trial", "assistant": {
            "present_s": 0.0, "start_offsets_ws_m": offsets}})
    assert info.value.key_path == "assistant.start_offsets_ws_m"
    with pytest.raises(ConfigError):
        build(JOBS["pickup_trial"][0], {"job": "pickup_trial", "assistant": {
            "present_s": 1.0, "start_offsets_ws_m": [[0.08, 0.0, 0.0]]}})  # beyond the endoscope's view


def _wander_speeds(name: str, seeds: int = 20) -> tuple[float, float]:
    """Median over wander seeds of the peak and of the mean speed [m/s] of the needle's translation under
    the config's RandomWander (the rotation's 12 mm lever adds < 1 mm/s at 0.05 rad), after the 0.5 s ramp."""
    a = build(JOBS["pickup_trial"][0], read_yaml(CONFIGS / name)).assistant
    dt = 0.005  # [s] 200 samples a second: a 1 Hz sinusoid's peak within 0.05 %
    t = np.arange(0.5, min(a.wander_s, 20.0), dt)
    peaks, means = [], []
    for seed in range(seeds):
        w = RandomWander(np.eye(4), a.wander_amplitude_m, 0.0, a.wander_max_frequency_hz, seed, 0.0)
        p = np.array([w.T_world_grasper(x)[:3, 3] for x in t])
        v = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
        peaks.append(v.max())
        means.append(v.mean())
    return float(np.median(peaks)), float(np.median(means))


def test_the_moving_needle_configs_move_it_as_their_comments_say() -> None:
    """fast_follow.yaml: peak speed ~30 mm/s; dynamic_grasp.yaml: a typical speed within 5-15 mm/s (issue 16)."""
    peak, _ = _wander_speeds("fast_follow.yaml")
    assert 0.024 < peak < 0.036
    _, mean = _wander_speeds("dynamic_grasp.yaml")
    assert 0.005 < mean < 0.015
    cfg = build(JOBS["pickup_trial"][0], read_yaml(CONFIGS / "dynamic_grasp.yaml"))
    assert cfg.assistant.wander_s > cfg.time_budget_s  # never still before VERIFY releases it
    assert cfg.task.grasp_moving
    # The hand-off: the arm brakes after the grip, and only a hand's compliance goes with it (MuJoCo's weld
    # squeezed the wire out: tests/sim_bridge/test_compliant_assistant.py).
    assert load_sim_config(cfg.sim_config).grasper.hold == "compliant"
    for name in ("limits_edge.yaml", "fast_follow.yaml", "dynamic_grasp.yaml", "ablation_dls_vs_mpc.yaml"):
        c = build(JOBS["pickup_trial"][0], read_yaml(CONFIGS / name))
        assert (c.controller, c.seed) == ("both", 0), name
        # The bound on the MPC's stream is 2x the PSM's max_jerk; the limiter keeps it exactly.
        assert c.servo.mpc.jerk_limit_scale is not None, name
        assert c.servo.mpc.jerk_limit_scale < 2.0, name
