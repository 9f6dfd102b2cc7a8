"""The grasp planner config: the default file loads with its documented values; bad keys are named."""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import pytest
import yaml

from planner.errors import ConfigError
from planner.grasp.config import DEFAULT_GRASP_CONFIG, GraspPlannerConfig, NeedleEnd, config_from_dict


def _doc() -> dict[str, Any]:
    with DEFAULT_GRASP_CONFIG.open() as f:
        return yaml.safe_load(f)


def test_default_config_values() -> None:
    c = GraspPlannerConfig.default()
    assert c.keep_out_length(NeedleEnd.TAIL) == 0.008
    assert c.keep_out_length(NeedleEnd.TIP) == 0.005
    assert c.bounds.depth_min < c.prior.depth_mean < c.bounds.depth_max
    assert c.pregrasp_backoff == 0.010  # one jaw length, as configs/kinematics_dry_run.yaml
    assert c.solver.name.value == "ipopt"
    assert c.fallback_grid.size == 2 * 7 * 24 * 3 * 3


def _set(doc: dict[str, Any], path: str, value: object) -> dict[str, Any]:
    d = copy.deepcopy(doc)
    node: Any = d
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return d


_DELETE = object()


@pytest.mark.parametrize(("path", "value", "key", "allowed"), [
    ("prior.s_mean", 1.5, "prior.s_mean", "a number in [0, 1]"),  # out of range
    ("prior.s_std", 0.0, "prior.s_std", "a number > 0"),
    ("prior.flip_probability", 1.0, "prior.flip_probability", "a number in (0, 1)"),
    ("prior.bogus", 1.0, "prior.bogus", "one of the known keys ['s_mean', 's_std', 'roll_mean_rad', "
     "'roll_std_rad', 'tilt_mean_rad', 'tilt_std_rad', 'depth_mean_m', 'depth_std_m', 'flip_probability']"),
    ("prior.tilt_std_rad", _DELETE, "prior.tilt_std_rad", "a value (this key is required)"),
    ("prior.depth_mean_m", 0.02, "prior.depth_mean_m", "a depth within bounds [0.003, 0.009] m"),
    ("bounds.depth_max_m", 0.002, "bounds.depth_max_m", "a number > bounds.depth_min_m (0.003)"),
    ("bounds.depth_max", 0.01, "bounds.depth_max", None),  # the attribute name is not a key of the file
    ("keep_out.0.anchor", "middle", "keep_out[0].anchor", "one of ['tip', 'tail']"),
    ("keep_out.1.length_m", "5 mm", "keep_out[1].length_m", "a number in [0, 0.1]"),  # wrong type
    ("costs.joint_margin_band", 0.0, "costs.joint_margin_band", "a number in (0, 0.5]"),
    ("solver.name", "snopt", "solver.name", "one of ['ipopt', 'sqpmethod']"),
    ("fallback_grid.roll_steps", 0, "fallback_grid.roll_steps", "an integer in [1, 1000]"),
    ("dls_candidates", 1.5, "dls_candidates", "an integer in [0, 100000]"),
    ("seed_starts", True, "seed_starts", "an integer in [1, 100]"),  # a bool is not an integer
])
def test_bad_values_name_the_key(path: str, value: object, key: str, allowed: str | None) -> None:
    with pytest.raises(ConfigError) as info:
        config_from_dict(_set(_doc(), path, value))
    assert info.value.key_path == key
    assert key in str(info.value)
    assert info.value.value == (None if value is _DELETE else value)
    assert info.value.allowed == allowed if allowed else info.value.allowed.startswith("one of the known keys")


def test_attributes_drop_the_unit_suffixes_and_replace_revalidates() -> None:
    c = GraspPlannerConfig.default()
    doc = _doc()
    assert (c.bounds.tilt_max, c.bounds.depth_max) == (doc["bounds"]["tilt_max_rad"], doc["bounds"]["depth_max_m"])
    assert c.weights.as_vector() == tuple(doc["costs"][k] for k in ("prior", "joint_margin", "distance",
                                                                     "manipulability"))
    assert c.prior.roll_std == pytest.approx(doc["prior"]["roll_std_rad"])
    lighter = dataclasses.replace(c, weights=dataclasses.replace(c.weights, prior=2.0))
    assert lighter.weights.prior == 2.0
    assert lighter.prior is c.prior
    with pytest.raises(ConfigError) as info:
        dataclasses.replace(c.bounds, depth_min=0.05)
    assert info.value.key_path == "depth_max_m"
