"""The teleoperation prior: its NLL against scipy's densities, and fit_prior on synthetic demonstrations."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from planner.errors import InvalidInput
from planner.grasp.config import GraspPlannerConfig
from planner.grasp.demos import record_events
from planner.grasp.params import GraspParams, NeedleGeometry, T_needle_tip
from planner.grasp.prior import MIN_DEMONSTRATIONS, GraspPrior, fit_prior

# A prior unlike the default, so a fit that returned the default would fail.
TRUE = GraspPrior.from_stds(s_mean=0.58, s_std=0.04, roll_mean=0.7, roll_std=0.3, tilt_mean=0.05, tilt_std=0.04,
                            depth_mean=0.0055, depth_std=0.0008, flip_probability=0.3)


def test_default_prior_is_the_papers_practice() -> None:
    """Fig. 1(c): grasp at 2/3 of the length from the tip, the needle perpendicular to the jaws."""
    prior = GraspPlannerConfig.default().prior
    assert prior.s_mean == pytest.approx(2.0 / 3.0, abs=1e-12)
    assert prior.tilt_mean == 0.0
    mode = prior.mode()
    assert mode.s == prior.s_mean
    assert mode.tilt == 0.0
    assert mode.jaw_plane_angle == pytest.approx(0.5 * math.pi)  # jaws normal to the needle plane


def test_nll_is_the_product_of_the_marginals() -> None:
    rng = np.random.default_rng(0)
    for g in TRUE.sample(50, rng):
        want = -(stats.norm.logpdf(g.s, TRUE.s_mean, TRUE.s_std)
                 + stats.vonmises.logpdf(g.roll, TRUE.roll_kappa, loc=TRUE.roll_mean)
                 + stats.norm.logpdf(g.tilt, TRUE.tilt_mean, TRUE.tilt_std)
                 + stats.norm.logpdf(g.depth, TRUE.depth_mean, TRUE.depth_std)
                 + math.log(TRUE.flip_probability if g.flip else 1.0 - TRUE.flip_probability))
        assert TRUE.nll(g) == pytest.approx(want, rel=1e-12, abs=1e-9)
    # The roll is periodic; the mode is the minimum.
    g = TRUE.mode(False)
    assert TRUE.nll(GraspParams(g.s, g.roll + 2 * math.pi, g.tilt, g.depth)) == pytest.approx(TRUE.nll(g), abs=1e-12)
    assert TRUE.nll(g) < TRUE.nll(GraspParams(g.s + 0.01, g.roll, g.tilt, g.depth))


def _check_recovered(fit: GraspPrior, n: int) -> None:
    """Within 4 standard errors of the truth (means: std/sqrt(n); stds: std/sqrt(2n))."""
    for name, std in (("s", TRUE.s_std), ("tilt", TRUE.tilt_std), ("depth", TRUE.depth_std)):
        assert getattr(fit, f"{name}_mean") == pytest.approx(getattr(TRUE, f"{name}_mean"), abs=4 * std / math.sqrt(n))
        assert getattr(fit, f"{name}_std") == pytest.approx(std, abs=4 * std / math.sqrt(2 * n))
    assert fit.roll_mean == pytest.approx(TRUE.roll_mean, abs=4 * TRUE.roll_std / math.sqrt(n))
    assert fit.roll_kappa == pytest.approx(TRUE.roll_kappa, rel=4 / math.sqrt(n) * 1.5)
    p = TRUE.flip_probability
    assert fit.flip_probability == pytest.approx(p, abs=4 * math.sqrt(p * (1 - p) / n))


def test_fit_prior_recovers_synthetic_parameters() -> None:
    n = 4000
    fit = fit_prior(TRUE.sample(n, np.random.default_rng(1)))
    _check_recovered(fit, n)


def test_fit_prior_recovers_them_through_recorded_grasp_poses(tmp_path: Path) -> None:
    """End to end: grasps -> (T_rc_needle, T_rc_tip) events at random needle poses -> CSV -> fit."""
    rng = np.random.default_rng(2)
    needle = NeedleGeometry(0.012, math.pi, -math.radians(20.0))
    n = 1500
    events = []
    for g in TRUE.sample(n, rng):
        a, b = rng.uniform(-math.pi, math.pi, 2)
        Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        Rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
        T_rc_needle = np.eye(4)
        T_rc_needle[:3, :3] = Rz @ Rx
        T_rc_needle[:3, 3] = rng.uniform([-0.03, -0.03, -0.17], [0.03, 0.03, -0.13])
        events.append((T_rc_needle, T_rc_needle @ T_needle_tip(g, needle)))
    path = tmp_path / "demos.csv"
    record_events(path, events, needle)
    _check_recovered(fit_prior(path, jaw_length=0.010), n)


def test_fit_prior_needs_enough_demonstrations_and_floors_spreads() -> None:
    with pytest.raises(InvalidInput, match=f"at least {MIN_DEMONSTRATIONS}"):
        fit_prior(TRUE.sample(MIN_DEMONSTRATIONS - 1, np.random.default_rng(3)))
    same = [GraspParams(0.6, 0.2, 0.0, 0.006)] * 10
    fit = fit_prior(same)
    assert fit.s_mean == pytest.approx(0.6)
    assert fit.s_std > 0
    assert fit.depth_std > 0
    assert fit.tilt_std > 0
    assert fit.flip_probability == pytest.approx(1 / 12)  # Laplace's rule: (0 + 1) / (10 + 2)
    with pytest.raises(InvalidInput, match="sequence"):
        fit_prior([1, 2, 3, 4, 5])


def test_prior_validation() -> None:
    with pytest.raises(InvalidInput, match="s_std"):
        GraspPrior(0.6, 0.0, 0.0, 1.0, 0.0, 0.1, 0.006, 0.001)
    with pytest.raises(InvalidInput, match="flip_probability"):
        GraspPrior(0.6, 0.1, 0.0, 1.0, 0.0, 0.1, 0.006, 0.001, 1.0)


@pytest.mark.parametrize("kappa", [0.3, 1.5, 3.65, 11.0, 50.0])
def test_roll_concentration_fit_in_every_regime(kappa: float) -> None:
    """The three branches of the Best-Fisher approximation (mean resultant length below 0.53, to 0.85,
    above): 20000 von Mises rolls give kappa back to 5 % plus 4 standard errors of the small-kappa regime
    (there kappa ~ 2 R and R has a standard error of 1 / sqrt(2 n))."""
    rng = np.random.default_rng(int(kappa * 100))
    n = 20000
    rolls = rng.vonmises(-2.0, kappa, n)
    params = [GraspParams(0.6, float(r), 0.0, 0.006) for r in rolls]
    fit = fit_prior(params)
    assert fit.roll_kappa == pytest.approx(kappa, abs=0.05 * kappa + 4 * 2 / math.sqrt(2 * n))
    assert fit.roll_mean == pytest.approx(-2.0, abs=4.0 / math.sqrt(n * kappa) + 0.01)
