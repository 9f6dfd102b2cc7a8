"""The sim config's shared field types: the config folder, poses written as axes or as a camera's
look-at, directions, fractions and colours (split from `sim_bridge.config`, which composes them).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import AfterValidator, Field, PlainValidator

from planner.errors import ConfigError
from planner.frames import frame_from_z_x, look_at, transform
from planner.schema import Float, config_dataclass, validate

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_SIM_CONFIG = CONFIG_DIR / "sim_default.yaml"
ARM_JOINT_COUNT = 6  # outer yaw, outer pitch, insertion, tool roll, wrist pitch, wrist yaw (docs/psm.md)

Array = NDArray[np.float64]

NonNegative = Annotated[Float, Field(ge=0.0)]
Positive = Annotated[Float, Field(gt=0.0)]
Fraction = Annotated[Float, Field(ge=0.0, le=1.0)]
Vec3 = tuple[Float, Float, Float]
Rgba = tuple[Fraction, Fraction, Fraction, Fraction]


def _nonzero(v: tuple[float, float, float]) -> tuple[float, float, float]:
    if math.hypot(*v) < 1e-9:
        raise ValueError("a non-zero 3-vector")
    return v


Direction = Annotated[Vec3, AfterValidator(_nonzero)]


# ------------------------------------------------------------------------------------------ poses


@config_dataclass
class PoseAxes:
    """A pose as the file writes it [m]; `x_axis` is made orthogonal to `z_axis`."""

    position: Vec3
    z_axis: Direction
    x_axis: Direction


@config_dataclass
class CameraPose:
    """The left camera as the file writes it [m]: where it is, the point it looks at, the world's up."""

    position: Vec3
    look_at: Vec3
    up: Direction


def _pose_from_axes(value: Any) -> Array:
    if isinstance(value, np.ndarray) and value.shape == (4, 4):  # built already (dataclasses.replace)
        return value
    p = validate(PoseAxes, value)
    R = frame_from_z_x(np.array(p.z_axis), np.array(p.x_axis))
    if R is None:
        raise ConfigError("x_axis", list(p.x_axis), f"a direction not parallel to z_axis {list(p.z_axis)}")
    return transform(R, np.array(p.position))


def pose_looking_at(value: Any) -> Array:
    if isinstance(value, np.ndarray) and value.shape == (4, 4):
        return value
    c = validate(CameraPose, value)
    T = look_at(np.array(c.position), np.array(c.look_at), np.array(c.up))
    if T is None:
        raise ConfigError("look_at", list(c.look_at), "a point away from the camera position, not straight along `up`")
    return T


Pose = Annotated[np.ndarray, PlainValidator(_pose_from_axes)]  # 4x4 [m]
