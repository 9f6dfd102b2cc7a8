"""The grasp NLP: cost terms against independent formulas, the mode as the optimum, optima on a joint
limit with the KKT conditions checked twice (solver multipliers; finite differences on the reduced
problem), and the keep-out arcs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planner.frames import inverse
from planner.grasp.config import NeedleEnd
from planner.grasp.nlp import NLPSolution
from planner.grasp.params import GraspParams, NeedleGeometry, T_needle_tip
from planner.grasp.plan import GraspPlanner, PlanSolver, PlanStatus
from planner.grasp.prior import GraspPrior
from planner.grasp.problem import N_COST_X, N_THETA, X_SCALE
from planner.ik import analytic_ik
from planner.kinematics import PSM

NEEDLE = NeedleGeometry(0.012)


@pytest.fixture(scope="module")
def planner() -> GraspPlanner:
    return GraspPlanner()


@pytest.fixture(scope="module")
def no_margin(planner: GraspPlanner) -> GraspPlanner:
    """The same NLP without the joint-margin term, so an optimum can sit exactly on a limit."""
    return planner.with_weights(dataclasses.replace(planner.config.weights, joint_margin=0.0))


def needle_for(psm: PSM, q: np.ndarray, params: GraspParams) -> np.ndarray:
    """The needle pose at which grasp `params` puts the tool tip at fk(q)."""
    return psm.fk(q) @ inverse(T_needle_tip(params, NEEDLE))


# ------------------------------------------------------------------------------------------ cost terms


def test_cost_terms_match_independent_formulas(planner: GraspPlanner) -> None:
    psm, w = planner.psm, planner.config.weights
    lo, hi = psm.cartesian_lower, psm.upper
    band = w.joint_margin_band * (hi - lo)
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.uniform(lo, hi)
        qc = rng.uniform(lo, hi)
        g = GraspParams(rng.uniform(0.2, 0.8), rng.uniform(-3, 3), rng.uniform(-0.2, 0.2), rng.uniform(0.003, 0.009),
                        bool(rng.integers(2)))
        p = planner.params_vector(np.eye(4), NEEDLE, g.flip, qc)
        nll, margin, dist, deficit = planner.problem.cost_terms(g.as_vector(), q, p)
        assert nll == pytest.approx(planner.prior.nll(g), rel=1e-12, abs=1e-12)
        want_margin = np.sum((np.maximum(0, band - (q - lo)) ** 2 + np.maximum(0, band - (hi - q)) ** 2) / band ** 2)
        assert margin == pytest.approx(want_margin, rel=1e-12, abs=1e-15)
        assert dist == pytest.approx(np.sum(((q - qc) / (hi - lo)) ** 2), rel=1e-12)
        # Wrist manipulability from the numpy geometric Jacobian: |det| of the wrist's angular columns.
        m = abs(np.linalg.det(psm.jacobian(q)[3:, 3:]))
        assert planner.problem.manipulability(q) == pytest.approx(m, rel=1e-10)
        assert m == pytest.approx(math.cos(q[4]), rel=1e-10)  # = cos(wrist pitch) for this tool
        m0 = w.manipulability_threshold
        assert deficit == pytest.approx((max(0.0, m0 - m) / m0) ** 2, abs=1e-12)


# --------------------------------------------------------------------------------- the mode is optimal


def test_reachable_mode_is_the_optimum(planner: GraspPlanner) -> None:
    """Mode reachable well inside every limit, current joints at its IK: the optimum is the mode."""
    psm = planner.psm
    rng = np.random.default_rng(1)
    for k in range(6):
        q_star = rng.uniform([-0.5, -0.4, 0.10, -2.0, -0.7, -0.7], [0.5, 0.4, 0.18, 2.0, 0.7, 0.7])
        mode = planner.prior.mode(flip=bool(k % 2))
        T_rc_needle = needle_for(psm, q_star, mode)
        plan = planner.plan(T_rc_needle, NEEDLE, q_current=q_star)
        assert plan.solver is PlanSolver.NLP
        assert plan.status is PlanStatus.OPTIMAL
        assert plan.params.flip == mode.flip
        np.testing.assert_allclose(plan.params.as_vector(), mode.as_vector(), atol=1e-7)
        np.testing.assert_allclose(plan.q, q_star, atol=1e-7)
        assert plan.costs.total == pytest.approx(planner.prior.nll(mode), abs=1e-9)
        assert plan.costs.joint_margin == 0.0
        assert plan.costs.manipulability == 0.0


def test_optimum_moves_from_the_mode_only_as_far_as_the_other_terms_ask(planner: GraspPlanner) -> None:
    """From home instead, the distance term pulls a little: the optimum is cheaper than the mode, but
    its prior NLL is only slightly above the mode's."""
    psm = planner.psm
    q_star = np.array([0.3, -0.2, 0.15, 1.0, 0.5, -0.4])
    mode = planner.prior.mode(False)
    T_rc_needle = needle_for(psm, q_star, mode)
    plan = planner.plan(T_rc_needle, NEEDLE)
    _, at_mode = planner.evaluate(T_rc_needle, NEEDLE, mode)
    assert plan.costs.total <= at_mode.total + 1e-9
    assert plan.costs.prior_nll - planner.prior.nll(mode) < at_mode.distance * planner.config.weights.distance


# ------------------------------------------------------------------------------- optimum on a limit


def _unlimited(psm: PSM) -> PSM:
    p = psm.params
    joints = tuple(dataclasses.replace(j, lower=-1e6, upper=1e6) for j in p.joints)
    return PSM(dataclasses.replace(p, joints=joints, safety=dataclasses.replace(p.safety, min_insertion=-1e6)))


def best_solution(P: GraspPlanner, T_rc_needle: np.ndarray, q_current: np.ndarray) -> tuple[NLPSolution, np.ndarray]:
    """The cheapest converged NLP start of the unflipped branch."""
    sols, p, _ = P.solve_branch(T_rc_needle, NEEDLE, False, q_current)
    ok = [s for s in sols if s.success]
    assert ok, [s.status for s in sols]
    return min(ok, key=lambda s: s.f), p


def reduced_kkt(planner: GraspPlanner, sol: NLPSolution, p: np.ndarray, T_rc_needle: np.ndarray, flip: bool
                ) -> tuple[list[int], np.ndarray, np.ndarray, float]:
    """Independent check: eliminate q and q_pre by closed-form IK without limits, so the problem is
    min F(theta) s.t. c_j(theta) >= 0 for the active bounds; finite differences give grad F and grad c_j,
    and KKT needs grad F = sum mu_j grad c_j with mu_j >= 0.

    Returns (active indices, mu from finite differences, mu from the solver in the same units, relative
    residual of the stationarity fit)."""
    psm_u = _unlimited(planner.psm)
    bounds = planner.variable_bounds(NEEDLE)
    tol = 1e-8 * X_SCALE
    lower = np.flatnonzero(np.abs(sol.x - bounds.lower) < tol)
    upper = np.flatnonzero(np.abs(sol.x - bounds.upper) < tol)
    q_ref, qp_ref = sol.x[N_THETA:N_COST_X], sol.x[N_COST_X:]
    backoff = planner.config.pregrasp_backoff
    w = np.asarray(planner.config.weights.as_vector())

    def x_of(theta: np.ndarray) -> np.ndarray:
        T = T_rc_needle @ T_needle_tip(GraspParams.from_vector(theta, flip), NEEDLE)
        T_pre = T.copy()
        T_pre[:3, 3] -= backoff * T[:3, 2]
        return np.r_[theta, analytic_ik(psm_u, T, q_ref=q_ref), analytic_ik(psm_u, T_pre, q_ref=qp_ref)]

    def F(theta: np.ndarray) -> float:
        x = x_of(theta)
        return float(planner.problem.cost_terms(x[:N_THETA], x[N_THETA:N_COST_X], p) @ w)

    theta0 = sol.x[:N_THETA]
    h = np.array([1e-6, 1e-6, 1e-6, 1e-8])  # s, roll, tilt [rad], depth [m]
    E = np.eye(N_THETA)
    grad_F = np.array([(F(theta0 + h[i] * E[i]) - F(theta0 - h[i] * E[i])) / (2 * h[i]) for i in range(N_THETA)])
    dx = np.array([(x_of(theta0 + h[i] * E[i]) - x_of(theta0 - h[i] * E[i])) / (2 * h[i]) for i in range(N_THETA)]).T
    active = [*lower.tolist(), *upper.tolist()]
    sign = np.r_[np.ones(lower.size), -np.ones(upper.size)]  # c = x - lo, or c = hi - x
    A = (dx[active] * sign[:, None]).T  # columns: grad c_j
    mu, *_ = np.linalg.lstsq(A, grad_F, rcond=None) if active else (np.zeros(0),)
    resid = float(np.abs(A @ mu - grad_F).max() / np.abs(grad_F).max()) if active else float(np.abs(grad_F).max())
    mu_solver = -sign * sol.lam_x[active] / X_SCALE[active]
    return active, mu, mu_solver, resid


@pytest.mark.parametrize("weights", ["no_margin", "default"])
def test_mode_beyond_insertion_limit_optimum_on_limit_and_kkt(planner: GraspPlanner, no_margin: GraspPlanner,
                                                              weights: str) -> None:
    """The mode needs 250 mm of insertion (the limit is 240 mm): the optimum lies exactly on the insertion
    limit, with or without the margin term (the prior's pull there, ~2e4 nats/m, dwarfs the margin's
    2 w / band ~ 1e2 nats/m), and the KKT conditions hold."""
    P = no_margin if weights == "no_margin" else planner
    psm = P.psm
    q_star = np.array([0.2, -0.15, 0.25, 0.4, 0.3, 0.3])
    T_rc_needle = needle_for(psm, q_star, P.prior.mode(False))
    q_current = np.clip(q_star, psm.cartesian_lower, psm.upper)
    sol, p = best_solution(P, T_rc_needle, q_current)
    # (1) the solver's own KKT: Lagrangian gradient, multiplier signs.
    assert P.nlp.kkt_residual(sol, p) < 1e-6
    active, mu_fd, mu_solver, resid = reduced_kkt(P, sol, p, T_rc_needle, False)
    insertion = N_THETA + psm.insertion_index
    assert sol.x[insertion] == pytest.approx(psm.upper[psm.insertion_index], abs=1e-9)
    assert insertion in active
    # (2) independent: stationarity on the reduced problem, with the same multipliers, all >= 0.
    assert resid < 1e-5
    np.testing.assert_allclose(mu_fd, mu_solver, rtol=1e-4, atol=1e-6)
    assert (mu_solver >= -1e-9).all()
    plan = P.plan(T_rc_needle, NEEDLE, q_current=q_current)
    assert plan.solver is PlanSolver.NLP
    assert plan.q[psm.insertion_index] == pytest.approx(psm.upper[psm.insertion_index], abs=1e-9)
    assert plan.q[psm.insertion_index] <= psm.upper[psm.insertion_index]


def test_mode_beyond_wrist_limit_optimum_on_limit_and_kkt(no_margin: GraspPlanner) -> None:
    """The mode needs -1.55 rad of wrist pitch (limit -1.396). Backing off along -z_tip swings the
    shaft away from the jaws and bends the wrist further, so the *pre-grasp's* wrist pitch is the one
    that lands on the limit."""
    P = no_margin
    psm = P.psm
    q_star = np.array([0.2, -0.15, 0.15, 0.4, -1.55, 0.3])
    T_rc_needle = needle_for(psm, q_star, P.prior.mode(False))
    q_current = np.clip(q_star, psm.cartesian_lower, psm.upper)
    sol, p = best_solution(P, T_rc_needle, q_current)
    wrist_pitch_pre = N_COST_X + 4
    assert sol.x[wrist_pitch_pre] == pytest.approx(psm.lower[4], abs=1e-9)
    assert sol.x[N_THETA + 4] > psm.lower[4]  # the grasp itself keeps a little room
    assert P.nlp.kkt_residual(sol, p) < 1e-6
    active, mu_fd, mu_solver, resid = reduced_kkt(P, sol, p, T_rc_needle, False)
    assert wrist_pitch_pre in active
    assert resid < 1e-5
    np.testing.assert_allclose(mu_fd, mu_solver, rtol=1e-4, atol=1e-6)
    assert (mu_solver > 0).all()


# ------------------------------------------------------------------------------------------- keep-out


@pytest.mark.parametrize(("s_mean", "end"), [(0.95, NeedleEnd.TAIL), (0.03, NeedleEnd.TIP)])
def test_keep_out_arcs_are_respected(planner: GraspPlanner, s_mean: float, end: NeedleEnd) -> None:
    """A prior that wants the assistant's grasper (or the point): the optimum stops at the keep-out arc
    plus half a jaw width, and the jaws' footprint on the wire does not overlap the arc."""
    prior = dataclasses.replace(planner.prior, s_mean=s_mean)
    P = planner.with_prior(prior)
    psm = P.psm
    q_star = np.array([0.1, -0.1, 0.14, 0.3, 0.2, -0.1])
    T_rc_needle = needle_for(psm, q_star, GraspParams(s_mean, 0.0, 0.0, 0.006))
    plan = P.plan(T_rc_needle, NEEDLE, q_current=q_star)
    c = P.config
    s_lo, s_hi = P.s_range(NEEDLE)
    L = NEEDLE.length
    if end is NeedleEnd.TAIL:
        assert plan.params.s == pytest.approx(s_hi, abs=1e-9)
        wire_to_tail = (1.0 - plan.params.s) * L - c.jaw_half_width
        assert wire_to_tail >= c.keep_out_length(NeedleEnd.TAIL) - 1e-12
    else:
        assert plan.params.s == pytest.approx(s_lo, abs=1e-9)
        assert plan.params.s * L - c.jaw_half_width >= c.keep_out_length(NeedleEnd.TIP) - 1e-12


def test_prior_from_demonstrations_moves_the_optimum(planner: GraspPlanner) -> None:
    """with_prior shares the compiled NLP; a prior centred elsewhere gives its own mode as the optimum."""
    other = GraspPrior.from_stds(0.45, 0.05, 0.6, 0.5, 0.05, 0.08, 0.005, 0.0015, 0.5)
    P = planner.with_prior(other)
    assert P.nlp is planner.nlp
    q_star = np.array([-0.2, 0.1, 0.16, -0.5, 0.3, 0.2])
    T_rc_needle = needle_for(P.psm, q_star, other.mode(False))
    plan = P.plan(T_rc_needle, NEEDLE, q_current=q_star)
    np.testing.assert_allclose(plan.params.as_vector(), other.mode(False).as_vector(), atol=1e-7)
