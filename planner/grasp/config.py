"""Typed, validated configuration of the grasp planner, loaded from ``configs/grasp.yaml``.

Every key is required and unknown keys are refused (`planner.schema`); errors are `ConfigError` with the
dotted key path, the value and what is allowed. Attributes drop the file's unit suffixes (``depth_min_m``
is `GraspBounds.depth_min` [m]). The sources of the default numbers are comments in the YAML file.
"""

from __future__ import annotations

import math
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, PlainValidator

from planner.errors import ConfigError
from planner.grasp.prior import GraspPrior
from planner.psm_params import CONFIG_DIR
from planner.schema import Float, Int, Str, config_dataclass, read_yaml, validate

__all__ = [
    "DEFAULT_GRASP_CONFIG",
    "CostWeights",
    "GraspBounds",
    "GraspPlannerConfig",
    "GridSpec",
    "KeepOutArc",
    "NeedleEnd",
    "SolverSettings",
    "load_grasp_config",
]

DEFAULT_GRASP_CONFIG = CONFIG_DIR / "grasp.yaml"
MAX_GRID_STEPS = 1000

Positive = Annotated[Float, Field(gt=0.0)]


class NeedleEnd(StrEnum):
    TIP = "tip"
    TAIL = "tail"


@config_dataclass
class PriorSpec:
    """The prior as ``grasp.yaml`` writes it: the roll's spread as a standard deviation (`GraspPrior.from_stds`)."""

    s_mean: Annotated[Float, Field(ge=0.0, le=1.0)]
    s_std: Positive
    roll_mean_rad: Float
    roll_std_rad: Positive
    tilt_mean_rad: Float
    tilt_std_rad: Positive
    depth_mean_m: Float
    depth_std_m: Positive
    flip_probability: Annotated[Float, Field(gt=0.0, lt=1.0)]


def _prior(value: Any) -> GraspPrior:
    if isinstance(value, GraspPrior):
        return value
    p = validate(PriorSpec, value)  # errors name their keys under `prior` (the caller's location)
    return GraspPrior.from_stds(p.s_mean, p.s_std, p.roll_mean_rad, p.roll_std_rad, p.tilt_mean_rad,
                                p.tilt_std_rad, p.depth_mean_m, p.depth_std_m, p.flip_probability)


@config_dataclass
class KeepOutArc:
    """An arc of the needle the jaws must not touch: `length` [m] of wire measured from one end."""

    name: Str
    anchor: NeedleEnd
    length: Annotated[Float, Field(ge=0.0, le=0.1, validation_alias="length_m")]


@config_dataclass
class GraspBounds:
    """Hard bounds on the grasp parameters: |tilt| <= tilt_max [rad], depth_min <= depth <= depth_max [m]."""

    tilt_max: Annotated[Float, Field(ge=0.0, le=0.5 * math.pi, validation_alias="tilt_max_rad")]
    depth_min: Annotated[Float, Field(ge=0.0, le=0.1, validation_alias="depth_min_m")]
    depth_max: Annotated[Float, Field(ge=0.0, le=0.1, validation_alias="depth_max_m")]

    def __post_init__(self) -> None:
        if self.depth_min >= self.depth_max:
            raise ConfigError("depth_max_m", self.depth_max, f"a number > bounds.depth_min_m ({self.depth_min})")


@config_dataclass
class CostWeights:
    """Weights of the four cost terms and the shapes of the two hinge terms.

    Attributes:
        prior: weight of the prior NLL [nats].
        joint_margin: weight of the joint-limit margin term (1 per joint sitting exactly at a limit).
        joint_margin_band: fraction of each joint's range next to each limit where that term grows.
        distance: weight of the squared, range-normalised joint distance from the current configuration.
        manipulability: weight of the wrist-manipulability deficit (1 at a singular wrist).
        manipulability_threshold: wrist manipulability ``|det J_w,wrist|`` below which the deficit grows.
    """

    prior: Annotated[Float, Field(gt=0.0, le=1e6)]
    joint_margin: Annotated[Float, Field(ge=0.0, le=1e6)]
    joint_margin_band: Annotated[Float, Field(gt=0.0, le=0.5)]
    distance: Annotated[Float, Field(ge=0.0, le=1e6)]
    manipulability: Annotated[Float, Field(ge=0.0, le=1e6)]
    manipulability_threshold: Annotated[Float, Field(gt=0.0, le=1.0)]

    def as_vector(self) -> tuple[float, float, float, float]:
        """(prior, joint_margin, distance, manipulability): the order of the cost terms."""
        return (self.prior, self.joint_margin, self.distance, self.manipulability)


class SolverName(StrEnum):
    IPOPT = "ipopt"
    SQPMETHOD = "sqpmethod"


@config_dataclass
class SolverSettings:
    """The NLP solver and its acceptance tests.

    Attributes:
        name: ``ipopt`` or ``sqpmethod`` (with the qpOASES QP solver).
        max_iterations: iteration cap per NLP start.
        tolerance: the solver's optimality tolerance (IPOPT ``tol``; sqpmethod ``tol_du``).
        constraint_tolerance: allowed violation of the scaled FK equality (IPOPT ``constr_viol_tol``).
        pose_tolerance_m, pose_tolerance_rad: the numpy FK of the returned q must match the grasp pose to
            these, or the solution is refused.
    """

    name: SolverName
    max_iterations: Annotated[Int, Field(ge=1, le=10000)]
    tolerance: Annotated[Float, Field(gt=0.0, le=1.0)]
    constraint_tolerance: Annotated[Float, Field(gt=0.0, le=1.0)]
    pose_tolerance_m: Annotated[Float, Field(gt=0.0, le=0.01)]
    pose_tolerance_rad: Annotated[Float, Field(gt=0.0, le=0.1)]


GridSteps = Annotated[Int, Field(ge=1, le=MAX_GRID_STEPS)]


@config_dataclass
class GridSpec:
    """A grid over the grasp parameters (both flips): steps per parameter. One step uses the prior mode."""

    s_steps: GridSteps
    roll_steps: GridSteps
    tilt_steps: GridSteps
    depth_steps: GridSteps

    @property
    def size(self) -> int:
        return 2 * self.s_steps * self.roll_steps * self.tilt_steps * self.depth_steps


@config_dataclass
class GraspPlannerConfig:
    """Everything the grasp planner needs besides the PSM and the needle (``configs/grasp.yaml``).

    Attributes:
        prior: the default teleoperation prior.
        bounds: hard bounds on tilt and depth.
        keep_out: arcs the jaws must not touch (anchored at the tip or the tail).
        jaw_half_width: half the jaw blade's width [m]: the jaws cover +-this much wire round the grasp
            point, so it is added to each keep-out.
        weights: the cost weights (the file's ``costs``).
        pregrasp_backoff: distance of the pre-grasp behind the grasp along -z_tip [m].
        solver: the NLP solver settings.
        seed_grid: the small scan that seeds the NLP when the prior's mode is unreachable; its s axis
            spans the prior's mean +- `seed_s_span_stds` standard deviations (within the free arc).
        seed_s_span_stds: half-width of the seed scan's s axis, in prior standard deviations.
        seed_starts: NLP starts per branch when the mode is unreachable: the cheapest seed, then the
            cheapest seeds whose roll differs by at least `seed_roll_separation` from every start so far
            (the feasible rolls then form an interval that excludes the mode, with a local optimum at each
            end).
        seed_roll_separation: see `seed_starts` [rad].
        fallback_grid: the coarse grid of the fallback.
        dls_candidates: how many of the fallback grid's best-prior candidates DLS IK tries when no grid
            grasp has an analytic solution.
    """

    prior: Annotated[GraspPrior, PlainValidator(_prior)]
    bounds: GraspBounds
    keep_out: tuple[KeepOutArc, ...]
    jaw_half_width: Annotated[Float, Field(ge=0.0, le=0.01, validation_alias="jaw_half_width_m")]
    weights: Annotated[CostWeights, Field(validation_alias="costs")]
    pregrasp_backoff: Annotated[Float, Field(ge=0.0, le=0.1, validation_alias="pregrasp_backoff_m")]
    solver: SolverSettings
    seed_grid: GridSpec
    seed_s_span_stds: Annotated[Float, Field(ge=0.0, le=100.0)]
    seed_starts: Annotated[Int, Field(ge=1, le=100)]
    seed_roll_separation: Annotated[Float, Field(ge=0.0, le=math.pi, validation_alias="seed_roll_separation_rad")]
    fallback_grid: GridSpec
    dls_candidates: Annotated[Int, Field(ge=0, le=100000)]

    def __post_init__(self) -> None:
        b, p = self.bounds, self.prior
        if not b.depth_min <= p.depth_mean <= b.depth_max:
            raise ConfigError("prior.depth_mean_m", p.depth_mean,
                              f"a depth within bounds [{b.depth_min}, {b.depth_max}] m")
        if abs(p.tilt_mean) > b.tilt_max:
            raise ConfigError("prior.tilt_mean_rad", p.tilt_mean, f"a tilt within +-bounds.tilt_max_rad ({b.tilt_max})")

    @classmethod
    def default(cls) -> GraspPlannerConfig:
        return load_grasp_config(DEFAULT_GRASP_CONFIG)

    def keep_out_length(self, anchor: NeedleEnd) -> float:
        """The longest keep-out arc at `anchor` [m] (0 if none)."""
        return max((k.length for k in self.keep_out if k.anchor is anchor), default=0.0)


def config_from_dict(doc: Any, source: str = "<dict>") -> GraspPlannerConfig:
    """Build and validate a `GraspPlannerConfig` from a parsed YAML document; errors name the key path."""
    return validate(GraspPlannerConfig, doc)


def load_grasp_config(path: str | Path = DEFAULT_GRASP_CONFIG) -> GraspPlannerConfig:
    """Load and validate a grasp planner config file (default ``configs/grasp.yaml``)."""
    return config_from_dict(read_yaml(path, "grasp planner config file"), source=str(path))
