"""`ToolFeature`: one painted band on the instrument, as a point and an axis in a link's MDH frame.

The kinematic config's ``tool_features:`` list (configs/psm_lnd400006.yaml) is the ONE source of truth for
them: the sim paints them from it (`sim_bridge.psm_mjcf`) and the tool-feedback estimator's model takes their
nominal positions from `planner.kinematics.PSM.tool_feature_points` (docs/psm.md, "Tool features").
"""

from __future__ import annotations

import re
from typing import Annotated

import numpy as np
from pydantic import Field

from planner.errors import ConfigError
from planner.schema import Float, Str, config_dataclass, float_array

UNIT_TOLERANCE = 1e-9  # [-] |‖axis‖ - 1| allowed: the file writes exact unit vectors
FEATURE_NAME = re.compile(r"[a-z][a-z0-9_]*")  # it becomes part of a MuJoCo geom name

Vec3 = float_array(tuple[Float, Float, Float])
Positive = Annotated[Float, Field(gt=0.0)]


@config_dataclass
class ToolFeature:
    """A band of `length_m` along `axis` (a unit vector), `diameter_m` across, centred at `centre_m`, all in
    the MDH frame of joint `link` (the frame after that joint, `PSM.link_frames`) [m]. Arrays read-only."""

    name: Str
    link: Str  # a joint name of the same config (checked by `PSMParams`)
    centre_m: Vec3
    axis: Vec3
    length_m: Positive
    diameter_m: Positive

    def __post_init__(self) -> None:
        if FEATURE_NAME.fullmatch(self.name) is None:
            raise ConfigError("name", self.name, "a lower-case identifier [a-z][a-z0-9_]* (it names a sim geom)")
        norm = float(np.linalg.norm(self.axis))
        if abs(norm - 1.0) > UNIT_TOLERANCE:
            raise ConfigError("axis", self.axis.tolist(), f"a unit 3-vector (its norm is {norm:.6g})")


def check_feature_links(features: tuple[ToolFeature, ...], joint_names: tuple[str, ...]) -> None:
    """Every feature names a joint of the chain, and no two features share a name."""
    for i, f in enumerate(features):
        if f.link not in joint_names:
            raise ConfigError(f"tool_features[{i}].link", f.link, f"one of the joint names {list(joint_names)}")
    names = [f.name for f in features]
    if len(set(names)) != len(names):
        raise ConfigError("tool_features[].name", names, "unique feature names")
