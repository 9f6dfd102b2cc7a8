"""GraspPlanner end to end: plans are consistent and feasible, never worse than a brute-force grid, the
fallbacks work, and unreachable needles raise the typed error naming the blocking limit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planner.errors import InvalidInput, Unreachable
from planner.frames import inverse, so3_log
from planner.grasp.config import GraspPlannerConfig, GridSpec
from planner.grasp.errors import GraspUnreachable
from planner.grasp.fallback import GraspQuery, evaluate_candidates, grid_points
from planner.grasp.params import NeedleGeometry
from planner.grasp.plan import GraspPlan, GraspPlanner, PlanSolver, PlanStatus
from planner.grasp.scenarios import NeedleScenario, random_reachable_needle

NEEDLE = NeedleGeometry(0.012)


@pytest.fixture(scope="module")
def planner() -> GraspPlanner:
    return GraspPlanner()


def scenarios(planner: GraspPlanner, n: int, seed: int) -> list[NeedleScenario]:
    c = planner.config
    rng = np.random.default_rng(seed)
    return [random_reachable_needle(planner.psm, rng, NEEDLE, planner.s_range(NEEDLE), c.bounds.tilt_max,
                                    (c.bounds.depth_min, c.bounds.depth_max), c.pregrasp_backoff) for _ in range(n)]


def assert_plan_is_feasible(planner: GraspPlanner, plan: GraspPlan, T_rc_needle: np.ndarray,
                            q_current: np.ndarray) -> None:
    psm, c = planner.psm, planner.config
    for q, T in ((plan.q, plan.T_rc_grasp), (plan.q_pregrasp, plan.T_rc_pregrasp)):
        T_fk = psm.fk(q)
        assert np.linalg.norm(T_fk[:3, 3] - T[:3, 3]) < 1e-6
        assert np.linalg.norm(so3_log(T[:3, :3] @ T_fk[:3, :3].T)) < 1e-6
        psm.check_joint_limits(q, "test", cartesian=True)
    np.testing.assert_allclose(plan.T_rc_pregrasp[:3, :3], plan.T_rc_grasp[:3, :3], atol=0)
    backed_off = plan.T_rc_grasp[:3, 3] - c.pregrasp_backoff * plan.T_rc_grasp[:3, 2]
    np.testing.assert_allclose(plan.T_rc_pregrasp[:3, 3], backed_off, atol=1e-15)
    np.testing.assert_allclose(inverse(T_rc_needle) @ plan.T_rc_grasp, plan.T_needle_grasp, atol=1e-12)
    lo, hi = planner.s_range(NEEDLE)
    assert lo - 1e-12 <= plan.params.s <= hi + 1e-12
    assert abs(plan.params.tilt) <= c.bounds.tilt_max + 1e-12
    assert c.bounds.depth_min - 1e-15 <= plan.params.depth <= c.bounds.depth_max + 1e-15
    assert -math.pi < plan.params.roll <= math.pi
    p = planner.params_vector(T_rc_needle, NEEDLE, plan.params.flip, q_current)
    terms = planner.problem.cost_terms(plan.params.as_vector(), plan.q, p)
    np.testing.assert_allclose([plan.costs.prior_nll, plan.costs.joint_margin, plan.costs.distance,
                                plan.costs.manipulability], terms, rtol=1e-9, atol=1e-12)
    assert plan.costs.total == pytest.approx(float(terms @ np.asarray(c.weights.as_vector())), abs=1e-12)
    assert plan.costs.prior_nll == pytest.approx(planner.prior.nll(plan.params), abs=1e-9)


def test_plans_on_random_needles_are_feasible(planner: GraspPlanner) -> None:
    for s in scenarios(planner, 20, seed=10):
        plan = planner.plan(s.T_rc_needle, NEEDLE)
        assert plan.solver is PlanSolver.NLP, plan.fallback_reason
        assert plan.status is PlanStatus.OPTIMAL
        assert plan.fallback_reason is None
        assert plan.iterations > 0
        assert plan.nlp_starts >= 1
        assert_plan_is_feasible(planner, plan, s.T_rc_needle, planner.psm.q_home)


# ------------------------------------------------------------------------------ agreement with a grid


def grid_best_and_resolution(planner: GraspPlanner, s: NeedleScenario, spec: GridSpec) -> tuple[float, float]:
    """The brute-force optimum over `spec` and the grid's resolution in cost: the largest cost change
    from the best grid point to a feasible neighbour one step away along any parameter."""
    c = planner.config
    grid = grid_points(spec, planner.s_range(NEEDLE), planner.prior, c.bounds)
    query = GraspQuery(planner.problem, planner.ik, s.T_rc_needle, NEEDLE, planner.psm.q_home, planner.prior,
                       c.weights)
    cands = evaluate_candidates(query, grid.theta, grid.flip, explain=False)
    best = cands.best()
    assert best is not None, "the scenario's true grasp is feasible, so some grid point should be"
    total = cands.total.reshape(grid.shape)
    idx = np.unravel_index(best, grid.shape)
    spread = 0.0
    for axis in range(1, 5):
        for step in (-1, 1):
            j = list(idx)
            j[axis] += step
            if axis == 2:
                j[axis] %= grid.shape[axis]  # roll wraps round
            if not 0 <= j[axis] < grid.shape[axis]:
                continue
            v = total[tuple(j)]
            if np.isfinite(v):
                spread = max(spread, abs(v - total[idx]))
    return float(cands.total[best]), spread


def _agreement(planner: GraspPlanner, n: int, seed: int, spec: GridSpec) -> list[float]:
    gaps = []
    for s in scenarios(planner, n, seed):
        plan = planner.plan(s.T_rc_needle, NEEDLE)
        best, resolution = grid_best_and_resolution(planner, s, spec)
        assert plan.costs.total <= best + resolution + 1e-9, (plan.params, best, resolution)
        gaps.append(plan.costs.total - best)
    return gaps


def test_never_worse_than_a_brute_force_grid(planner: GraspPlanner) -> None:
    """Both flips x 7 s x 36 rolls (10 deg) x 3 tilts x 3 depths = 4536 grasps by analytic IK."""
    gaps = _agreement(planner, 5, seed=20, spec=GridSpec(7, 36, 3, 3))
    assert max(gaps) <= 1e-9  # in practice the NLP is strictly better than every grid point


@pytest.mark.slow
def test_never_worse_than_a_fine_brute_force_grid(planner: GraspPlanner) -> None:
    """60 needles against both flips x 11 s x 72 rolls (5 deg) x 5 tilts x 5 depths = 39600 grasps."""
    gaps = _agreement(planner, 60, seed=21, spec=GridSpec(11, 72, 5, 5))
    assert max(gaps) <= 1e-9


# -------------------------------------------------------------------------------------------- fallbacks


def test_fallback_grid_when_the_nlp_fails(planner: GraspPlanner) -> None:
    """With one iteration the NLP cannot converge: the plan is the best fallback-grid grasp by analytic IK."""
    c = planner.config
    crippled = GraspPlanner(planner.psm, dataclasses.replace(c, solver=dataclasses.replace(c.solver, max_iterations=1)))
    s = scenarios(planner, 1, seed=30)[0]
    plan = crippled.plan(s.T_rc_needle, NEEDLE)
    assert plan.solver is PlanSolver.GRID_ANALYTIC
    assert plan.status is PlanStatus.FEASIBLE
    assert plan.fallback_reason is not None
    assert "NLP" in plan.fallback_reason
    assert plan.grid_evaluations >= c.fallback_grid.size
    assert_plan_is_feasible(crippled, plan, s.T_rc_needle, crippled.psm.q_home)
    grid = grid_points(c.fallback_grid, planner.s_range(NEEDLE), planner.prior, c.bounds)
    query = GraspQuery(planner.problem, planner.ik, s.T_rc_needle, NEEDLE, planner.psm.q_home, planner.prior,
                       c.weights)
    cands = evaluate_candidates(query, grid.theta, grid.flip)
    assert plan.costs.total == pytest.approx(float(np.min(cands.total)), abs=1e-9)
    # ... and the NLP, when it may run, does at least as well.
    assert planner.plan(s.T_rc_needle, NEEDLE).costs.total <= plan.costs.total + 1e-9


def test_dls_fallback_when_there_is_no_closed_form(planner: GraspPlanner) -> None:
    """A tool without the closed form (simulated by switching it off): seeds and fallback go through DLS."""
    c = planner.config
    cfg = dataclasses.replace(c, solver=dataclasses.replace(c.solver, max_iterations=1),
                              fallback_grid=GridSpec(3, 6, 1, 1), dls_candidates=36)
    P = GraspPlanner(planner.psm, cfg)
    P.ik.analytic_available = False
    s = scenarios(planner, 1, seed=31)[0]
    q_current = s.q_true + 0.05  # DLS needs a seed near the grasps (it converges from within ~0.2 rad)
    plan = P.plan(s.T_rc_needle, NEEDLE, q_current=q_current)
    assert plan.solver is PlanSolver.GRID_DLS
    assert plan.status is PlanStatus.FEASIBLE
    assert_plan_is_feasible(P, plan, s.T_rc_needle, q_current)


# ------------------------------------------------------------------------------------------ unreachable


def _needle_at(position: list[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = position
    return T


@pytest.mark.parametrize(("position", "blocking", "universal"), [
    ([0.0, 0.0, -0.40], "joint insertion upper", True),  # 400 mm below the RCM: beyond the 240 mm of insertion
    # 30 mm below the RCM: most grasps leave the shaft end short of 45 mm past the RCM; those that point
    # the jaws back up (wrist point lower) need more wrist yaw than the 80 deg there is.
    ([0.0, 0.0, -0.03], "rcm min_insertion", False),
    ([0.10, 0.0, 0.05], "joint outer_yaw upper", True),  # beside and above the RCM: yaw ~ 107 deg > 91 deg
])
def test_unreachable_needle_raises_naming_the_limit(planner: GraspPlanner, position: list[float], blocking: str,
                                                    universal: bool) -> None:
    with pytest.raises(GraspUnreachable) as info:
        planner.plan(_needle_at(position), NEEDLE)
    e = info.value
    assert isinstance(e, Unreachable)
    assert e.blocking == blocking
    assert e.n_candidates == planner.config.fallback_grid.size
    assert max(e.counts.values()) == e.counts[blocking]
    assert (blocking in e.blocks_every_candidate) == universal
    assert (e.counts[blocking] == e.n_candidates) == universal
    assert blocking in str(e)
    assert "no feasible grasp" in str(e)


# ---------------------------------------------------------------------------------------------- inputs


def test_bad_inputs_are_refused(planner: GraspPlanner) -> None:
    T = _needle_at([0.0, 0.0, -0.15])
    with pytest.raises(InvalidInput, match="T_rc_needle"):
        planner.plan(np.eye(3), NEEDLE)
    with pytest.raises(InvalidInput, match="NeedleGeometry"):
        planner.plan(T, 0.012)  # type: ignore[arg-type]
    with pytest.raises(InvalidInput, match="q_current"):
        planner.plan(T, NEEDLE, q_current=np.zeros(5))
    with pytest.raises(InvalidInput, match="no graspable wire"):
        planner.plan(T, NeedleGeometry(0.003))  # a 9.4 mm needle: the keep-outs cover it
    with pytest.raises(InvalidInput, match="compiled"):
        planner.with_weights(dataclasses.replace(planner.config.weights, joint_margin_band=0.2))


def test_config_file_round_trip_builds_the_same_planner() -> None:
    assert GraspPlannerConfig.default() == GraspPlanner().config


def test_from_config_fits_the_prior_from_demonstrations_and_plans_log_as_json() -> None:
    import json

    from planner.grasp.prior import fit_prior
    from planner.psm_params import CONFIG_DIR

    demos = CONFIG_DIR / "grasp_demos_example.csv"
    P = GraspPlanner.from_config(demonstrations=demos)
    assert P.prior == fit_prior(demos, jaw_length=P.psm.params.jaw.length)
    assert P.prior != P.config.prior
    s = scenarios(P, 1, seed=40)[0]
    plan = P.plan(s.T_rc_needle, NEEDLE)
    doc = json.loads(json.dumps(plan.as_dict()))
    assert doc["solver"] == "nlp"
    np.testing.assert_allclose(doc["q"], plan.q, atol=0)
    assert doc["costs"]["total"] == plan.costs.total
