"""Joint-velocity MPC: formulated in CasADi from the symbolic FK, solved by OSQP updated in place.

The formulation is documented on `MPCProblem`; `MPCController` runs it at the control rate, falls back
to the DLS law for any step OSQP does not solve, and passes every command through the safety filter.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from planner.casadi_fk import fk_expression, jacobian_function
from planner.frames import so3_log
from planner.kinematics import PSM
from servo.config import MPCConfig, ServoConfig
from servo.controller import Controller, Proposal
from servo.dls import DLSLaw
from servo.safety import SafetyFilter
from servo.types import CommandSource, ServoTarget

OSQP_SOLVED = 1  # osqp.SolverStatus.OSQP_SOLVED; anything else (inaccurate, infeasible, ...) falls back


@dataclass(frozen=True)
class QPData:
    """One QP instance: ``min 1/2 x^T P x + g^T x  s.t.  l <= A x <= u`` (P upper-triangular CSC)."""

    P: sp.csc_matrix
    g: NDArray[np.float64]
    A: sp.csc_matrix
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]


class _AffineMap:
    """``nonzeros = K @ theta + k0``: a CasADi expression affine in `theta`, turned into two constants."""

    def __init__(self, expr: ca.SX, theta: ca.SX) -> None:
        self.K = np.array(ca.DM(ca.evalf(ca.jacobian(expr, theta))))
        zero = ca.DM.zeros(theta.numel())
        self.k0 = np.array(ca.DM(ca.evalf(ca.substitute(expr, theta, zero)))).ravel()
        if ca.depends_on(ca.jacobian(expr, theta), theta):
            raise ValueError("internal: the QP data is not affine in the kinematic blocks")

    def __call__(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.K @ theta + self.k0


class MPCProblem:
    """The sparse MPC QP, formulated in CasADi; evaluated per step from CasADi's symbolic kinematics.

    Variables ``x = [z_1 .. z_N, u_0 .. u_{N-1}]`` (12N): scaled joint displacements ``z_k = dq_k / dt_p``
    from the setpoint q_0 and joint velocities held for step k, with ``dq_{k+1} = dq_k + h_k u_k`` as
    equality rows. The first step lasts one control period (the command that is applied before the next
    solve), the others ``dt_p`` ("move blocking"), so 10 steps look ~0.2 s ahead at 1 kHz.

    Cost, in integral form (each term times its step length, so weights do not depend on h):
      ``h_k (w_p |Jp u_k - v*_k|^2 + w_R |Jw u_k - w*_k|^2 + w_v |u_k|^2) + w_a |u_k - u_{k-1}|^2 / h_k``
    where ``v*_k = -(r_0 / tau) exp(-t_k / tau)`` is the tip velocity of the reference error decay
    (``r_0`` = tip minus goal) and ``w*_k`` its rotational twin. Unconstrained and without the small
    regularisers, the first move is the DLS law with gain 1/tau: the ablation then compares constraint
    handling, not tuning. (Tracking positions instead made the receding horizon overshoot, since the
    horizon is shorter than the braking time.)

    Rows: velocity box, acceleration ``|u_k - u_{k-1}| <= a h_k`` (``u_{-1}`` = setpoint velocity), joint
    limits on ``q_0 + dq_k`` (insertion >= RCM rule), the linearised RCM cone ``cos q1 cos q2 >= cos(half
    angle)`` and the linearised tip box. Jp, Jw (symbolic Jacobians of the CasADi FK) and the cone gradient
    are taken at the setpoint.

    The QP's nonzeros are affine in the kinematic blocks (M = w_p Jp^T Jp + w_R Jw^T Jw, Jp, the cone
    gradient, and ``lin = w_p Jp^T r_0 - w_R Jw^T e_R0``), so CasADi derives those affine maps once; a step
    costs one CasADi kinematics call and a few small matrix products, and the sparsity never changes
    (OSQP is set up once, then updated in place and warm-started from its previous solution).
    """

    def __init__(self, psm: PSM, cfg: MPCConfig, safety: SafetyFilter, dt: float) -> None:
        n, N = psm.n_joints, cfg.horizon
        self.n, self.N = n, N
        self.dt_p = dt_p = dt * cfg.prediction_periods
        self.dt = dt
        self.w_position, self.w_orientation = cfg.w_position, cfg.w_orientation

        # Symbolic kinematics at the setpoint, from the CasADi FK: one compiled function per step.
        q0 = ca.SX.sym("q0", n)
        p0 = fk_expression(psm.params, q0)[:3, 3]
        J = jacobian_function(psm.params)(q0)
        shaft_cos = ca.cos(q0[0]) * ca.cos(q0[1])
        grad_cos = ca.jacobian(shaft_cos, q0)
        # One dense output [p0 (3); vec(J) (36, column-major); shaft_cos; grad (6)], evaluated through a
        # bound buffer: ~1 us, where a plain call plus DM -> numpy conversions costs ~60 us.
        flat = ca.densify(ca.vertcat(p0, ca.vec(J), shaft_cos, ca.vec(grad_cos)))
        self._kinematics = ca.Function("psm_servo_kinematics", [q0], [flat], ["q0"], ["p0_J_cos_grad"])
        self._kin_in = np.zeros(n)
        self._kin_out = np.zeros(flat.numel())
        self._kin_buffer, self._kin_eval = self._kinematics.buffer()
        self._kin_buffer.set_arg(0, memoryview(self._kin_in))
        self._kin_buffer.set_res(0, memoryview(self._kin_out))

        # The QP in terms of symbolic blocks (their sparsity is the FK's structural sparsity).
        M = ca.SX.sym("M", n, n)
        Jp = ca.SX.sym("Jp", J[:3, :].sparsity())
        G = ca.SX.sym("G", grad_cos.sparsity())
        lin = ca.SX.sym("lin", n)  # w_p Jp^T r_0 - w_R Jw^T e_R0
        u_prev = ca.SX.sym("u_prev", n)
        # Step lengths: the first lasts one control period (the command actually applied before the next
        # solve), the others dt_p ("move blocking"), so a 10-step horizon looks ahead ~0.2 s at 1 kHz.
        h = np.full(N, dt_p)
        h[0] = dt
        t_start = np.concatenate(([0.0], np.cumsum(h)[:-1]))
        decay = np.exp(-t_start / cfg.time_constant_s) / cfg.time_constant_s  # reference speed factor

        def Z(rows: int, cols: int = 1) -> ca.SX:  # structurally empty (SX.zeros would store dense zeros)
            return ca.SX(rows, cols)

        # Conditioning (OSQP's ADMM is sensitive to it): displacements are z_k = dq_k / dt_p, of the order
        # of the velocities, and the objective is divided by `cost_scale` so that its Hessian is O(1)
        # (dt_p w_p |Jp|^2, with |Jp|^2 ~ 0.01 m^2/rad^2 at a 0.1 m lever).
        s = dt_p * cfg.w_position * 0.01
        self.cost_scale = s
        D = np.eye(N) - np.eye(N, k=-1)
        I_n = np.eye(n)
        # Integral form: each running cost is weighted by its step length h_k, the acceleration term is
        # |du / h_k|^2 h_k, so the weights mean the same at any step length.
        W_u = np.kron(np.diag(h), I_n) * cfg.w_velocity + np.kron(D.T @ np.diag(cfg.w_acceleration / h) @ D, I_n)
        P_track = ca.diagcat(*[(2.0 * h[k] / s) * M for k in range(N)])
        P_u = P_track + ca.sparsify(ca.DM((2.0 / s) * W_u))
        P = ca.triu(ca.blockcat([[Z(n * N, n * N), Z(n * N, n * N)], [Z(n * N, n * N), P_u]]))
        # Tracking |Jp u_k - v*_k|^2 with v*_k = -(r_0 / tau) exp(-t_k / tau) (and likewise for the
        # rotation) expands to the linear term 2 h_k decay_k (w_p Jp^T r_0 - w_R Jw^T e_R0) = ... lin.
        g = ca.densify(ca.vertcat(Z(n * N),
                                  *[(2.0 * h[k] * decay[k] / s) * lin
                                    - (k == 0) * (2.0 * cfg.w_acceleration / (h[0] * s)) * u_prev
                                    for k in range(N)]))

        I_nN = ca.sparsify(ca.DM(np.eye(n * N)))
        diff = ca.sparsify(ca.DM(np.kron(D, I_n)))  # block rows x_k - x_{k-1}
        step = ca.sparsify(ca.DM(np.kron(np.diag(h / dt_p), I_n)))
        rows = [
            ca.horzcat(diff, -step),  # dynamics: z_k - z_{k-1} - (h_{k-1} / dt_p) u_{k-1} = 0
            ca.horzcat(Z(n * N, n * N), I_nN),  # velocity box
            ca.horzcat(Z(n * N, n * N), diff),  # acceleration: u_k - u_{k-1} within a h_k
            ca.horzcat(dt_p * I_nN, Z(n * N, n * N)),  # joint positions: q_0 + dt_p z_k
            ca.horzcat(ca.diagcat(*[dt_p * G] * N), Z(N, n * N)),  # RCM cone (linearised)
            ca.horzcat(ca.diagcat(*[dt_p * Jp] * N), Z(3 * N, n * N)),  # tip workspace (linearised)
        ]
        A = ca.vertcat(*rows)

        self.P_sparsity, self.A_sparsity = P.sparsity(), A.sparsity()
        self.n_vars, self.n_rows = 2 * n * N, A.shape[0]
        self._P_map = _AffineMap(ca.vertcat(*P.nonzeros()), ca.vec(M))
        self._A_map = _AffineMap(ca.vertcat(*A.nonzeros()), ca.vertcat(*Jp.nonzeros(), *G.nonzeros()))
        self._g_map = _AffineMap(g, ca.vertcat(lin, u_prev))
        self._Jp_nz = np.array(Jp.sparsity().find())  # column-major positions of Jp's structural nonzeros
        self._G_nz = np.array(G.sparsity().find())

        a_step = np.kron(h, psm.max_acceleration)
        # Terminal rest: the last velocity of the plan is 0 (+-0), so every plan can stop inside the
        # (linearised) limits within the horizon; this gives recursive feasibility, at the price of speeds
        # no higher than a * horizon. Without it the insertion reached 0.1 m/s 14 mm from the workspace
        # edge, where braking takes 25 mm: the QP became infeasible and the filter had to stop it.
        self._v_hi = np.tile(safety.v_max, N)
        if cfg.terminal_rest:
            self._v_hi[-n:] = 0.0
        inf = np.full(N, np.inf)
        self._N = N
        self._a_step = a_step
        self._lower, self._upper = safety.lower, safety.upper
        # Constraint tightening: the linearised cone and workspace rows sit inside the hard limits, so the
        # plan's second-order linearisation error never reaches them (the filter would then cut it). The
        # margin ramps from 0 at the first step to its full size at the last, so that a state already on
        # the hard boundary (after a fallback) has time to move inside and the QP stays feasible.
        ramp = np.arange(N) / max(N - 1, 1)
        self._cos_cone = safety.cos_cone + cfg.cone_margin * ramp
        ws_margin = np.repeat(cfg.workspace_margin_m * ramp, 3)
        self._ws_lower = np.tile(safety.ws_lower, N) + ws_margin
        self._ws_upper = np.tile(safety.ws_upper, N) - ws_margin
        self._inf = inf

    def csc(self, sparsity: ca.Sparsity, nz: NDArray[np.float64]) -> sp.csc_matrix:
        """A scipy CSC matrix with CasADi's (column-compressed) sparsity pattern and these nonzeros."""
        return sp.csc_matrix((nz, np.array(sparsity.row()), np.array(sparsity.colind())), shape=sparsity.shape)

    def evaluate(self, q0: NDArray[np.float64], u_prev: NDArray[np.float64], target: ServoTarget,
                 R0: NDArray[np.float64] | None) -> tuple[NDArray[np.float64], ...]:
        """Nonzeros of P and A, the gradient g and the bounds l, u for this setpoint and target."""
        self._kin_in[:] = q0
        self._kin_eval()
        out = self._kin_out
        n = q0.size
        p0 = out[:3].copy()
        J = out[3:3 + 6 * n].reshape(n, 6).T  # column-major vec(J) back to (6, n)
        Jp, Jw = J[:3], J[3:]
        shaft_cos = float(out[3 + 6 * n])
        grad = out[4 + 6 * n:]
        if target.R_rc is None or R0 is None:
            w_R, e_R0 = 0.0, np.zeros(3)
        else:
            w_R, e_R0 = self.w_orientation, so3_log(target.R_rc @ R0.T)
        M = self.w_position * (Jp.T @ Jp) + w_R * (Jw.T @ Jw)
        lin = self.w_position * (Jp.T @ (p0 - target.p_rc)) - w_R * (Jw.T @ e_R0)
        P_nz = self._P_map(M.ravel(order="F"))
        A_nz = self._A_map(np.concatenate((Jp.ravel(order="F")[self._Jp_nz], grad[self._G_nz])))
        g = self._g_map(np.concatenate((lin, u_prev)))
        N = self._N
        zeros = np.zeros(q0.size * N)
        first = np.concatenate((u_prev, np.zeros(q0.size * (N - 1))))
        lo = np.concatenate((zeros, -self._v_hi, first - self._a_step, np.tile(self._lower - q0, N),
                             self._cos_cone - shaft_cos, self._ws_lower - np.tile(p0, N)))
        hi = np.concatenate((zeros, self._v_hi, first + self._a_step, np.tile(self._upper - q0, N),
                             self._inf, self._ws_upper - np.tile(p0, N)))
        return P_nz, g, A_nz, lo, hi

    def qp(self, q0: NDArray[np.float64], u_prev: NDArray[np.float64], target: ServoTarget,
           R0: NDArray[np.float64] | None) -> QPData:
        P_nz, g, A_nz, lo, hi = self.evaluate(q0, u_prev, target, R0)
        return QPData(self.csc(self.P_sparsity, P_nz), g, self.csc(self.A_sparsity, A_nz), lo, hi)

    def first_velocity(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """u_0 from a solution vector."""
        return x[self.n * self.N: self.n * self.N + self.n]


class MPCController(Controller):
    name = "mpc"

    def __init__(self, psm: PSM, config: ServoConfig) -> None:
        super().__init__(psm, config)
        cfg = config.mpc
        self.problem = MPCProblem(psm, cfg, self.safety, self.dt)
        self.fallback = DLSLaw(psm, config.dls, self.safety.v_max)
        self._solver: osqp.OSQP | None = None
        self._settings = dict(verbose=False, eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel, max_iter=cfg.max_iter,
                              check_termination=cfg.check_termination, polishing=cfg.polishing,
                              warm_starting=True)
        self._cold = True

    def _on_reset(self) -> None:
        self._cold = True
        if self._solver is not None:  # a new start: do not warm-start from the previous run's plan
            self._solver.warm_start(x=np.zeros(self.problem.n_vars))

    def _rotation(self, q: NDArray[np.float64], target: ServoTarget) -> NDArray[np.float64] | None:
        return None if target.R_rc is None else self.safety.tip_pose_rotation(q)

    def _propose(self, q: NDArray[np.float64], qd: NDArray[np.float64], target: ServoTarget) -> Proposal:
        P_nz, g, A_nz, lo, hi = self.problem.evaluate(q, qd, target, self._rotation(q, target))
        if self._solver is None:
            self._solver = osqp.OSQP()
            self._solver.setup(self.problem.csc(self.problem.P_sparsity, P_nz), g,
                               self.problem.csc(self.problem.A_sparsity, A_nz), lo, hi, **self._settings)
        else:
            self._solver.update(Px=P_nz, Ax=A_nz, q=g, l=lo, u=hi)
        # The first solve after a reset has no warm start: allow it more ADMM iterations.
        if self._cold:
            self._solver.update_settings(max_iter=self.config.mpc.cold_start_max_iter)
        res = self._solver.solve(raise_error=False)  # the status is checked below; failures fall back
        if self._cold:
            self._solver.update_settings(max_iter=self.config.mpc.max_iter)
            self._cold = False
        if res.info.status_val == OSQP_SOLVED and np.isfinite(res.x).all():
            return Proposal(self.problem.first_velocity(res.x).copy(), CommandSource.MPC, res.info.status,
                            res.info.iter)
        return Proposal(self.fallback.velocity(q, target), CommandSource.DLS_FALLBACK, res.info.status,
                        res.info.iter)
