"""The MPC's OSQP instance: set up once, then updated in place and warm-started, on a checked fast path.

`InPlaceQP` calls the compiled solver behind the public `osqp.OSQP` wrapper; `check_osqp_version` ties
that to the osqp versions it was checked on (`OSQP_FAST_PATH_VERSIONS`), and tests/servo/test_mpc_qp.py
shows it gives the public ``update()`` / ``solve()`` answer on the MPC's own QPs.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from servo.config import MPCConfig
from servo.errors import UnsupportedSolverVersion

# osqp versions the fast path was checked on against the public API; pyproject.toml pins the first.
OSQP_FAST_PATH_VERSIONS = ("1.1.3",)
OSQP_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)  # anything else (inaccurate, infeasible, ...) is not solved
OSQP_INFTY = float(osqp.constant("OSQP_INFTY"))  # OSQP reads bounds at or beyond it as unbounded


def osqp_settings(cfg: MPCConfig) -> dict[str, Any]:
    """OSQP's settings for the MPC: its tolerances and iteration cap, warm-started, quiet."""
    return dict(verbose=False, eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel, max_iter=cfg.max_iter,
                check_termination=cfg.check_termination, polishing=cfg.polishing, scaling=cfg.scaling,
                warm_starting=True)


def check_osqp_version(installed: str | None = None) -> None:
    """Refuse an osqp whose internals `InPlaceQP` was not checked on (`OSQP_FAST_PATH_VERSIONS`)."""
    installed = osqp.__version__ if installed is None else installed
    if installed not in OSQP_FAST_PATH_VERSIONS:
        raise UnsupportedSolverVersion("osqp", installed, OSQP_FAST_PATH_VERSIONS)


class QPSolution(NamedTuple):
    """One OSQP solve: the primal solution (the binding returns a copy), whether OSQP solved it, its status."""

    x: NDArray[np.float64]
    solved: bool
    status: str
    iterations: int


class InPlaceQP:
    """OSQP set up on the first QP, then updated in place (the sparsity never changes) and warm-started.

    Updates and solves go to the compiled solver behind the `osqp.OSQP` wrapper (its private `_solver`):
    that skips the wrapper's per-call bound clipping and copies, its derivative cache and its info
    namespace, ~20 us of a ~300 us MPC step (bench items `mpc_step_n10`, `control_step`). Private, so
    tied to the osqp versions it was checked on: the constructor refuses others (`check_osqp_version`),
    and tests/servo/test_mpc_qp.py checks it against the public ``update()`` / ``solve()`` on the MPC's
    own QPs. Setup and settings go through the public API. Bounds must lie within +-`OSQP_INFTY` (the
    public update would clip them; `MPCProblem` writes them so).
    """

    def __init__(self, settings: dict[str, Any]) -> None:
        check_osqp_version()
        self._settings = dict(settings)
        self._wrapper: osqp.OSQP | None = None
        self._ext: Any = None  # osqp.ext_builtin.OSQPSolver, once set up

    @property
    def is_setup(self) -> bool:
        return self._wrapper is not None

    def setup(self, P: sp.csc_matrix, g: NDArray[np.float64], A: sp.csc_matrix, lower: NDArray[np.float64],
              upper: NDArray[np.float64]) -> None:
        """Set OSQP up on this QP (P upper-triangular); later QPs must share its sparsity."""
        self._wrapper = osqp.OSQP()
        self._wrapper.setup(P, g, A, lower, upper, **self._settings)
        self._ext = self._wrapper._solver

    def update(self, P_nz: NDArray[np.float64], g: NDArray[np.float64], A_nz: NDArray[np.float64],
               lower: NDArray[np.float64], upper: NDArray[np.float64]) -> None:
        """Replace the QP's data in place (nonzeros in the set-up sparsity); OSQP copies every array."""
        self._ext.update_data_vec(q=g, l=lower, u=upper)
        self._ext.update_data_mat(P_x=P_nz, P_i=None, A_x=A_nz, A_i=None)

    def solve(self, max_iter: int | None = None) -> QPSolution:
        """Solve from the previous solution; `max_iter` overrides the setting for this solve only."""
        if self._wrapper is None:
            raise RuntimeError("internal: InPlaceQP.solve before setup")
        if max_iter is not None:
            self._wrapper.update_settings(max_iter=max_iter)
        self._ext.solve()
        if max_iter is not None:
            self._wrapper.update_settings(max_iter=self._settings["max_iter"])
        info = self._ext.info
        return QPSolution(self._ext.solution.x, info.status_val == OSQP_SOLVED, info.status, info.iter)

    def cold_start(self, n_vars: int, n_rows: int) -> None:
        """Forget the previous solution: the next solve starts from zero primal and dual variables."""
        if self._wrapper is not None:
            self._wrapper.warm_start(x=np.zeros(n_vars), y=np.zeros(n_rows))
