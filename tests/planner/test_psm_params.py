"""The PSM config loads into typed values, and every bad value is refused with its key path."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from planner.errors import ConfigError
from planner.psm_params import DEFAULT_PSM_CONFIG, JointType, load_psm_params, params_from_dict


@pytest.fixture(scope="module")
def doc() -> dict[str, Any]:
    return yaml.safe_load(Path(DEFAULT_PSM_CONFIG).read_text())


def test_default_config_values() -> None:
    p = load_psm_params()
    assert [j.name for j in p.joints] == [
        "outer_yaw", "outer_pitch", "insertion", "tool_roll", "wrist_pitch", "wrist_yaw"]
    assert [j.type for j in p.joints].count(JointType.PRISMATIC) == 1
    assert p.joints[2].offset == -0.4318
    assert p.joints[5].a == 0.0091
    assert p.safety.min_insertion == 0.045
    np.testing.assert_array_equal(p.R_6_tip, [[0, -1, 0], [0, 0, 1], [-1, 0, 0]])
    np.testing.assert_array_equal(p.q_home, [0, 0, 0.12, 0, 0, 0])


def _broken(doc: dict[str, Any], path: list[Any], value: Any) -> dict[str, Any]:
    d = copy.deepcopy(doc)
    node = d
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


@pytest.mark.parametrize(
    ("path", "value", "key_path"),
    [
        (["joints", 2, "lower"], "zero", "joints[2].lower"),
        (["joints", 4, "upper"], -2.0, "joints[4].upper"),
        (["joints", 1, "type"], "spherical", "joints[1].type"),
        (["joints", 0, "max_jerk"], 0.0, "joints[0].max_jerk"),
        (["joints", 0, "alpha"], float("nan"), "joints[0].alpha"),
        (["joints", 3, "colour"], "red", "joints[3].colour"),
        (["joints", 3, "D"], KeyError, "joints[3].D"),
        (["tool_tip_rotation"], [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "tool_tip_rotation"),
        (["jaw", "length"], -0.01, "jaw.length"),
        (["home", 2], 0.5, "home[2]"),
        (["speed"], 3, "speed"),
    ],
)
def test_bad_config_names_the_key(doc: dict[str, Any], path: list[Any], value: Any, key_path: str) -> None:
    with pytest.raises(ConfigError) as info:
        params_from_dict(_broken(doc, path, value))
    assert info.value.key_path == key_path
    assert key_path in str(info.value)


def test_missing_file() -> None:
    with pytest.raises(ConfigError, match="no_such_psm"):
        load_psm_params("no_such_psm.yaml")
