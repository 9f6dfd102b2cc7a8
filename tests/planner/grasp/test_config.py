"""The grasp planner config: the default file loads with its documented values; bad keys are named."""

from __future__ import annotations

import copy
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


@pytest.mark.parametrize(("path", "value", "key"), [
    ("prior.s_mean", 1.5, "prior.s_mean"),
    ("prior.s_std", 0.0, "prior.s_std"),
    ("prior.flip_probability", 1.0, "prior.flip_probability"),
    ("prior.bogus", 1.0, "prior.bogus"),
    ("prior.tilt_std_rad", _DELETE, "prior.tilt_std_rad"),
    ("bounds.depth_max_m", 0.002, "bounds.depth_max_m"),
    ("keep_out.0.anchor", "middle", "keep_out[0].anchor"),
    ("keep_out.1.length_m", "5 mm", "keep_out[1].length_m"),
    ("costs.joint_margin_band", 0.0, "costs.joint_margin_band"),
    ("solver.name", "snopt", "solver.name"),
    ("fallback_grid.roll_steps", 0, "fallback_grid.roll_steps"),
    ("dls_candidates", 1.5, "dls_candidates"),
])
def test_bad_values_name_the_key(path: str, value: object, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        config_from_dict(_set(_doc(), path, value))
    assert info.value.key_path == key
    assert key in str(info.value)
