"""`GraspPlanner`: choose the grasp of the needle, and the typed `GraspPlan` it returns.

Inputs (the servo adapts the estimator's output to them; planner never imports estimation):
- ``T_rc_needle`` (4x4): the needle pose in the RCM frame (needle frame as in `planner.grasp.params`);
- ``needle``: a `NeedleGeometry` (radius [m], arc angle [rad], tail-end angle [rad]); from an
  ``estimation.needle.NeedleModel`` m: ``NeedleGeometry(m.radius, m.arc_span, m.end_angles[0])``;
- ``q_current`` (6,): the measured joints (the distance term prefers a short move from there).

How a plan is made:
1. For each flip branch, warm-start the NLP from the analytic IK of the prior's mode (seeded with
   ``q_current``, which picks the roll alias). If the mode has no IK solution, seed from a small scan
   round the prior (``seed_grid``): its cheapest feasible point, and up to ``seed_starts - 1`` more whose
   rolls differ by ``seed_roll_separation`` (the feasible rolls then form an interval that excludes the
   mode, with a local optimum at each end). If no scan point has an IK solution either, start from the
   mode with the joints where DLS IK toward it stops (inside the limits: an infeasible start that IPOPT
   can recover from).
2. Solve the NLP (`planner.grasp.nlp`) from each start; keep a solution only if the solver converged, the numpy
   FK of its q matches the grasp pose (``solver.pose_tolerance_*``), q is within the joint and RCM limits
   and the pre-grasp has an IK solution. The cheapest kept solution is the plan (``solver = nlp``).
3. Otherwise fall back (`planner.grasp.fallback`): the best feasible grasp of the coarse grid by analytic
   IK (``grid+analytic``), else by DLS IK (``grid+dls``), else raise `GraspUnreachable`, which names the
   limit that blocks most grasps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from enum import StrEnum
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.checks import as_transform, as_vector, readonly_array
from planner.errors import InvalidInput, Unreachable
from planner.frames import so3_log
from planner.grasp.config import DEFAULT_GRASP_CONFIG, CostWeights, GraspPlannerConfig, NeedleEnd, load_grasp_config
from planner.grasp.fallback import GraspIK, GraspQuery, IKMethod, evaluate_candidates, fallback_plan, grid_points
from planner.grasp.nlp import GraspNLP, NLPSolution
from planner.grasp.params import GraspParams, NeedleGeometry, T_needle_tip, T_rc_pregrasp, wrap_angle
from planner.grasp.prior import GraspPrior, fit_prior
from planner.grasp.problem import N_COST_X, N_THETA, GraspProblem, VariableBounds
from planner.ik import analytic_ik, dls_ik
from planner.kinematics import PSM

__all__ = ["GraspCosts", "GraspPlan", "GraspPlanner", "PlanSolver", "PlanStatus"]

# Iteration cap of the DLS IK that makes the last-resort warm start: it only has to get near the limits
# the mode needs (DLS converges in ~4 iterations from 0.2 rad, README bench), not to converge.
_DLS_SEED_ITERATIONS = 30


class PlanStatus(StrEnum):
    OPTIMAL = "optimal"  # a local optimum of the NLP that passed every check
    FEASIBLE = "feasible"  # the fallback: the best feasible grid grasp, not optimised further


class PlanSolver(StrEnum):
    NLP = "nlp"
    GRID_ANALYTIC = "grid+analytic"
    GRID_DLS = "grid+dls"


@dataclass(frozen=True)
class GraspCosts:
    """The cost terms of a plan, unweighted, and the weighted total that was minimised.

    Attributes:
        prior_nll: prior negative log-likelihood of the grasp [nats].
        joint_margin: joint-limit margin term [-] (0 well inside the limits, 1 per joint at a limit).
        distance: squared range-normalised joint distance from ``q_current`` [-].
        manipulability: wrist-manipulability deficit [-] (0 above the threshold, 1 at a singular wrist).
        total: ``weights . (prior_nll, joint_margin, distance, manipulability)``.
    """

    prior_nll: float
    joint_margin: float
    distance: float
    manipulability: float
    total: float

    @classmethod
    def from_terms(cls, terms: ArrayLike, weights: CostWeights) -> GraspCosts:
        t = np.asarray(terms, dtype=np.float64).reshape(-1)
        return cls(float(t[0]), float(t[1]), float(t[2]), float(t[3]), float(t @ np.asarray(weights.as_vector())))


@dataclass(frozen=True)
class GraspPlan:
    """The chosen grasp.

    Attributes:
        status: `PlanStatus`.
        solver: which method produced it (`PlanSolver`: nlp, grid+analytic, grid+dls).
        q: joints at the grasp (6,) [rad, m]; ``psm.fk(q)`` equals `T_rc_grasp`.
        q_pregrasp: joints at the pre-grasp (6,).
        T_rc_grasp, T_rc_pregrasp: tool-tip poses (4x4) in ``/rc`` [m].
        T_needle_grasp: the grasp's tool-tip pose in the needle frame (``T_needle_tip``).
        params: the grasp parameters.
        costs: each cost term and the total.
        iterations: NLP iterations summed over every start (also the failed ones).
        nlp_starts: how many NLP starts ran.
        grid_evaluations: IK calls of the seed scan and of the fallback grid.
        nlp_status: the solver's status of the kept start, or of the last failed one.
        fallback_reason: why the NLP result was not used (None when solver is nlp).
        solve_time: wall time of `GraspPlanner.plan` [s].
    """

    status: PlanStatus
    solver: PlanSolver
    q: NDArray[np.float64]
    q_pregrasp: NDArray[np.float64]
    T_rc_grasp: NDArray[np.float64]
    T_rc_pregrasp: NDArray[np.float64]
    T_needle_grasp: NDArray[np.float64]
    params: GraspParams
    costs: GraspCosts
    iterations: int
    nlp_starts: int
    grid_evaluations: int
    nlp_status: str
    fallback_reason: str | None
    solve_time: float

    @property
    def jaw_plane_angle(self) -> float:
        """Angle between the jaws and the needle plane [rad]."""
        return self.params.jaw_plane_angle

    def as_dict(self) -> dict[str, object]:
        """A JSON-ready summary for trial logs (poses as nested lists, SI units)."""
        return {
            "status": self.status.value, "solver": self.solver.value, "q": self.q.tolist(),
            "q_pregrasp": self.q_pregrasp.tolist(), "T_rc_grasp": self.T_rc_grasp.tolist(),
            "T_rc_pregrasp": self.T_rc_pregrasp.tolist(), "T_needle_grasp": self.T_needle_grasp.tolist(),
            "params": {"s": self.params.s, "roll_rad": self.params.roll, "tilt_rad": self.params.tilt,
                       "depth_m": self.params.depth, "flip": self.params.flip,
                       "jaw_plane_angle_rad": self.jaw_plane_angle},
            "costs": {"prior_nll": self.costs.prior_nll, "joint_margin": self.costs.joint_margin,
                      "distance": self.costs.distance, "manipulability": self.costs.manipulability,
                      "total": self.costs.total},
            "iterations": self.iterations, "nlp_starts": self.nlp_starts, "grid_evaluations": self.grid_evaluations,
            "nlp_status": self.nlp_status, "fallback_reason": self.fallback_reason, "solve_time_s": self.solve_time,
        }


@dataclass(frozen=True)
class _Candidate:
    params: GraspParams
    q: NDArray[np.float64]
    q_pre: NDArray[np.float64]
    T_needle: NDArray[np.float64]
    T_rc: NDArray[np.float64]
    costs: GraspCosts
    status: str



class GraspPlanner:
    """Plans needle grasps for one PSM. Builds the CasADi problem once; `plan` reuses it."""

    def __init__(self, psm: PSM | None = None, config: GraspPlannerConfig | None = None,
                 prior: GraspPrior | None = None, *, _shared: tuple[GraspProblem, GraspNLP] | None = None) -> None:
        self.psm = psm if psm is not None else PSM.default()
        self.config = config if config is not None else GraspPlannerConfig.default()
        self.prior = prior if prior is not None else self.config.prior
        w = self.config.weights
        if _shared is None:
            problem = GraspProblem(self.psm, w.joint_margin_band, w.manipulability_threshold)
            _shared = (problem, GraspNLP(problem, self.config.solver))
        self.problem, self.nlp = _shared
        self.ik = GraspIK(self.psm, self.config.pregrasp_backoff)

    @classmethod
    def from_config(cls, path: str | Path = DEFAULT_GRASP_CONFIG, demonstrations: str | Path | None = None,
                    psm: PSM | None = None) -> GraspPlanner:
        """A planner from a config file; with `demonstrations` (a CSV, `planner.grasp.demos`), its prior is
        `fit_prior` of them instead of the config's."""
        psm = psm if psm is not None else PSM.default()
        config = load_grasp_config(path)
        prior = None if demonstrations is None else fit_prior(demonstrations, jaw_length=psm.params.jaw.length)
        return cls(psm, config, prior)

    def with_prior(self, prior: GraspPrior) -> GraspPlanner:
        """The same planner (sharing the compiled NLP) with another prior, e.g. one from `fit_prior`."""
        return GraspPlanner(self.psm, self.config, prior, _shared=(self.problem, self.nlp))

    def with_weights(self, weights: CostWeights) -> GraspPlanner:
        """The same planner with other weights; the two hinge shapes (band, threshold) must not change."""
        w = self.config.weights
        if (weights.joint_margin_band, weights.manipulability_threshold) != (w.joint_margin_band,
                                                                             w.manipulability_threshold):
            raise InvalidInput("with_weights cannot change joint_margin_band or manipulability_threshold "
                               "(they are compiled into the problem): build a new GraspPlanner")
        return GraspPlanner(self.psm, replace(self.config, weights=weights), self.prior,
                            _shared=(self.problem, self.nlp))

    # ------------------------------------------------------------------------------------- geometry

    def _query(self, T_rc_needle: NDArray[np.float64], needle: NeedleGeometry,
               q_current: NDArray[np.float64]) -> GraspQuery:
        return GraspQuery(self.problem, self.ik, T_rc_needle, needle, q_current, self.prior, self.config.weights)

    def s_range(self, needle: NeedleGeometry) -> tuple[float, float]:
        """The graspable arc fractions: clear of the keep-out arcs by half a jaw width."""
        c = self.config
        lo = needle.fraction_from_tip(c.keep_out_length(NeedleEnd.TIP) + c.jaw_half_width)
        hi = 1.0 - needle.fraction_from_tip(c.keep_out_length(NeedleEnd.TAIL) + c.jaw_half_width)
        if lo >= hi:
            raise InvalidInput(
                f"the keep-out arcs leave no graspable wire on a {needle.length * 1e3:.3g} mm needle: tip "
                f"{c.keep_out_length(NeedleEnd.TIP) * 1e3:g} mm, tail {c.keep_out_length(NeedleEnd.TAIL) * 1e3:g} mm, "
                f"plus {c.jaw_half_width * 1e3:g} mm of jaw either side"
            )
        return lo, hi

    def mode(self, needle: NeedleGeometry, flip: bool) -> GraspParams:
        """The prior's mode for branch `flip`, moved into the bounds (s into the free arc)."""
        b = self.config.bounds
        lo, hi = self.s_range(needle)
        m = self.prior.mode(flip)
        return GraspParams(min(max(m.s, lo), hi), m.roll, min(max(m.tilt, -b.tilt_max), b.tilt_max),
                           min(max(m.depth, b.depth_min), b.depth_max), flip)

    def params_vector(self, T_rc_needle: ArrayLike, needle: NeedleGeometry, flip: bool,
                      q_current: ArrayLike) -> NDArray[np.float64]:
        """The NLP's parameter vector for one branch (for tests and diagnostics)."""
        return self.problem.pack(T_rc_needle, needle, flip, q_current, self.prior, self.config.weights,
                                 self.config.pregrasp_backoff)

    def variable_bounds(self, needle: NeedleGeometry) -> VariableBounds:
        """The NLP's variable bounds for this needle (keep-outs, tilt, depth, joint and RCM limits)."""
        b = self.config.bounds
        return self.problem.bounds(self.s_range(needle), self.prior.roll_mean, b.tilt_max, (b.depth_min, b.depth_max))

    def evaluate(self, T_rc_needle: ArrayLike, needle: NeedleGeometry, params: GraspParams,
                 q_current: ArrayLike | None = None) -> tuple[NDArray[np.float64], GraspCosts]:
        """IK and the cost terms of one given grasp; raises the IK's `Unreachable` if it has no solution."""
        T = as_transform(T_rc_needle, "T_rc_needle")
        qc = self._q_current(q_current)
        q = analytic_ik(self.psm, T @ T_needle_tip(params, needle), q_ref=qc)
        p = self.params_vector(T, needle, params.flip, qc)
        return q, GraspCosts.from_terms(self.problem.cost_terms(params.as_vector(), q, p), self.config.weights)

    def _q_current(self, q_current: ArrayLike | None) -> NDArray[np.float64]:
        if q_current is None:
            return np.array(self.psm.q_home, dtype=np.float64)
        return as_vector(q_current, self.psm.n_joints, "q_current")

    # ------------------------------------------------------------------------------------- planning

    def seeds(self, T_rc_needle: NDArray[np.float64], needle: NeedleGeometry, flip: bool,
              q_current: NDArray[np.float64]) -> tuple[list[NDArray[np.float64]], int]:
        """Warm starts (unscaled x0) for one flip branch and the number of IK calls it took (module docstring)."""
        mode = self.mode(needle, flip)
        T_mode = T_rc_needle @ T_needle_tip(mode, needle)
        q0, _ = self.ik.solve(T_mode, q_current, explain=False)
        if q0 is not None:
            q0_pre, _ = self.ik.solve(self.ik.pregrasp(T_mode), q0, explain=False)
            return [np.r_[mode.as_vector(), q0, q0 if q0_pre is None else q0_pre]], 1
        c = self.config
        grid = grid_points(c.seed_grid, self.s_range(needle), self.prior, c.bounds, flips=(flip,),
                           s_span_stds=c.seed_s_span_stds)
        cands = evaluate_candidates(self._query(T_rc_needle, needle, q_current), grid.theta, grid.flip,
                                    IKMethod.ANALYTIC, pregrasp=False, explain=False)
        evaluations = 1 + cands.n
        chosen: list[int] = []
        for k in np.argsort(cands.total, kind="stable"):
            if not cands.feasible[k] or len(chosen) == c.seed_starts:
                break
            roll = cands.theta[k, 1]
            if all(abs(wrap_angle(roll - cands.theta[j, 1])) >= c.seed_roll_separation for j in chosen):
                chosen.append(int(k))
        if chosen:
            return [np.r_[cands.theta[k], cands.q[k], cands.q_pregrasp[k]] for k in chosen], evaluations
        # No seed with an IK solution: start from where DLS IK toward the mode's pose stops, which is inside
        # the limits (it projects every step onto them). IPOPT can start from an infeasible point.
        try:
            q_dls = dls_ik(self.psm, T_mode, np.clip(q_current, self.psm.cartesian_lower, self.psm.upper),
                           max_iterations=_DLS_SEED_ITERATIONS).q
        except Unreachable:
            return [], evaluations
        return [np.r_[mode.as_vector(), q_dls, q_dls]], evaluations + 1

    def solve_branch(self, T_rc_needle: NDArray[np.float64], needle: NeedleGeometry, flip: bool,
                     q_current: NDArray[np.float64]) -> tuple[list[NLPSolution], NDArray[np.float64], int]:
        """Solve the NLP from every warm start of one flip branch: ``(solutions, p, seed IK calls)``."""
        p = self.params_vector(T_rc_needle, needle, flip, q_current)
        x0s, evaluations = self.seeds(T_rc_needle, needle, flip, q_current)
        bounds = self.variable_bounds(needle)
        return [self.nlp.solve(p, x0, bounds) for x0 in x0s], p, evaluations

    def _accept(self, sol: NLPSolution, p: NDArray[np.float64], T_rc_needle: NDArray[np.float64],
                needle: NeedleGeometry, flip: bool) -> _Candidate | str:
        """Check one NLP solution with numpy; the `_Candidate`, or the reason it is refused."""
        if not sol.success:
            return f"NLP {sol.status} after {sol.iterations} iterations"
        bounds = self.variable_bounds(needle)
        x = np.clip(sol.x, bounds.lower, bounds.upper)
        theta, q, q_nlp_pre = x[:N_THETA], x[N_THETA:N_COST_X], x[N_COST_X:]
        params = GraspParams(theta[0], wrap_angle(theta[1]), theta[2], theta[3], flip)
        T_needle = T_needle_tip(params, needle)
        T_rc = T_rc_needle @ T_needle
        T_fk = self.psm.fk(q)
        dp = float(np.linalg.norm(T_fk[:3, 3] - T_rc[:3, 3]))
        dr = float(np.linalg.norm(so3_log(T_rc[:3, :3] @ T_fk[:3, :3].T)))
        s = self.config.solver
        if dp > s.pose_tolerance_m or dr > s.pose_tolerance_rad:
            return f"NLP solution misses the grasp pose by {dp:.3g} m, {dr:.3g} rad (numpy FK)"
        T_pre = self.ik.pregrasp(T_rc)
        T_fk_pre = self.psm.fk(q_nlp_pre)
        dp = float(np.linalg.norm(T_fk_pre[:3, 3] - T_pre[:3, 3]))
        dr = float(np.linalg.norm(so3_log(T_pre[:3, :3] @ T_fk_pre[:3, :3].T)))
        if dp > s.pose_tolerance_m or dr > s.pose_tolerance_rad:
            return f"NLP solution misses the pre-grasp pose by {dp:.3g} m, {dr:.3g} rad (numpy FK)"
        # Both are clipped into the limits above, so these checks cannot fail; they state the guarantee.
        self.psm.check_joint_limits(q, "grasp NLP", cartesian=True)
        self.psm.check_joint_limits(q_nlp_pre, "grasp NLP pre-grasp", cartesian=True)
        q_pre = q_nlp_pre
        costs = GraspCosts.from_terms(self.problem.cost_terms(theta, q, p), self.config.weights)
        return _Candidate(params, q, q_pre, T_needle, T_rc, costs, sol.status)

    def plan(self, T_rc_needle: ArrayLike, needle: NeedleGeometry, q_current: ArrayLike | None = None) -> GraspPlan:
        """Plan the grasp of the needle at ``T_rc_needle`` (module docstring).

        Raises:
            InvalidInput: a malformed pose or joint vector, or keep-outs that cover the whole needle.
            GraspUnreachable: no grasp is feasible; names the limit that blocks most candidates.
        """
        t0 = time.perf_counter()
        T = as_transform(T_rc_needle, "T_rc_needle")
        if not isinstance(needle, NeedleGeometry):
            raise InvalidInput(f"needle must be a NeedleGeometry, got {type(needle).__name__}")
        qc = self._q_current(q_current)
        kept: list[_Candidate] = []
        reasons: list[str] = []
        iterations = starts = evaluations = 0
        last_status = "not run"
        for flip in (False, True):
            sols, p, n_eval = self.solve_branch(T, needle, flip, qc)
            evaluations += n_eval
            branch = "flipped" if flip else "unflipped"
            if not sols:
                reasons.append(f"{branch}: no warm start")
            for sol in sols:
                starts += 1
                iterations += sol.iterations
                last_status = sol.status
                result = self._accept(sol, p, T, needle, flip)
                if isinstance(result, str):
                    reasons.append(f"{branch}: {result}")
                else:
                    kept.append(result)
        if kept:
            best = min(kept, key=lambda c: c.costs.total)
            return self._plan(best, PlanStatus.OPTIMAL, PlanSolver.NLP, iterations, starts, evaluations,
                              best.status, None, t0)

        c = self.config
        fb = fallback_plan(self._query(T, needle, qc), c.fallback_grid, self.s_range(needle), c.bounds,
                           c.dls_candidates)
        cs, k = fb.candidates, fb.index
        params = GraspParams.from_vector(cs.theta[k], bool(cs.flip[k]))
        params = GraspParams(params.s, wrap_angle(params.roll), params.tilt, params.depth, params.flip)
        cand = _Candidate(params, cs.q[k], cs.q_pregrasp[k], T_needle_tip(params, needle), cs.T_rc_grasp[k],
                          GraspCosts.from_terms(cs.terms[k], c.weights), "fallback")
        solver = PlanSolver.GRID_ANALYTIC if cs.method is IKMethod.ANALYTIC else PlanSolver.GRID_DLS
        evaluations += fb.grid.theta.shape[0] + fb.dls_tried
        return self._plan(cand, PlanStatus.FEASIBLE, solver, iterations, starts, evaluations, last_status,
                          "; ".join(reasons) or "no NLP start", t0)

    def _plan(self, c: _Candidate, status: PlanStatus, solver: PlanSolver, iterations: int, starts: int,
              evaluations: int, nlp_status: str, reason: str | None, t0: float) -> GraspPlan:
        T_pre = T_rc_pregrasp(c.T_rc, self.config.pregrasp_backoff)
        return GraspPlan(
            status=status, solver=solver, q=readonly_array(c.q), q_pregrasp=readonly_array(c.q_pre),
            T_rc_grasp=readonly_array(c.T_rc), T_rc_pregrasp=readonly_array(T_pre),
            T_needle_grasp=readonly_array(c.T_needle),
            params=c.params, costs=c.costs, iterations=iterations, nlp_starts=starts,
            grid_evaluations=evaluations, nlp_status=nlp_status, fallback_reason=reason,
            solve_time=time.perf_counter() - t0,
        )
