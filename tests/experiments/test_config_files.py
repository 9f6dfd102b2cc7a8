"""Every shipped config in configs/ loads through the one schema library, and `--set` and `base:` work."""

from __future__ import annotations

from pathlib import Path

import pytest

from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from experiments import bench
from experiments.cli import JOBS, main
from experiments.config import apply_overrides, as_dict, build, read_yaml
from planner.errors import ConfigError
from planner.grasp.config import load_grasp_config
from planner.psm_params import load_psm_params
from sim_bridge.config import load_sim_config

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
