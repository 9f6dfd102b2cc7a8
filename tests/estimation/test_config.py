"""Configuration files load, and every bad value is refused with its key path, the value and what is allowed."""

from __future__ import annotations

import ast
import copy
import dataclasses
import re
from pathlib import Path

import pytest
import yaml

from estimation.config import CONFIG_DIR, DEFAULT_ESTIMATION_CONFIG, EstimationConfig, load_section
from estimation.needle import NeedleModel
from planner.errors import ConfigError

PACKAGE = Path(__file__).resolve().parents[2] / "estimation"


def _raw() -> dict:
    return yaml.safe_load(DEFAULT_ESTIMATION_CONFIG.read_text())["estimation"]


def test_shipped_configs_load() -> None:
    cfg = EstimationConfig.from_yaml()
    assert cfg.tracker.pixel_sigma == 0.3
    assert cfg.filter.lost_timeout == 0.5
    assert cfg.tool is not None
    assert cfg.tool.plausible_position_m == 0.015
    model = NeedleModel.from_yaml(CONFIG_DIR / "needle.yaml")
    assert model.radius == 0.012
    assert model.identity_margin > 2 * cfg.tracker.chord_tolerance


@pytest.mark.parametrize(
    ("path", "value", "allowed"),
    [
        (("filter", "lost_timeout"), -1.0, r"^a number in \(0, 60\] s$"),  # out of range, with the unit
        (("tracker", "pixel_sigma"), "0.3", r"^a number in \(0, 10\] px$"),  # a string is not a number
        (("tracker", "gate_sigma"), True, r"^a number in \[1, 100\]$"),  # nor is a bool
        (("tracker", "depth_max"), 1e9, r"^a number in \(0, 10\] m$"),
        (("detector", "hue_min"), 200, r"^an integer in \[0, 179\]$"),
        (("detector", "colour_order"), "bgra", r"^one of \['bgr', 'rgb'\]$"),
        (("detector", "hue_min"), 90, r"^<= hue_max = 85$"),  # a rule between two keys
        (("stillness", "speed_exit"), 0.0005, r"^>= speed_enter = 0.001$"),
        (("tracker", "max_iterations"), 2.5, r"^an integer in \[1, 100\]$"),
        (("tracker", "gate_sigmaa"), 4.0, r"^one of the known keys \['pixel_sigma', 'gate_sigma', .*\]$"),
        # The optional tool-feedback section (its ranges' text is pydantic's: planner.schema does not resolve
        # the metadata inside an optional section, as for `exposure`).
        (("tool", "max_step_m"), 0.0, r"greater than 0"),
        (("tool", "rotation_psd"), -1e-5, r"greater than 0"),
        (("tool", "gate_min_px"), 100.0, r"^<= gate_max_px = 80.0$"),
    ],
)
def test_bad_values_name_key_value_and_range(path: tuple[str, str], value: object, allowed: str) -> None:
    raw = copy.deepcopy(_raw())
    raw[path[0]][path[1]] = value
    with pytest.raises(ConfigError) as info:
        load_section(EstimationConfig, raw, "estimation")
    assert info.value.key_path == f"estimation.{path[0]}.{path[1]}"
    assert info.value.value == value
    assert re.search(allowed, info.value.allowed), info.value.allowed


def test_missing_key_and_a_section_that_is_not_a_mapping() -> None:
    raw = copy.deepcopy(_raw())
    del raw["filter"]["accel_psd"]
    with pytest.raises(ConfigError, match=r"'estimation\.filter\.accel_psd' = None: expected a value \(this key"):
        load_section(EstimationConfig, raw, "estimation")
    raw = copy.deepcopy(_raw())
    raw["stillness"] = [1, 2]
    with pytest.raises(ConfigError, match=r"'estimation\.stillness' = \[1, 2\]: expected a mapping"):
        load_section(EstimationConfig, raw, "estimation")


def test_file_errors_name_the_file(tmp_path) -> None:
    (tmp_path / "bad.yaml").write_text("estimation: [unclosed")
    with pytest.raises(ConfigError, match="readable YAML"):
        EstimationConfig.from_yaml(tmp_path / "bad.yaml")
    (tmp_path / "other.yaml").write_text("detector: {}\n")
    with pytest.raises(ConfigError, match=r"other\.yaml:estimation.*top-level 'estimation'"):
        EstimationConfig.from_yaml(tmp_path / "other.yaml")
    raw = copy.deepcopy(_raw())
    raw["filter"]["lost_timeout"] = 0.0
    (tmp_path / "range.yaml").write_text(yaml.safe_dump({"estimation": raw}))
    with pytest.raises(ConfigError) as info:
        EstimationConfig.from_yaml(tmp_path / "range.yaml")
    assert info.value.key_path == f"{tmp_path / 'range.yaml'}:estimation.filter.lost_timeout"


def test_direct_construction_is_checked_too() -> None:
    cfg = EstimationConfig.from_yaml()
    with pytest.raises(ConfigError) as info:
        type(cfg.filter)(**{**cfg.filter.__dict__, "gate_probability": 0.4})
    assert (info.value.key_path, info.value.value) == ("gate_probability", 0.4)
    with pytest.raises(ConfigError):
        dataclasses.replace(cfg.detector, hue_max=10)  # below hue_min: replace re-validates


# The developer guide's import rule: estimation never imports the project's other packages or the simulator;
# its third-party imports are the ones below (pinocchio for SO(3) log/exp, shared with planner).
FORBIDDEN = {"servo", "sim_bridge", "experiments", "mujoco", "robosuite", "mink"}
ALLOWED_THIRD_PARTY = {"numpy", "cv2", "filterpy", "scipy", "yaml", "pinocchio", "pydantic"}
# planner's pure maths and the shared error and schema roots (tests/test_project_rules.py says the same).
ALLOWED_PLANNER = {"planner.errors", "planner.frames", "planner.schema"}


def test_estimation_imports_only_what_it_may() -> None:
    import sys

    stdlib = set(sys.stdlib_module_names)
    for path in sorted(PACKAGE.glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                top = name.split(".")[0]
                assert top not in FORBIDDEN, f"{path.name} imports {name}"
                if top == "planner":
                    assert name in ALLOWED_PLANNER or (isinstance(node, ast.ImportFrom) and name == "planner" and all(
                        a.name in {"errors", "frames", "schema"} for a in node.names)), f"{path.name}: {name}"
                    continue
                assert top in stdlib or top in ALLOWED_THIRD_PARTY or top == "estimation", f"{path.name}: {name}"
