"""The grasp NLP: one CasADi ``nlpsol`` (IPOPT, or sqpmethod with qpOASES) built once over `GraspProblem`.

`GraspNLP.solve` takes the parameter vector of one plan and branch, a warm start and the bounds, and
returns an `NLPSolution` with the solver's multipliers, so the KKT conditions can be checked
(`kkt_residual`). It does not judge the solution; `planner.grasp.plan` does (numpy FK, limits, pre-grasp).
A CasADi solver object is not thread-safe: use one `GraspPlanner` per thread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.grasp.config import SolverName, SolverSettings
from planner.grasp.problem import N_X, X_SCALE, GraspProblem, VariableBounds

__all__ = ["GraspNLP", "NLPSolution"]

# IPOPT statuses that count as a solution. "Solved_To_Acceptable_Level" is IPOPT's looser acceptable
# tolerance (1e-6 by default), which the numpy FK check in grasp_plan still has to pass.
_IPOPT_OK = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
# IPOPT's initial barrier parameter: the warm start is an IK solution near the optimum, so start the
# barrier small (default 0.1) instead of pushing the iterate to the middle of the box (measured: median
# 5 iterations on random needles).
_IPOPT_MU_INIT = 1e-3


@dataclass(frozen=True)
class NLPSolution:
    """One solver run. `x` is unscaled (s, roll, tilt, depth [m], q); `xs`, `lam_x` are in solver scale.

    CasADi's multiplier convention: the Lagrangian is ``f + lam_g . g + lam_x . xs``; an active lower bound
    has ``lam_x < 0``, an active upper bound ``lam_x > 0``.
    """

    x: NDArray[np.float64]
    xs: NDArray[np.float64]
    f: float
    g: NDArray[np.float64]
    lam_x: NDArray[np.float64]
    lam_g: NDArray[np.float64]
    success: bool
    status: str
    iterations: int


class GraspNLP:
    """The compiled solver of one `GraspProblem` (see the module docstring)."""

    def __init__(self, problem: GraspProblem, settings: SolverSettings) -> None:
        self.problem = problem
        self.settings = settings
        opts: dict[str, Any]
        if settings.name is SolverName.IPOPT:
            opts = {
                "print_time": False,
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "ipopt.tol": settings.tolerance,
                "ipopt.constr_viol_tol": settings.constraint_tolerance,
                "ipopt.max_iter": settings.max_iterations,
                "ipopt.warm_start_init_point": "yes",
                "ipopt.mu_init": _IPOPT_MU_INIT,
                # Measured on 480 warm starts of random needles: median 4 iterations instead of 6, 1.65 ms
                # instead of 1.9 ms of CPU per solve, the same optima.
                "ipopt.mu_strategy": "adaptive",
                # Keep the bounds exact (no relaxation), so a joint at its limit is exactly at it.
                "ipopt.bound_relax_factor": 0.0,
            }
        else:
            opts = {
                "print_time": False, "print_header": False, "print_iteration": False, "print_status": False,
                "max_iter": settings.max_iterations, "tol_du": settings.tolerance,
                "tol_pr": settings.constraint_tolerance, "qpsol": "qpoases",
                "qpsol_options": {"printLevel": "none", "error_on_fail": False},
                "convexify_strategy": "regularize", "error_on_fail": False,
            }
        self.solver = ca.nlpsol("grasp_nlp", settings.name.value, problem.nlp, opts)

    def solve(self, p: NDArray[np.float64], x0: ArrayLike, bounds: VariableBounds) -> NLPSolution:
        """Solve from the unscaled warm start `x0` (10,); the warm start is clipped into the bounds."""
        x0s = np.clip(np.asarray(x0, dtype=np.float64) / X_SCALE, bounds.lbx, bounds.ubx)
        try:
            out = self.solver(x0=x0s, p=p, lbx=bounds.lbx, ubx=bounds.ubx, lbg=0.0, ubg=0.0)
        except RuntimeError as exc:  # a solver error (e.g. a failed evaluation) is a failed start, not a crash
            nan = np.full(N_X, np.nan)
            return NLPSolution(nan * X_SCALE, nan, math.inf, np.full(12, np.nan), nan, np.full(12, np.nan), False,
                               f"solver error: {exc}", 0)
        stats = self.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        xs = np.asarray(out["x"]).reshape(-1)
        ok = bool(stats.get("success", False))
        if self.settings.name is SolverName.IPOPT:
            ok = ok or status in _IPOPT_OK
        f = float(out["f"])
        ok = ok and math.isfinite(f) and bool(np.isfinite(xs).all())
        return NLPSolution(
            x=xs * X_SCALE, xs=xs, f=f, g=np.asarray(out["g"]).reshape(-1),
            lam_x=np.asarray(out["lam_x"]).reshape(-1), lam_g=np.asarray(out["lam_g"]).reshape(-1),
            success=ok, status=status, iterations=int(stats.get("iter_count", 0)),
        )

    def kkt_residual(self, sol: NLPSolution, p: NDArray[np.float64]) -> float:
        """Max-norm of the Lagrangian's gradient, ``grad f + J_g^T lam_g + lam_x``, in solver scale."""
        grad = np.asarray(self.problem.grad_objective(sol.xs, p)).reshape(-1)
        J = np.asarray(self.problem.jac_constraints(sol.xs, p))
        r = grad + J.T @ sol.lam_g + sol.lam_x
        return float(np.abs(r).max()) if r.size == N_X else math.inf
