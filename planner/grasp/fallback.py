"""Grids over the grasp parameters, solved by IK, and the fallback when the NLP fails.

- `grid_points`: a regular grid over (flip, s, roll, tilt, depth) inside the bounds.
- `GraspIK`: IK for many candidate grasps: the grasp and its pre-grasp, analytic IK first; for every
  candidate it rejects, *which* limits block it (joint ranges and RCM rules), from an unlimited copy of
  the closed form.
- `evaluate_candidates`: IK plus the cost terms (the same compiled expressions as the NLP).
- `fallback_plan`: the best feasible grid grasp by analytic IK; if there is none, DLS IK on the most
  likely ones; if still none, `GraspUnreachable` naming the limit that blocks most candidates.

The seed scan of the NLP and the brute-force comparison of the tests use the same functions.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.errors import ConfigError, RCMLimitError, Unreachable
from planner.grasp.config import CostWeights, GraspBounds, GridSpec
from planner.grasp.errors import GraspUnreachable
from planner.grasp.params import NeedleGeometry, T_needle_tip_batch
from planner.grasp.prior import GraspPrior, prior_nll_terms
from planner.grasp.problem import GraspProblem
from planner.ik import analytic_ik, dls_ik
from planner.kinematics import PSM
from planner.psm_params import JointType

__all__ = [
    "CandidateSet",
    "FallbackResult",
    "GraspIK",
    "GridPoints",
    "IKMethod",
    "evaluate_candidates",
    "fallback_plan",
    "grid_points",
]

# Limits of the unlimited copy of the PSM that `GraspIK` uses to see every limit a candidate breaks
# (not only the first one analytic IK reports) [rad, m]: far beyond any joint value the closed form makes.
_UNLIMITED = 1e6
_TWO_PI = 2.0 * math.pi


class IKMethod(StrEnum):
    ANALYTIC = "analytic"
    DLS = "dls"


# ---------------------------------------------------------------------------------------------- grids


@dataclass(frozen=True)
class GridPoints:
    """Grid candidates: ``theta`` (N, 4) = (s, roll, tilt, depth), ``flip`` (N,), C-ordered over `shape`
    = (flips, s, roll, tilt, depth)."""

    theta: NDArray[np.float64]
    flip: NDArray[np.bool_]
    shape: tuple[int, int, int, int, int]
    steps: NDArray[np.float64]  # the grid step of each parameter (0 where it has one value)


def _axis(n: int, lo: float, hi: float, center: float) -> NDArray[np.float64]:
    if n == 1:
        return np.array([min(max(center, lo), hi)])
    return np.linspace(lo, hi, n)


def grid_points(spec: GridSpec, s_range: tuple[float, float], prior: GraspPrior, bounds: GraspBounds,
                flips: tuple[bool, ...] = (False, True), s_span_stds: float | None = None) -> GridPoints:
    """A regular grid: s over `s_range` (or over the prior's mean +- `s_span_stds` standard deviations,
    within `s_range`), roll over a full turn starting at the prior's mean (so the mode's roll is on the
    grid), tilt over +-tilt_max, depth over its bounds; a single step takes the mode."""
    s_lo, s_hi = s_range
    if s_span_stds is not None:
        s_lo = min(max(prior.s_mean - s_span_stds * prior.s_std, s_range[0]), s_range[1])
        s_hi = max(min(prior.s_mean + s_span_stds * prior.s_std, s_range[1]), s_range[0])
    s = _axis(spec.s_steps, s_lo, s_hi, prior.s_mean)
    roll = prior.roll_mean + _TWO_PI * np.arange(spec.roll_steps) / spec.roll_steps
    tilt = _axis(spec.tilt_steps, -bounds.tilt_max, bounds.tilt_max, prior.tilt_mean)
    depth = _axis(spec.depth_steps, bounds.depth_min, bounds.depth_max, prior.depth_mean)
    F, S, R, T, D = np.meshgrid(np.array(flips), s, roll, tilt, depth, indexing="ij")
    steps = np.array([
        s[1] - s[0] if s.size > 1 else 0.0, _TWO_PI / spec.roll_steps,
        tilt[1] - tilt[0] if tilt.size > 1 else 0.0, depth[1] - depth[0] if depth.size > 1 else 0.0,
    ])
    return GridPoints(np.stack([S.ravel(), R.ravel(), T.ravel(), D.ravel()], axis=1), F.ravel(),
                      (len(flips), s.size, roll.size, tilt.size, depth.size), steps)


# ------------------------------------------------------------------------------------------------- IK


def _unlimited_copy(psm: PSM) -> PSM:
    p = psm.params
    joints = tuple(dataclasses.replace(j, lower=-_UNLIMITED, upper=_UNLIMITED) for j in p.joints)
    safety = dataclasses.replace(p.safety, min_insertion=-_UNLIMITED)
    return PSM(dataclasses.replace(p, joints=joints, safety=safety))


class GraspIK:
    """IK for candidate grasps and their pre-grasps, with the names of the limits that block each one."""

    def __init__(self, psm: PSM, pregrasp_backoff: float) -> None:
        self.psm = psm
        self.backoff = pregrasp_backoff
        self._unlimited = _unlimited_copy(psm)
        self._revolute = [j.type is JointType.REVOLUTE for j in psm.params.joints]
        try:
            analytic_ik(psm, psm.fk(psm.q_home))
            self.analytic_available = True
        except ConfigError:
            # A tool whose structure the closed form does not cover: every IK goes through DLS.
            self.analytic_available = False

    def blocking_limits(self, T_rc_tip: NDArray[np.float64], q_ref: NDArray[np.float64]) -> list[str]:
        """Every limit the closed-form solution for `T_rc_tip` breaks, as ``"joint <name> upper|lower"`` (the
        side of the range it leaves) or ``"rcm <rule>"``."""
        try:
            q = analytic_ik(self._unlimited, T_rc_tip, q_ref=q_ref)
        except RCMLimitError as exc:
            return [f"rcm {exc.rule}"]
        except Unreachable:
            return ["ik no wrist solution"]
        out = []
        psm = self.psm
        for i, name in enumerate(psm.joint_names):
            lo, hi, v = float(psm.lower[i]), float(psm.upper[i]), float(q[i])
            ok = any(lo <= v + _TWO_PI * k <= hi for k in (-1, 0, 1)) if self._revolute[i] else lo <= v <= hi
            if not ok:
                out.append(f"joint {name} {'upper' if v > hi else 'lower'}")
            elif i == psm.insertion_index and v < psm.cartesian_lower[i]:
                out.append("rcm min_insertion")
        return out or ["ik numerical"]

    def solve(self, T_rc_tip: NDArray[np.float64], q_ref: NDArray[np.float64],
              method: IKMethod = IKMethod.ANALYTIC, explain: bool = True
              ) -> tuple[NDArray[np.float64] | None, list[str]]:
        """``(q, [])`` for a reachable tip pose, or ``(None, blocking limits)`` (an empty list if not `explain`)."""
        if method is IKMethod.ANALYTIC and self.analytic_available:
            try:
                return analytic_ik(self.psm, T_rc_tip, q_ref=q_ref), []
            except Unreachable:
                return None, self.blocking_limits(T_rc_tip, q_ref) if explain else []
        seed = np.clip(q_ref, self.psm.cartesian_lower, self.psm.upper)
        try:
            res = dls_ik(self.psm, T_rc_tip, seed)
        except Unreachable as exc:
            return None, [f"rcm {exc.rule}" if isinstance(exc, RCMLimitError) else "ik dls"]
        if res.converged:
            return res.q, []
        psm = self.psm
        sides = []
        for n in res.joints_at_limit:
            i = psm.joint_names.index(n)
            sides.append(f"joint {n} {'lower' if res.q[i] <= psm.cartesian_lower[i] else 'upper'}")
        return None, sides or [f"ik dls {res.status.value}"]

    def pregrasp(self, T_rc_grasp: NDArray[np.float64]) -> NDArray[np.float64]:
        T = T_rc_grasp.copy()
        T[:3, 3] -= self.backoff * T[:3, 2]
        return T

    def solve_with_pregrasp(self, T_rc_grasp: NDArray[np.float64], q_ref: NDArray[np.float64],
                            method: IKMethod = IKMethod.ANALYTIC, explain: bool = True
                            ) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None, list[str]]:
        """IK of the grasp, then of its pre-grasp (seeded by the grasp); blocking limits of the pre-grasp
        are prefixed ``"pregrasp "``."""
        q, why = self.solve(T_rc_grasp, q_ref, method, explain)
        if q is None:
            return None, None, why
        q_pre, why_pre = self.solve(self.pregrasp(T_rc_grasp), q, method, explain)
        if q_pre is None:
            return None, None, [f"pregrasp {w}" for w in why_pre]
        return q, q_pre, []


# ------------------------------------------------------------------------------------------ candidates


@dataclass(frozen=True)
class CandidateSet:
    """Candidates solved by IK and costed. Rows of `q`, `q_pregrasp` are NaN where infeasible.

    Attributes:
        total: weighted total cost (inf where infeasible).
        terms: the four unweighted cost terms (N, 4) (NaN where infeasible).
        tally: how many candidates each limit blocked.
    """

    theta: NDArray[np.float64]
    flip: NDArray[np.bool_]
    T_rc_grasp: NDArray[np.float64]
    q: NDArray[np.float64]
    q_pregrasp: NDArray[np.float64]
    feasible: NDArray[np.bool_]
    terms: NDArray[np.float64]
    total: NDArray[np.float64]
    tally: Counter[str]
    method: IKMethod

    @property
    def n(self) -> int:
        return int(self.theta.shape[0])

    def best(self) -> int | None:
        """Index of the cheapest feasible candidate, or None."""
        if not self.feasible.any():
            return None
        return int(np.argmin(self.total))


@dataclass(frozen=True)
class GraspQuery:
    """What every candidate of one plan shares: the compiled problem and its IK, the needle (pose in /rc
    and geometry), the joints IK is seeded from, and the prior and weights the candidates are costed by."""

    problem: GraspProblem
    ik: GraspIK
    T_rc_needle: NDArray[np.float64]
    needle: NeedleGeometry
    q_current: NDArray[np.float64]  # [rad, m]
    prior: GraspPrior
    weights: CostWeights


def evaluate_candidates(query: GraspQuery, theta: ArrayLike, flip: ArrayLike, method: IKMethod = IKMethod.ANALYTIC,
                        *, pregrasp: bool = True, explain: bool = True) -> CandidateSet:
    """Solve and cost candidate grasps (`theta` (N, 4), `flip` (N,)); IK is seeded by `query.q_current`.

    With ``pregrasp=False`` the pre-grasp is not required (its row of `q_pregrasp` is then the IK of the
    pre-grasp if it has one, else a copy of `q`: a warm start); with ``explain=False`` the tally of
    blocking limits is skipped (faster: for seeds).
    """
    problem, ik, T_rc_needle, needle = query.problem, query.ik, query.T_rc_needle, query.needle
    q_current, prior, weights = query.q_current, query.prior, query.weights
    th = np.atleast_2d(np.asarray(theta, dtype=np.float64))
    fl = np.asarray(flip, dtype=bool).reshape(-1)
    n = th.shape[0]
    T_all = T_rc_needle @ T_needle_tip_batch(th, np.where(fl, -1.0, 1.0), needle)
    q = np.full((n, problem.psm.n_joints), np.nan)
    q_pre = np.full_like(q, np.nan)
    feasible = np.zeros(n, dtype=bool)
    tally: Counter[str] = Counter()
    for k in range(n):
        if pregrasp:
            qk, qpk, why = ik.solve_with_pregrasp(T_all[k], q_current, method, explain)
        else:
            qk, why = ik.solve(T_all[k], q_current, method, explain)
            qpk = None if qk is None else (ik.solve(ik.pregrasp(T_all[k]), qk, method, explain=False)[0])
            qpk = qk if qpk is None else qpk
        if qk is None:
            tally.update(set(why))
            continue
        q[k], q_pre[k], feasible[k] = qk, qpk, True
    terms = np.full((n, 4), np.nan)
    total = np.full(n, np.inf)
    w = np.asarray(weights.as_vector())
    for flip_value in (False, True):
        # Every row of the branch (infeasible ones give NaN), so the compiled map's size is fixed per grid.
        rows = np.flatnonzero(fl == flip_value)
        if not feasible[rows].any():
            continue
        p = problem.pack(T_rc_needle, needle, flip_value, q_current, prior, weights, ik.backoff)
        terms[rows] = problem.cost_terms_many(np.c_[th[rows], q[rows]], p)
    terms[~feasible] = np.nan
    total[feasible] = terms[feasible] @ w
    return CandidateSet(th, fl, T_all, q, q_pre, feasible, terms, total, tally, method)


# ------------------------------------------------------------------------------------------- fallback


@dataclass(frozen=True)
class FallbackResult:
    """The chosen grid candidate (`index` into `candidates`) and how it was solved."""

    candidates: CandidateSet
    index: int
    grid: GridPoints
    dls_tried: int


def fallback_plan(query: GraspQuery, spec: GridSpec, s_range: tuple[float, float], bounds: GraspBounds,
                  dls_candidates: int) -> FallbackResult:
    """The best feasible grasp on the `spec` grid: analytic IK first (skipped if the tool has no closed
    form), then DLS IK on the `dls_candidates` most likely grasps under the prior. Raises
    `GraspUnreachable` (naming the most common blocking limit) if none is feasible."""
    prior = query.prior
    grid = grid_points(spec, s_range, prior, bounds)
    cands: CandidateSet | None = None
    if query.ik.analytic_available:
        cands = evaluate_candidates(query, grid.theta, grid.flip, IKMethod.ANALYTIC)
        best = cands.best()
        if best is not None:
            return FallbackResult(cands, best, grid, 0)

    # No analytic solution anywhere: DLS on the most likely grasps under the prior.
    th = grid.theta
    nll = prior_nll_terms(th[:, 0], th[:, 1], th[:, 2], th[:, 3], prior.as_vector(), np.cos)
    nll = nll + np.where(grid.flip, prior.log_normalizer(True), prior.log_normalizer(False))
    order = np.argsort(nll, kind="stable")
    top = order[:dls_candidates]
    dls = evaluate_candidates(query, grid.theta[top], grid.flip[top], IKMethod.DLS)
    best = dls.best()
    if best is not None:
        return FallbackResult(dls, best, grid, int(top.size))

    # Name the blocking limits from the whole grid when the closed form could explain them, else from DLS.
    explained = cands if cands is not None else dls
    n = explained.n
    every = tuple(sorted(k for k, v in explained.tally.items() if v == n))
    detail = f"DLS IK also failed on the {top.size} most likely grasps" if cands is not None and top.size else ""
    raise GraspUnreachable(dict(explained.tally), n, every, detail)
