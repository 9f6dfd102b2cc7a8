"""The teleoperation prior: a distribution over grasp parameters, and `fit_prior` from demonstrations.

The density is a product of independent marginals over `GraspParams`:
- s, tilt, depth: normal, ``N(mean, std^2)``;
- roll: von Mises, ``exp(kappa cos(roll - roll_mean)) / (2 pi I0(kappa))`` (it is an angle; for small
  spreads kappa ~ 1 / std^2);
- flip: Bernoulli with ``P(flip) = flip_probability``.

Its negative log-likelihood (NLL, in nats) is the first cost term of the grasp optimisation. The default
parameters (``configs/grasp.yaml``, with sources) encode the practice the paper describes: grasp at 2/3 of
the needle's length from the tip, with the needle perpendicular to the jaws (Fig. 1(c)). `fit_prior`
replaces them with estimates from recorded demonstrations (``planner.grasp.demos``).

Independence is a simplification: demonstrations may correlate s with roll. The fit reports marginals
only; see the report for why (few demonstrations per user, and a diagonal prior keeps the NLP convex in
the prior term).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner.errors import InvalidInput
from planner.grasp.params import GraspParams, wrap_angle

__all__ = ["MIN_DEMONSTRATIONS", "GraspPrior", "fit_prior", "prior_nll_terms"]

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

# Fewer demonstrations than this cannot fit a spread: with n = 5 the relative standard error of a
# sample std is already ~1/sqrt(2 (n - 1)) = 35 %.
MIN_DEMONSTRATIONS = 5
# Floors on the fitted spreads, so identical demonstrations do not make a degenerate (infinitely sharp)
# prior that the NLP cannot move off: 0.01 of the arc (~0.4 mm on a 12 mm half circle), 1 deg, 0.1 mm.
MIN_S_STD = 0.01
MIN_ANGLE_STD = math.radians(1.0)
MIN_DEPTH_STD = 1e-4
# Above this concentration log I0(kappa) uses its asymptotic form (np.i0 overflows near 700).
_KAPPA_ASYMPTOTIC = 500.0


def _log_i0_scaled(kappa: float) -> float:
    """``log(I0(kappa)) - kappa``: the von Mises normaliser once ``kappa (1 - cos)`` carries the +kappa."""
    if kappa < _KAPPA_ASYMPTOTIC:
        return math.log(float(np.i0(kappa))) - kappa
    return -0.5 * math.log(2.0 * math.pi * kappa)


def prior_nll_terms(
    s: Any, roll: Any, tilt: Any, depth: Any, prior: Sequence[Any], cos: Callable[[Any], Any]
) -> Any:
    """The parameter-dependent part of the NLL (no normalising constants), for floats or CasADi symbols.

    `prior` is `GraspPrior.as_vector()`: (s_mean, s_std, roll_mean, roll_kappa, tilt_mean, tilt_std,
    depth_mean, depth_std).
    """
    s_mean, s_std, roll_mean, roll_kappa, tilt_mean, tilt_std, depth_mean, depth_std = prior
    zs = (s - s_mean) / s_std
    zt = (tilt - tilt_mean) / tilt_std
    zd = (depth - depth_mean) / depth_std
    return 0.5 * (zs * zs + zt * zt + zd * zd) + roll_kappa * (1.0 - cos(roll - roll_mean))


@dataclass(frozen=True)
class GraspPrior:
    """Independent marginals over the grasp parameters (module docstring). SI units: [-], [rad], [m].

    Attributes:
        s_mean, s_std: arc fraction from the tip.
        roll_mean [rad], roll_kappa [1/rad^2]: von Mises location and concentration of the roll.
        tilt_mean, tilt_std [rad]: deviation from perpendicular to the jaws.
        depth_mean, depth_std [m]: hinge-to-wire distance along the jaws.
        flip_probability: P(flip), in (0, 1).
    """

    s_mean: float
    s_std: float
    roll_mean: float
    roll_kappa: float
    tilt_mean: float
    tilt_std: float
    depth_mean: float
    depth_std: float
    flip_probability: float = 0.5

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating) or not math.isfinite(value):
                raise InvalidInput(f"GraspPrior.{name} = {value!r}: must be a finite number")
            object.__setattr__(self, name, float(value))
        for name in ("s_std", "roll_kappa", "tilt_std", "depth_std"):
            if getattr(self, name) <= 0.0:
                raise InvalidInput(f"GraspPrior.{name} = {getattr(self, name)!r}: must be > 0")
        if not 0.0 < self.flip_probability < 1.0:
            raise InvalidInput(f"GraspPrior.flip_probability = {self.flip_probability!r}: must be in (0, 1)")
        object.__setattr__(self, "roll_mean", wrap_angle(self.roll_mean))

    @classmethod
    def from_stds(cls, s_mean: float, s_std: float, roll_mean: float, roll_std: float, tilt_mean: float,
                  tilt_std: float, depth_mean: float, depth_std: float, flip_probability: float = 0.5) -> GraspPrior:
        """Build with the roll's spread as a standard deviation [rad]: ``kappa = 1 / roll_std^2``."""
        if not (math.isfinite(roll_std) and roll_std > 0.0):
            raise InvalidInput(f"roll_std = {roll_std!r} rad: must be finite and > 0")
        return cls(s_mean, s_std, roll_mean, 1.0 / (roll_std * roll_std), tilt_mean, tilt_std, depth_mean,
                   depth_std, flip_probability)

    @property
    def roll_std(self) -> float:
        """The small-spread equivalent standard deviation of the roll, ``1 / sqrt(kappa)`` [rad]."""
        return 1.0 / math.sqrt(self.roll_kappa)

    def as_vector(self) -> tuple[float, ...]:
        """The continuous part, in the order `prior_nll_terms` expects."""
        return (self.s_mean, self.s_std, self.roll_mean, self.roll_kappa, self.tilt_mean, self.tilt_std,
                self.depth_mean, self.depth_std)

    def mode(self, flip: bool | None = None) -> GraspParams:
        """The most likely grasp; `flip` defaults to the more likely branch (no flip on a tie)."""
        if flip is None:
            flip = self.flip_probability > 0.5
        return GraspParams(self.s_mean, self.roll_mean, self.tilt_mean, self.depth_mean, flip)

    def log_normalizer(self, flip: bool) -> float:
        """The NLL's constant for a branch: the marginals' log normalisers plus ``-log P(flip)``."""
        p = self.flip_probability if flip else 1.0 - self.flip_probability
        return (3.0 * _LOG_SQRT_2PI + math.log(self.s_std) + math.log(self.tilt_std) + math.log(self.depth_std)
                + math.log(2.0 * math.pi) + _log_i0_scaled(self.roll_kappa) - math.log(p))

    def nll(self, params: GraspParams) -> float:
        """Negative log-likelihood of a grasp [nats] (a density over s, roll, tilt, depth[m])."""
        return float(prior_nll_terms(params.s, params.roll, params.tilt, params.depth, self.as_vector(), math.cos)
                     + self.log_normalizer(params.flip))

    def sample(self, n: int, rng: np.random.Generator) -> list[GraspParams]:
        """`n` grasps drawn from the prior (for synthetic demonstrations and tests)."""
        s = rng.normal(self.s_mean, self.s_std, n)
        roll = rng.vonmises(self.roll_mean, self.roll_kappa, n)
        tilt = rng.normal(self.tilt_mean, self.tilt_std, n)
        depth = rng.normal(self.depth_mean, self.depth_std, n)
        flip = rng.random(n) < self.flip_probability
        return [GraspParams(float(a), float(b), float(c), float(d), bool(f))
                for a, b, c, d, f in zip(s, roll, tilt, depth, flip, strict=True)]


# ------------------------------------------------------------------------------------------------- fit


def _von_mises_kappa(mean_resultant: float, n: int) -> float:
    """Concentration from the mean resultant length (Best & Fisher 1981 approximation of A1^-1, with
    their small-sample correction; Fisher, *Statistical Analysis of Circular Data*, 1993, eq. 4.40-4.41)."""
    R = mean_resultant
    if R < 0.53:
        kappa = 2.0 * R + R ** 3 + 5.0 * R ** 5 / 6.0
    elif R < 0.85:
        kappa = -0.4 + 1.39 * R + 0.43 / (1.0 - R)
    else:
        kappa = 1.0 / max(R ** 3 - 4.0 * R ** 2 + 3.0 * R, 1e-300)
    if n < 15:
        kappa = max(kappa - 2.0 / (n * kappa), 0.0) if kappa < 2.0 else (n - 1) ** 3 * kappa / (n ** 3 + n)
    return kappa


def fit_prior(demonstrations: str | Path | Sequence[Any], *, jaw_length: float | None = None) -> GraspPrior:
    """Estimate a `GraspPrior` from demonstrated grasps.

    Args:
        demonstrations: a demonstrations CSV file (format: ``planner.grasp.demos``), or a sequence of
            `planner.grasp.demos.Demonstration` (grasp poses in the needle frame), or of `GraspParams`.
        jaw_length: if given [m], demonstrated depths must lie in (0, jaw_length).

    Means and standard deviations (ddof = 1) for s, tilt and depth; the circular mean and the von Mises
    concentration for roll; ``(k + 1) / (n + 2)`` (Laplace's rule, never 0 or 1) for the flip. Spreads are
    floored at `MIN_S_STD`, `MIN_ANGLE_STD` and `MIN_DEPTH_STD`.

    Raises:
        DemonstrationError: a bad file or row (names the row and the field), see `planner.grasp.demos`.
        InvalidInput: fewer than `MIN_DEMONSTRATIONS` grasps.
    """
    from planner.grasp.demos import Demonstration, demonstration_params, read_demonstrations

    items: Sequence[Any]
    items = read_demonstrations(demonstrations) if isinstance(demonstrations, str | Path) else demonstrations
    params: list[GraspParams]
    if all(isinstance(x, GraspParams) for x in items):
        params = list(items)
    elif all(isinstance(x, Demonstration) for x in items):
        params = demonstration_params(items, jaw_length=jaw_length)
    else:
        raise InvalidInput("fit_prior takes a file path, or a sequence of Demonstration or of GraspParams")
    n = len(params)
    if n < MIN_DEMONSTRATIONS:
        raise InvalidInput(f"fit_prior needs at least {MIN_DEMONSTRATIONS} demonstrations, got {n}")

    theta = np.array([p.as_vector() for p in params])
    flips = sum(p.flip for p in params)
    s, roll, tilt, depth = theta.T
    C, S = float(np.mean(np.cos(roll))), float(np.mean(np.sin(roll)))
    roll_mean = math.atan2(S, C)
    kappa = _von_mises_kappa(math.hypot(C, S), n)
    kappa = min(max(kappa, 1e-6), 1.0 / MIN_ANGLE_STD ** 2)
    return GraspPrior(
        s_mean=float(np.mean(s)), s_std=max(float(np.std(s, ddof=1)), MIN_S_STD),
        roll_mean=roll_mean, roll_kappa=kappa,
        tilt_mean=float(np.mean(tilt)), tilt_std=max(float(np.std(tilt, ddof=1)), MIN_ANGLE_STD),
        depth_mean=float(np.mean(depth)), depth_std=max(float(np.std(depth, ddof=1)), MIN_DEPTH_STD),
        flip_probability=(flips + 1.0) / (n + 2.0),
    )
