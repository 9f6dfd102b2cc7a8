"""Typed value objects for the PSM's kinematic and motion parameters, loaded from one YAML file.

`configs/psm_lnd400006.yaml` is the single source of truth; everything kinematic (numpy, CasADi,
Pinocchio, MuJoCo) is derived from a `PSMParams`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from planner.config_io import mapping, number
from planner.errors import ConfigError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_PSM_CONFIG = CONFIG_DIR / "psm_lnd400006.yaml"


class JointType(StrEnum):
    REVOLUTE = "revolute"
    PRISMATIC = "prismatic"


@dataclass(frozen=True)
class JointSpec:
    """One modified-DH link with its joint's range and motion limits. SI units [m, rad, s]."""

    name: str
    type: JointType
    alpha: float  # [rad]
    a: float  # [m]
    D: float  # [m]
    offset: float  # [rad] for revolute, [m] for prismatic
    lower: float
    upper: float
    max_velocity: float
    max_acceleration: float
    max_jerk: float


@dataclass(frozen=True)
class JawSpec:
    """The jaw opening angle's range [rad], motion limits and the jaw length [m]."""

    lower: float
    upper: float
    max_velocity: float
    max_acceleration: float
    max_jerk: float
    length: float


@dataclass(frozen=True)
class SafetySpec:
    """RCM safety rules [m]: minimum insertion (joint 3) and minimum goal distance from the RCM."""

    min_insertion: float
    min_goal_distance_from_rcm: float


@dataclass(frozen=True)
class PSMParams:
    """Everything kinematic about one PSM + tool. `R_6_tip` is the fixed last-DH-frame-to-tip rotation."""

    name: str
    joints: tuple[JointSpec, ...]
    R_6_tip: NDArray[np.float64]
    jaw: JawSpec
    safety: SafetySpec
    q_home: NDArray[np.float64]

    @property
    def n_joints(self) -> int:
        return len(self.joints)


# ---------------------------------------------------------------------------------------------- loading

_JOINT_KEYS = {f for f in JointSpec.__dataclass_fields__}
_JAW_KEYS = {f for f in JawSpec.__dataclass_fields__}
_SAFETY_KEYS = {f for f in SafetySpec.__dataclass_fields__}
_TOP_KEYS = {"name", "joints", "tool_tip_rotation", "jaw", "safety", "home"}


def _positive(node: Any, path: str) -> float:
    return number(node, path, lo=0.0, lo_open=True)


def _joint(node: Any, path: str) -> JointSpec:
    m = mapping(node, path, _JOINT_KEYS)
    try:
        jtype = JointType(m["type"])
    except ValueError:
        raise ConfigError(f"{path}.type", m["type"], f"one of {[t.value for t in JointType]}") from None
    spec = JointSpec(
        name=str(m["name"]),
        type=jtype,
        alpha=number(m["alpha"], f"{path}.alpha"),
        a=number(m["a"], f"{path}.a"),
        D=number(m["D"], f"{path}.D"),
        offset=number(m["offset"], f"{path}.offset"),
        lower=number(m["lower"], f"{path}.lower"),
        upper=number(m["upper"], f"{path}.upper"),
        max_velocity=_positive(m["max_velocity"], f"{path}.max_velocity"),
        max_acceleration=_positive(m["max_acceleration"], f"{path}.max_acceleration"),
        max_jerk=_positive(m["max_jerk"], f"{path}.max_jerk"),
    )
    if spec.lower >= spec.upper:
        raise ConfigError(f"{path}.upper", spec.upper, f"a number > lower ({spec.lower})")
    return spec


def params_from_dict(doc: Any, source: str = "<dict>") -> PSMParams:
    """Build and validate `PSMParams` from a parsed YAML document; errors name the key path."""
    m = mapping(doc, "", _TOP_KEYS)
    if not isinstance(m["joints"], list) or len(m["joints"]) == 0:
        raise ConfigError("joints", m["joints"], "a non-empty list of joints")
    joints = tuple(_joint(j, f"joints[{i}]") for i, j in enumerate(m["joints"]))
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        raise ConfigError("joints[].name", names, "unique joint names")

    R = np.asarray(m["tool_tip_rotation"], dtype=np.float64) if isinstance(m["tool_tip_rotation"], list) else None
    if R is None or R.shape != (3, 3) or not np.isfinite(R).all():
        raise ConfigError("tool_tip_rotation", m["tool_tip_rotation"], "a 3x3 list of numbers")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-12 or abs(np.linalg.det(R) - 1.0) > 1e-12:
        raise ConfigError("tool_tip_rotation", m["tool_tip_rotation"], "a proper rotation (R^T R = I, det 1)")

    jm = mapping(m["jaw"], "jaw", _JAW_KEYS)
    jaw = JawSpec(
        lower=number(jm["lower"], "jaw.lower"),
        upper=number(jm["upper"], "jaw.upper"),
        max_velocity=_positive(jm["max_velocity"], "jaw.max_velocity"),
        max_acceleration=_positive(jm["max_acceleration"], "jaw.max_acceleration"),
        max_jerk=_positive(jm["max_jerk"], "jaw.max_jerk"),
        length=_positive(jm["length"], "jaw.length"),
    )
    if jaw.lower >= jaw.upper:
        raise ConfigError("jaw.upper", jaw.upper, f"a number > jaw.lower ({jaw.lower})")

    sm = mapping(m["safety"], "safety", _SAFETY_KEYS)
    safety = SafetySpec(
        min_insertion=number(sm["min_insertion"], "safety.min_insertion"),
        min_goal_distance_from_rcm=_positive(sm["min_goal_distance_from_rcm"], "safety.min_goal_distance_from_rcm"),
    )

    home = m["home"]
    if not isinstance(home, list) or len(home) != len(joints):
        raise ConfigError("home", home, f"a list of {len(joints)} numbers")
    q_home = np.array([number(v, f"home[{i}]") for i, v in enumerate(home)])
    for i, (j, v) in enumerate(zip(joints, q_home, strict=True)):
        if not j.lower <= v <= j.upper:
            raise ConfigError(f"home[{i}]", float(v), f"a value within {j.name}'s limits [{j.lower}, {j.upper}]")

    R.setflags(write=False)
    q_home.setflags(write=False)
    return PSMParams(name=str(m["name"]), joints=joints, R_6_tip=R, jaw=jaw, safety=safety, q_home=q_home)


def load_psm_params(path: str | Path = DEFAULT_PSM_CONFIG) -> PSMParams:
    """Load and validate a PSM parameter file (default: the Large Needle Driver config)."""
    path = Path(path)
    try:
        with path.open() as f:
            doc = yaml.safe_load(f)
    except FileNotFoundError:
        raise ConfigError(str(path), None, "an existing PSM config file") from None
    return params_from_dict(doc, source=str(path))
