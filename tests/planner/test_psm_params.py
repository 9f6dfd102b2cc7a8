"""The PSM config loads into typed values, and every bad value is refused with its key path."""

from __future__ import annotations

import copy
import dataclasses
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
    ("path", "value", "key_path", "allowed"),
    [
        (["joints", 2, "lower"], "zero", "joints[2].lower", "a finite number"),  # wrong type
        (["joints", 4, "upper"], -2.0, "joints[4].upper", "a number > lower (-1.396)"),
        (["joints", 1, "type"], "spherical", "joints[1].type", "one of ['revolute', 'prismatic']"),
        (["joints", 0, "max_jerk"], 0.0, "joints[0].max_jerk", "a number > 0"),  # out of range
        (["joints", 0, "alpha"], float("nan"), "joints[0].alpha", "a finite number"),
        (["joints", 3, "colour"], "red", "joints[3].colour", "one of the known keys ['name', 'type', 'alpha', "
         "'a', 'D', 'offset', 'lower', 'upper', 'max_velocity', 'max_acceleration', 'max_jerk']"),  # unknown key
        (["joints", 3, "D"], KeyError, "joints[3].D", "a value (this key is required)"),
        (["joints"], [], "joints", "a list of at least 1 item"),
        (["tool_tip_rotation"], [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "tool_tip_rotation",
         "a proper rotation (R^T R = I, det 1)"),
        (["tool_tip_rotation", 1], [0, 1], "tool_tip_rotation[1]", "a list of 3 finite numbers"),
        (["jaw", "length"], -0.01, "jaw.length", "a number > 0"),
        (["home", 2], 0.5, "home[2]", "a value within insertion's limits [0.0, 0.24]"),
        (["home", 1], True, "home[1]", "a finite number"),  # a bool is not a number
        (["speed"], 3, "speed", "one of the known keys ['name', 'joints', 'tool_tip_rotation', 'jaw', 'safety', "
         "'home', 'tool_features']"),  # the file's keys, not the attribute names (R_6_tip, q_home)
        (["R_6_tip"], [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "R_6_tip", None),  # an attribute name is no file key
    ],
)
def test_bad_config_names_the_key(doc: dict[str, Any], path: list[Any], value: Any, key_path: str,
                                  allowed: str | None) -> None:
    with pytest.raises(ConfigError) as info:
        params_from_dict(_broken(doc, path, value))
    assert info.value.key_path == key_path
    assert key_path in str(info.value)
    assert info.value.allowed == allowed if allowed else info.value.allowed.startswith("one of the known keys")
    if value is not KeyError and value == value:  # the offending value itself (nan != nan)
        assert info.value.value == value


def test_arrays_are_read_only_and_replace_revalidates(doc: dict[str, Any]) -> None:
    p = load_psm_params()
    assert not p.R_6_tip.flags.writeable
    assert not p.q_home.flags.writeable
    moved = dataclasses.replace(p, joints=(dataclasses.replace(p.joints[0], a=0.001), *p.joints[1:]))
    assert moved.joints[0].a == 0.001
    np.testing.assert_array_equal(moved.q_home, p.q_home)
    with pytest.raises(ConfigError) as info:
        dataclasses.replace(p.joints[0], max_velocity=-1.0)
    assert (info.value.key_path, info.value.value) == ("max_velocity", -1.0)


def test_missing_file() -> None:
    with pytest.raises(ConfigError, match="no_such_psm"):
        load_psm_params("no_such_psm.yaml")
