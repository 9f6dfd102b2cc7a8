"""Configuration files load, and every bad value is refused with its key path and allowed range."""

from __future__ import annotations

import ast
import copy
from pathlib import Path

import pytest
import yaml

from estimation.config import CONFIG_DIR, DEFAULT_ESTIMATION_CONFIG, EstimationConfig, load_section
from estimation.errors import ConfigError
from estimation.needle import NeedleModel

PACKAGE = Path(__file__).resolve().parents[2] / "estimation"


def _raw() -> dict:
    return yaml.safe_load(DEFAULT_ESTIMATION_CONFIG.read_text())["estimation"]


def test_shipped_configs_load() -> None:
    cfg = EstimationConfig.from_yaml()
    assert cfg.tracker.pixel_sigma == 0.3
    assert cfg.filter.lost_timeout == 0.5
    model = NeedleModel.from_yaml(CONFIG_DIR / "needle.yaml")
    assert model.radius == 0.012
    assert model.identity_margin > 2 * cfg.tracker.chord_tolerance


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("filter", "lost_timeout"), -1.0, r"filter\.lost_timeout.*\(0, 60\] s"),
        (("tracker", "pixel_sigma"), "0.3", r"tracker\.pixel_sigma.*a number"),
        (("detector", "hue_min"), 200, r"detector\.hue_min.*\[0, 179\]"),
        (("detector", "colour_order"), "bgra", r"detector\.colour_order.*bgr"),
        (("detector", "hue_min"), 90, r"detector\.hue_min.*<= hue_max"),
        (("stillness", "speed_exit"), 0.0005, r"stillness\.speed_exit.*>= speed_enter"),
        (("tracker", "max_iterations"), 2.5, r"tracker\.max_iterations.*an integer"),
    ],
)
def test_bad_values_name_key_and_range(path: tuple[str, str], value: object, match: str) -> None:
    raw = copy.deepcopy(_raw())
    raw[path[0]][path[1]] = value
    with pytest.raises(ConfigError, match=match):
        load_section(EstimationConfig, raw, "estimation")


def test_missing_and_unknown_keys() -> None:
    raw = copy.deepcopy(_raw())
    del raw["filter"]["accel_psd"]
    with pytest.raises(ConfigError, match=r"filter\.accel_psd.*present"):
        load_section(EstimationConfig, raw, "estimation")
    raw = copy.deepcopy(_raw())
    raw["tracker"]["gate_sigmaa"] = 4.0
    with pytest.raises(ConfigError, match=r"tracker\.gate_sigmaa"):
        load_section(EstimationConfig, raw, "estimation")


def test_unreadable_file(tmp_path) -> None:
    (tmp_path / "bad.yaml").write_text("estimation: [unclosed")
    with pytest.raises(ConfigError, match="readable YAML"):
        EstimationConfig.from_yaml(tmp_path / "bad.yaml")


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
