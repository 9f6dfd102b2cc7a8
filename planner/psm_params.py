"""Typed value objects for the PSM's kinematic and motion parameters, loaded from one YAML file.

`configs/psm_lnd400006.yaml` is the single source of truth; everything kinematic (numpy, CasADi,
Pinocchio, MuJoCo) is derived from a `PSMParams`.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import AfterValidator, Field

from planner.errors import ConfigError
from planner.schema import Float, Str, config_dataclass, float_array, read_yaml, validate
from planner.tool_features import ToolFeature, check_feature_links

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_PSM_CONFIG = CONFIG_DIR / "psm_lnd400006.yaml"

Positive = Annotated[Float, Field(gt=0.0)]


def _rotation(R: NDArray[np.float64]) -> NDArray[np.float64]:
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-12 or abs(np.linalg.det(R) - 1.0) > 1e-12:
        raise ValueError("a proper rotation (R^T R = I, det 1)")
    return R


Vector = float_array(tuple[Float, ...])
Rotation = Annotated[float_array(tuple[tuple[Float, Float, Float], tuple[Float, Float, Float],
                                       tuple[Float, Float, Float]]), AfterValidator(_rotation)]


class JointType(StrEnum):
    REVOLUTE = "revolute"
    PRISMATIC = "prismatic"


@config_dataclass
class JointSpec:
    """One modified-DH link with its joint's range and motion limits. SI units [m, rad, s]."""

    name: Str
    type: JointType
    alpha: Float  # [rad]
    a: Float  # [m]
    D: Float  # [m]
    offset: Float  # [rad] for revolute, [m] for prismatic
    lower: Float
    upper: Float
    max_velocity: Positive
    max_acceleration: Positive
    max_jerk: Positive

    def __post_init__(self) -> None:
        if self.lower >= self.upper:
            raise ConfigError("upper", self.upper, f"a number > lower ({self.lower})")


@config_dataclass
class JawSpec:
    """The jaw opening angle's range [rad], motion limits and the jaw length [m]."""

    lower: Float
    upper: Float
    max_velocity: Positive
    max_acceleration: Positive
    max_jerk: Positive
    length: Positive

    def __post_init__(self) -> None:
        if self.lower >= self.upper:
            raise ConfigError("upper", self.upper, f"a number > jaw.lower ({self.lower})")


@config_dataclass
class SafetySpec:
    """RCM safety rules [m]: minimum insertion (joint 3) and minimum goal distance from the RCM."""

    min_insertion: Float
    min_goal_distance_from_rcm: Positive


@config_dataclass
class PSMParams:
    """Everything kinematic about one PSM + tool. `R_6_tip` (the file's ``tool_tip_rotation``) is the fixed
    last-DH-frame-to-tip rotation, `q_home` (``home``) the home joint vector; both arrays are read-only.
    `tool_features`: the painted bands on the tool (issue 15, docs/psm.md); empty when the file has none."""

    name: Str
    joints: Annotated[tuple[JointSpec, ...], Field(min_length=1)]
    R_6_tip: Annotated[Rotation, Field(validation_alias="tool_tip_rotation")]
    jaw: JawSpec
    safety: SafetySpec
    q_home: Annotated[Vector, Field(validation_alias="home")]
    tool_features: tuple[ToolFeature, ...] = ()

    def __post_init__(self) -> None:
        names = [j.name for j in self.joints]
        if len(set(names)) != len(names):
            raise ConfigError("joints[].name", names, "unique joint names")
        if len(self.q_home) != len(self.joints):
            raise ConfigError("home", self.q_home.tolist(), f"a list of {len(self.joints)} numbers")
        for i, (j, v) in enumerate(zip(self.joints, self.q_home, strict=True)):
            if not j.lower <= v <= j.upper:
                raise ConfigError(f"home[{i}]", float(v), f"a value within {j.name}'s limits [{j.lower}, {j.upper}]")
        check_feature_links(self.tool_features, tuple(names))

    @property
    def n_joints(self) -> int:
        return len(self.joints)


def params_from_dict(doc: Any, source: str = "<dict>") -> PSMParams:
    """Build and validate `PSMParams` from a parsed YAML document; errors name the key path."""
    return validate(PSMParams, doc)


def load_psm_params(path: str | Path = DEFAULT_PSM_CONFIG) -> PSMParams:
    """Load and validate a PSM parameter file (default: the Large Needle Driver config)."""
    return params_from_dict(read_yaml(path, "PSM config file"), source=str(path))
