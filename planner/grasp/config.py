"""Typed, validated configuration of the grasp planner, loaded from ``configs/grasp.yaml``.

Every key is required and unknown keys are refused; errors are `ConfigError` with the dotted key path,
the value and what is allowed (as `planner.psm_params` does for the PSM file). The sources of the
default numbers are comments in the YAML file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import yaml

from planner.config_io import integer, mapping, number
from planner.errors import ConfigError, InvalidInput
from planner.grasp.prior import GraspPrior
from planner.psm_params import CONFIG_DIR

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


class NeedleEnd(StrEnum):
    TIP = "tip"
    TAIL = "tail"


@dataclass(frozen=True)
class KeepOutArc:
    """An arc of the needle the jaws must not touch: `length` [m] of wire measured from one end."""

    name: str
    anchor: NeedleEnd
    length: float


@dataclass(frozen=True)
class GraspBounds:
    """Hard bounds on the grasp parameters: |tilt| <= tilt_max [rad], depth_min <= depth <= depth_max [m]."""

    tilt_max: float
    depth_min: float
    depth_max: float


@dataclass(frozen=True)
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

    prior: float
    joint_margin: float
    joint_margin_band: float
    distance: float
    manipulability: float
    manipulability_threshold: float

    def as_vector(self) -> tuple[float, float, float, float]:
        """(prior, joint_margin, distance, manipulability): the order of the cost terms."""
        return (self.prior, self.joint_margin, self.distance, self.manipulability)


class SolverName(StrEnum):
    IPOPT = "ipopt"
    SQPMETHOD = "sqpmethod"


@dataclass(frozen=True)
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
    max_iterations: int
    tolerance: float
    constraint_tolerance: float
    pose_tolerance_m: float
    pose_tolerance_rad: float


@dataclass(frozen=True)
class GridSpec:
    """A grid over the grasp parameters (both flips): steps per parameter. One step uses the prior mode."""

    s_steps: int
    roll_steps: int
    tilt_steps: int
    depth_steps: int

    @property
    def size(self) -> int:
        return 2 * self.s_steps * self.roll_steps * self.tilt_steps * self.depth_steps


@dataclass(frozen=True)
class GraspPlannerConfig:
    """Everything the grasp planner needs besides the PSM and the needle (``configs/grasp.yaml``).

    Attributes:
        prior: the default teleoperation prior.
        bounds: hard bounds on tilt and depth.
        keep_out: arcs the jaws must not touch (anchored at the tip or the tail).
        jaw_half_width: half the jaw blade's width [m]: the jaws cover +-this much wire round the grasp
            point, so it is added to each keep-out.
        weights: the cost weights.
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

    prior: GraspPrior
    bounds: GraspBounds
    keep_out: tuple[KeepOutArc, ...]
    jaw_half_width: float
    weights: CostWeights
    pregrasp_backoff: float
    solver: SolverSettings
    seed_grid: GridSpec
    seed_s_span_stds: float
    seed_starts: int
    seed_roll_separation: float
    fallback_grid: GridSpec
    dls_candidates: int

    @classmethod
    def default(cls) -> GraspPlannerConfig:
        return load_grasp_config(DEFAULT_GRASP_CONFIG)

    def keep_out_length(self, anchor: NeedleEnd) -> float:
        """The longest keep-out arc at `anchor` [m] (0 if none)."""
        return max((k.length for k in self.keep_out if k.anchor is anchor), default=0.0)


# ---------------------------------------------------------------------------------------------- loading


_PRIOR_KEYS = ("s_mean", "s_std", "roll_mean_rad", "roll_std_rad", "tilt_mean_rad", "tilt_std_rad",
               "depth_mean_m", "depth_std_m", "flip_probability")
_GRID_KEYS = ("s_steps", "roll_steps", "tilt_steps", "depth_steps")
_MAX_GRID_STEPS = 1000


def _prior(node: Any, path: str) -> GraspPrior:
    m = mapping(node, path, _PRIOR_KEYS)
    v = {k: number(m[k], f"{path}.{k}") for k in _PRIOR_KEYS}
    for k in ("s_std", "roll_std_rad", "tilt_std_rad", "depth_std_m"):
        number(m[k], f"{path}.{k}", 0.0, math.inf, lo_open=True)
    number(m["s_mean"], f"{path}.s_mean", 0.0, 1.0)
    number(m["flip_probability"], f"{path}.flip_probability", 0.0, 1.0, lo_open=True)
    if v["flip_probability"] >= 1.0:
        raise ConfigError(f"{path}.flip_probability", m["flip_probability"], "a number in (0, 1)")
    try:
        return GraspPrior.from_stds(v["s_mean"], v["s_std"], v["roll_mean_rad"], v["roll_std_rad"],
                                    v["tilt_mean_rad"], v["tilt_std_rad"], v["depth_mean_m"], v["depth_std_m"],
                                    v["flip_probability"])
    except InvalidInput as exc:
        raise ConfigError(path, m, str(exc)) from None


def _grid(node: Any, path: str) -> GridSpec:
    m = mapping(node, path, _GRID_KEYS)
    return GridSpec(*(integer(m[k], f"{path}.{k}", 1, _MAX_GRID_STEPS) for k in _GRID_KEYS))


def config_from_dict(doc: Any, source: str = "<dict>") -> GraspPlannerConfig:
    """Build and validate a `GraspPlannerConfig` from a parsed YAML document; errors name the key path."""
    top = ("prior", "bounds", "keep_out", "jaw_half_width_m", "costs", "pregrasp_backoff_m", "solver",
           "seed_grid", "seed_s_span_stds", "seed_starts", "seed_roll_separation_rad", "fallback_grid",
           "dls_candidates")
    m = mapping(doc, "", top)
    prior = _prior(m["prior"], "prior")

    b = mapping(m["bounds"], "bounds", ("tilt_max_rad", "depth_min_m", "depth_max_m"))
    bounds = GraspBounds(
        tilt_max=number(b["tilt_max_rad"], "bounds.tilt_max_rad", 0.0, 0.5 * math.pi),
        depth_min=number(b["depth_min_m"], "bounds.depth_min_m", 0.0, 0.1),
        depth_max=number(b["depth_max_m"], "bounds.depth_max_m", 0.0, 0.1),
    )
    if bounds.depth_min >= bounds.depth_max:
        raise ConfigError("bounds.depth_max_m", b["depth_max_m"], f"a number > bounds.depth_min_m ({bounds.depth_min})")
    if not bounds.depth_min <= prior.depth_mean <= bounds.depth_max:
        raise ConfigError("prior.depth_mean_m", prior.depth_mean,
                          f"a depth within bounds [{bounds.depth_min}, {bounds.depth_max}] m")
    if abs(prior.tilt_mean) > bounds.tilt_max:
        raise ConfigError("prior.tilt_mean_rad", prior.tilt_mean,
                          f"a tilt within +-bounds.tilt_max_rad ({bounds.tilt_max})")

    if not isinstance(m["keep_out"], list):
        raise ConfigError("keep_out", m["keep_out"], "a list of {name, anchor, length_m}")
    arcs = []
    for i, node in enumerate(m["keep_out"]):
        k = mapping(node, f"keep_out[{i}]", ("name", "anchor", "length_m"))
        try:
            anchor = NeedleEnd(k["anchor"])
        except ValueError:
            raise ConfigError(f"keep_out[{i}].anchor", k["anchor"],
                              "'tip' or 'tail' (keep-outs are arcs from one end of the needle)") from None
        arcs.append(KeepOutArc(str(k["name"]), anchor, number(k["length_m"], f"keep_out[{i}].length_m", 0.0, 0.1)))

    c = mapping(m["costs"], "costs", ("prior", "joint_margin", "joint_margin_band", "distance", "manipulability",
                                       "manipulability_threshold"))
    weights = CostWeights(
        prior=number(c["prior"], "costs.prior", 0.0, 1e6, lo_open=True),
        joint_margin=number(c["joint_margin"], "costs.joint_margin", 0.0, 1e6),
        joint_margin_band=number(c["joint_margin_band"], "costs.joint_margin_band", 0.0, 0.5, lo_open=True),
        distance=number(c["distance"], "costs.distance", 0.0, 1e6),
        manipulability=number(c["manipulability"], "costs.manipulability", 0.0, 1e6),
        manipulability_threshold=number(c["manipulability_threshold"], "costs.manipulability_threshold", 0.0, 1.0,
                                         lo_open=True),
    )

    s = mapping(m["solver"], "solver", ("name", "max_iterations", "tolerance", "constraint_tolerance",
                                         "pose_tolerance_m", "pose_tolerance_rad"))
    try:
        name = SolverName(s["name"])
    except ValueError:
        raise ConfigError("solver.name", s["name"], f"one of {[n.value for n in SolverName]}") from None
    solver = SolverSettings(
        name=name,
        max_iterations=integer(s["max_iterations"], "solver.max_iterations", 1, 10000),
        tolerance=number(s["tolerance"], "solver.tolerance", 0.0, 1.0, lo_open=True),
        constraint_tolerance=number(s["constraint_tolerance"], "solver.constraint_tolerance", 0.0, 1.0, lo_open=True),
        pose_tolerance_m=number(s["pose_tolerance_m"], "solver.pose_tolerance_m", 0.0, 0.01, lo_open=True),
        pose_tolerance_rad=number(s["pose_tolerance_rad"], "solver.pose_tolerance_rad", 0.0, 0.1, lo_open=True),
    )
    return GraspPlannerConfig(
        prior=prior,
        bounds=bounds,
        keep_out=tuple(arcs),
        jaw_half_width=number(m["jaw_half_width_m"], "jaw_half_width_m", 0.0, 0.01),
        weights=weights,
        pregrasp_backoff=number(m["pregrasp_backoff_m"], "pregrasp_backoff_m", 0.0, 0.1),
        solver=solver,
        seed_grid=_grid(m["seed_grid"], "seed_grid"),
        seed_s_span_stds=number(m["seed_s_span_stds"], "seed_s_span_stds", 0.0, 100.0),
        seed_starts=integer(m["seed_starts"], "seed_starts", 1, 100),
        seed_roll_separation=number(m["seed_roll_separation_rad"], "seed_roll_separation_rad", 0.0, 3.141592653589793),
        fallback_grid=_grid(m["fallback_grid"], "fallback_grid"),
        dls_candidates=integer(m["dls_candidates"], "dls_candidates", 0, 100000),
    )


def load_grasp_config(path: str | Path = DEFAULT_GRASP_CONFIG) -> GraspPlannerConfig:
    """Load and validate a grasp planner config file (default ``configs/grasp.yaml``)."""
    p = Path(path)
    try:
        with p.open() as f:
            doc = yaml.safe_load(f)
    except FileNotFoundError:
        raise ConfigError(str(p), None, "an existing grasp planner config file") from None
    return config_from_dict(doc, source=str(p))
