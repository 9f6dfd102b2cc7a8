"""Joint-velocity MPC: formulated in CasADi from the symbolic FK, solved by OSQP updated in place.

The formulation is documented on `MPCProblem`; `MPCController` solves it with `servo.qp.InPlaceQP` at the
control rate, falls back to the DLS law for any step OSQP does not solve, and passes every command
through the safety filter.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from planner.casadi_fk import fk_expression, jacobian_function
from planner.frames import so3_log
from planner.kinematics import PSM
from servo.config import MPCConfig, ServoConfig
from servo.controller import Controller, Proposal
from servo.dls import DLSLaw
from servo.jerk import JerkLimiter
from servo.qp import OSQP_INFTY, InPlaceQP, osqp_settings
from servo.safety import SafetyFilter
from servo.stop_guard import StopGuard
from servo.types import CommandSource, ServoTarget

# Sizes on which OSQP's tolerance acts for the cone [cos] and workspace [m] rows: eps 1e-3 of them is
# 1e-5, a tenth of the default cone and workspace margins (1e-4), so an inexact solve stays inside.
_CONE_SCALE = 0.01
_WORKSPACE_SCALE_M = 0.01
# A row within this many eps_abs of a bound (in the rows' scaled units) counts as active
# (ServoCommand.active_rows): a 'solved' ADMM iterate meets its bounds to eps_abs, so 10 eps_abs separates
# rows held at a bound from free ones without counting the solver's slack.
ACTIVE_TOL_EPS = 10.0
# Share of the acceleration limit the plan's steps after the first may use (see MPCProblem.__init__).
_PLAN_ACCEL_SHARE = 0.9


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
    from the setpoint q_0 and the joint velocities u_k of step k, with ``dq_1 = h_0 u_0`` and the
    trapezoid ``dq_{k+1} = dq_k + h_k (u_{k-1} + u_k) / 2`` as equality rows. The first step lasts one
    control period (the command that is applied before the next solve), the others ``dt_p`` ("move
    blocking"), so 10 steps look ~0.2 s ahead at 1 kHz.

    Cost, in integral form (each term times its step length, so weights do not depend on h):
      ``h_k (w_p |Jp u_k - v*_k|^2 + w_R |Jw u_k - w*_k|^2 + w_v |u_k|^2) + w_a |u_k - u_{k-1}|^2 / h_k``
    where ``v*_k = v_goal - (r_0 / tau) exp(-t_k / tau)`` is the tip velocity of the reference error decay
    (``r_0`` = tip minus goal) about the goal's constant-velocity prediction (``v_goal`` =
    `ServoTarget.v_rc`, 0 for a still goal; issue 16) and ``w*_k`` its rotational twin. Unconstrained and
    without the small regularisers, the first move is the DLS law with gain 1/tau: the ablation then compares constraint
    handling, not tuning. (Tracking positions instead made the receding horizon overshoot, since the
    horizon is shorter than the braking time.)

    Rows: velocity box (terminal rest), acceleration ``|u_k - u_{k-1}| <= a h_k`` (``u_{-1}`` = setpoint
    velocity), joint limits on ``q_0 + dq_k`` (insertion >= RCM rule), the linearised RCM cone
    ``cos q1 cos q2 >= cos(half angle)`` and the linearised tip box, each row scaled so that OSQP's
    tolerance means the same in every row. Jp, Jw (symbolic Jacobians of the CasADi FK) and the cone
    gradient are taken at the setpoint. The position-type rows are relaxed, only as far as needed, to
    contain the plan that brakes every joint at its limit, so the QP is feasible for every state the
    safety filter can produce.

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
        # Displacement over step k: h_k u_0 for the first (the command, held for one period), then the
        # trapezoid h_k (u_{k-1} + u_k) / 2: between two blocks the executed velocity ramps at the
        # acceleration limit, it does not jump. (Holding u_k for dt_p underestimated a braking distance by
        # ~v dt_p / 2, 0.36 mm at the insertion's 0.036 m/s: more than the margins, and the filter cut
        # the command at the workspace boundary.)
        self._trapezoid = trap = np.diag(np.concatenate(([h[0]], 0.5 * h[1:]))) + np.diag(0.5 * h[1:], k=-1)
        step = ca.sparsify(ca.DM(np.kron(trap / dt_p, I_n)))
        rows = [
            ca.horzcat(diff, -step),  # dynamics: z_k - z_{k-1} = displacement over step k-1 / dt_p
            ca.horzcat(Z(n * N, n * N), I_nN),  # velocity box
            ca.horzcat(Z(n * N, n * N), diff),  # acceleration: u_k - u_{k-1} within a h_k (times a share)
            ca.horzcat(dt_p * I_nN, Z(n * N, n * N)),  # joint positions: q_0 + dt_p z_k
            ca.horzcat(ca.diagcat(*[dt_p * G] * N), Z(N, n * N)),  # RCM cone (linearised)
            ca.horzcat(ca.diagcat(*[dt_p * Jp] * N), Z(3 * N, n * N)),  # tip workspace (linearised)
        ]
        # Row scaling: OSQP stops when every row is met to eps_abs (+ eps_rel) in the row's own units, so
        # each row is divided by the size on which that tolerance should act: velocity-type rows (dynamics,
        # velocity, acceleration) by the joint's velocity limit, so eps = 1e-3 is the safety filter's trim
        # size (TRIM_FRACTION); joint-position rows by v_max T (T the horizon); cone and workspace rows by
        # `_CONE_SCALE` and `_WORKSPACE_SCALE_M`. Unscaled, eps 1e-3 allowed 1e-3 m/s on the insertion's
        # 2e-4 m/s acceleration band and 1 mm on the tip box, and the filter had to cut the command.
        v_max = safety.v_max
        r_vel = np.tile(1.0 / v_max, N)
        # (v_max T rather than v_max dt_p keeps |A x| <= ~1, so eps_rel does not loosen every row.)
        T = float(np.sum(h))
        r = np.concatenate((r_vel, r_vel, r_vel, r_vel / T, np.full(N, 1.0 / _CONE_SCALE),
                            np.full(3 * N, 1.0 / _WORKSPACE_SCALE_M)))
        A = ca.mtimes(ca.sparsify(ca.DM(sp.diags(r).toarray())), ca.vertcat(*rows))

        self.P_sparsity, self.A_sparsity = P.sparsity(), A.sparsity()
        self.n_vars, self.n_rows = 2 * n * N, A.shape[0]
        self._P_map = _AffineMap(ca.vertcat(*P.nonzeros()), ca.vec(M))
        self._A_map = _AffineMap(ca.vertcat(*A.nonzeros()), ca.vertcat(*Jp.nonzeros(), *G.nonzeros()))
        self._g_map = _AffineMap(g, ca.vertcat(lin, u_prev))
        self._Jp_nz = np.array(Jp.sparsity().find())  # column-major positions of Jp's structural nonzeros
        self._G_nz = np.array(G.sparsity().find())

        # Acceleration bands: the command (step 0) may use the full limit; the later steps plan with
        # `_PLAN_ACCEL_SHARE` of it, so that the next solve, whose 20 ms blocks start 1 ms later, can always
        # brake at least as hard as this plan did. At the full limit each re-plan of a braking approach lost
        # ~a dt dt_p / 2 = 2 um of stopping distance, and riding a workspace edge reached it in ~170 steps.
        a_share = np.full(N, _PLAN_ACCEL_SHARE)
        a_share[0] = 1.0
        a_step = np.kron(h * a_share, psm.max_acceleration)
        # Terminal rest: the last velocity of the plan is 0 (+-0), so every plan can stop inside the
        # (linearised) limits within the horizon; this gives recursive feasibility, at the price of speeds
        # no higher than a * horizon. Without it the insertion reached 0.1 m/s 14 mm from the workspace
        # edge, where braking takes 25 mm: the QP became infeasible and the filter had to stop it.
        v_hi = np.tile(safety.v_max, N)
        self._terminal_rest = cfg.terminal_rest
        if cfg.terminal_rest:
            v_hi[-n:] = 0.0
        # Rest is only reachable if the setpoint velocity can be braked to 0 within the horizon: after a
        # DLS fallback the insertion can be faster than a * T = 0.036 m/s, and the QP was then infeasible
        # for ~150 steps in a row, each running OSQP to max_iter. Above that speed the terminal bound is
        # relaxed to |u_prev| - a (T - h_0 / 2): the plan must then slow down by at least a h_0 / 2 in the
        # first step (a band of a h_0 / 2 stays open for ADMM), so the speed falls until rest is reachable
        # again and can never ratchet up. Below it the bound is 0, as before.
        self._brake_reach = psm.max_acceleration * (float(np.sum(h * a_share)) - 0.5 * h[0])
        self._v_max = safety.v_max
        # The braking plan (every joint decelerating at its limit from the setpoint velocity) satisfies the
        # velocity, acceleration and (relaxed) terminal rows; its velocity at step k has magnitude
        # max(|u_prev| - (a-band_0 + .. + a-band_k), 0), and its displacements follow the trapezoid rows.
        self._brake_drop = np.cumsum(h * a_share)[:, None] * psm.max_acceleration[None, :]  # (N, n)
        # Jerk-bounded setpoints (servo.jerk): the plan's acceleration over step k >= 1 stays within what the
        # jerk limit can reach from the setpoint's acceleration by the end of that step, a_prev +- j t_k,
        # inside the acceleration bands. Bounds of the acceleration rows only (no new rows: a jerk row at
        # the first step is ~1e-5 of the velocity range wide, below OSQP's tolerance). The limiter after
        # the solve keeps the exact bound; this keeps the plan close to what the limiter will let through,
        # so the MPC does not plan a braking it cannot have.
        self._h = h
        self._a_band = (h * a_share)[:, None] * psm.max_acceleration[None, :] / h[:, None]  # (N, n) [rad/s^2]
        self._j_reach = None if cfg.jerk_limit_scale is None else (
            np.cumsum(h)[:, None] * (cfg.jerk_limit_scale * psm.max_jerk)[None, :])  # (N, n) [rad/s^2]
        self._lower, self._upper = safety.lower, safety.upper
        # Constraint tightening: the linearised cone and workspace rows sit inside the hard limits, so the
        # plan's linearisation and move-blocking errors never reach them (the filter would then cut it).
        # The full margin applies from the first step (it used to ramp from 0 so that a state on the hard
        # boundary kept the QP feasible; the braking-plan relaxation in `evaluate` now does that).
        self._cos_cone = np.full(N, safety.cos_cone + cfg.cone_margin)
        self._ws_lower = safety.ws_lower + cfg.workspace_margin_m  # (3,), for every step
        self._ws_upper = safety.ws_upper - cfg.workspace_margin_m

        # Bounds, preallocated; the row blocks in A's order. Constant parts are written once.
        nN = n * N
        self._lo, self._hi = np.zeros(self.n_rows), np.zeros(self.n_rows)
        self._lo[nN:2 * nN], self._hi[nN:2 * nN] = -v_hi * r_vel, v_hi * r_vel
        self._lo[2 * nN:3 * nN], self._hi[2 * nN:3 * nN] = -a_step * r_vel, a_step * r_vel
        self._hi[4 * nN:4 * nN + N] = OSQP_INFTY  # cone rows: lower bound only
        blk = (slice(nN, 2 * nN), slice(2 * nN, 3 * nN), slice(3 * nN, 4 * nN), slice(4 * nN, 4 * nN + N),
               slice(4 * nN + N, 4 * nN + 4 * N))
        self._lo_v, self._lo_a, self._lo_q, self._lo_c, self._lo_w = (self._lo[s] for s in blk)
        self._hi_v, self._hi_a, self._hi_q, _, self._hi_w = (self._hi[s] for s in blk)
        self._a_first = psm.max_acceleration * dt  # the first step's band, |u_0 - u_prev| <= a h_0
        self._r_vel = 1.0 / v_max  # row scales of one step's velocity-type rows
        self._r_q = (1.0 / (v_max * T))[None, :]  # (1, n) joint-position rows
        self._theta_A = np.zeros(self._A_map.K.shape[1])
        self._theta_g = np.zeros(2 * n)
        # A moving goal adds -2 h_k w_p Jp^T v_goal / s to step k's gradient (the v_goal part of v*_k), a
        # turning one -2 h_k w_R Jw^T w_goal / s (the w_goal part of w*_k).
        self._goal_velocity_weights = -2.0 * h / s
        # The rows counted by `ServoCommand.active_rows`: the limits of the arm's space (velocity box but its
        # terminal-rest step, joints, cone, workspace). Not the dynamics equalities nor terminal rest, and
        # not the acceleration rows: they bind in every transient, and with jerk bands the first step's
        # always, so they would say nothing about where the arm is.
        limit_rows = np.zeros(self.n_rows, dtype=bool)
        limit_rows[nN:2 * nN - n] = True
        limit_rows[3 * nN:] = True
        self.limit_rows = limit_rows
        self.active_tol = ACTIVE_TOL_EPS * cfg.eps_abs

    def csc(self, sparsity: ca.Sparsity, nz: NDArray[np.float64]) -> sp.csc_matrix:
        """A scipy CSC matrix with CasADi's (column-compressed) sparsity pattern and these nonzeros."""
        return sp.csc_matrix((nz, np.array(sparsity.row()), np.array(sparsity.colind())), shape=sparsity.shape)

    def evaluate(self, q0: NDArray[np.float64], u_prev: NDArray[np.float64], target: ServoTarget,
                 R0: NDArray[np.float64] | None, a_prev: NDArray[np.float64] | None = None
                 ) -> tuple[NDArray[np.float64], ...]:
        """Nonzeros of P and A, the gradient g and the bounds l, u for this setpoint and target; `a_prev`, the
        setpoint's acceleration, narrows the acceleration bands when `jerk_limit_scale` is set.

        The bound arrays are views of buffers reused by the next call (OSQP copies them on update).
        """
        self._kin_in[:] = q0
        self._kin_eval()
        out = self._kin_out
        n, N = self.n, self.N
        p0 = out[:3]
        J = out[3:3 + 6 * n].reshape(n, 6).T  # column-major vec(J) back to (6, n)
        Jp = J[:3]
        shaft_cos = out[3 + 6 * n]
        grad = out[4 + 6 * n:]
        Jw = None
        if target.R_rc is None or R0 is None:
            M = self.w_position * (Jp.T @ Jp)
            lin = self.w_position * (Jp.T @ (p0 - target.p_rc))
        else:
            Jw, e_R0 = J[3:], so3_log(target.R_rc @ R0.T)
            M = self.w_position * (Jp.T @ Jp) + self.w_orientation * (Jw.T @ Jw)
            lin = self.w_position * (Jp.T @ (p0 - target.p_rc)) - self.w_orientation * (Jw.T @ e_R0)
        P_nz = self._P_map(M.ravel(order="F"))
        theta = self._theta_A
        n_jp = self._Jp_nz.size
        theta[:n_jp] = Jp.ravel(order="F")[self._Jp_nz]
        theta[n_jp:] = grad[self._G_nz]
        A_nz = self._A_map(theta)
        self._theta_g[:n] = lin
        self._theta_g[n:] = u_prev
        g = self._g_map(self._theta_g)
        if target.v_rc is not None:  # a still goal leaves the gradient exactly as it was
            g[n * N:] += np.kron(self._goal_velocity_weights, self.w_position * (Jp.T @ target.v_rc))
        if target.w_rc is not None and Jw is not None:  # only a goal with a rotation turns
            g[n * N:] += np.kron(self._goal_velocity_weights, self.w_orientation * (Jw.T @ target.w_rc))

        # Displacements of the braking plan (N, n): the position rows are relaxed to contain it, so the QP
        # is feasible by construction. The relaxation is zero unless the setpoint is already at a
        # (linearised) boundary moving outward, where it was infeasible (~7 % of the bench's steps, each
        # a max_iter solve and a fallback); the safety filter keeps the hard limits in every case.
        r_v = self._r_vel
        if self._j_reach is None or a_prev is None:
            speed = np.maximum(np.abs(u_prev) - self._brake_drop, 0.0)
            if self._terminal_rest:
                self._hi_v[-n:] = np.minimum(np.maximum(np.abs(u_prev) - self._brake_reach, 0.0), self._v_max) * r_v
            self._lo_a[:n] = (u_prev - self._a_first) * r_v
            self._hi_a[:n] = (u_prev + self._a_first) * r_v
        else:
            speed = self._jerk_bands(u_prev, a_prev)
        if self._terminal_rest:
            self._lo_v[-n:] = -self._hi_v[-n:]
        dq_b = np.cumsum(self._trapezoid @ np.copysign(speed, u_prev), axis=0)
        np.multiply(np.minimum(self._lower - q0, dq_b), self._r_q, out=self._lo_q.reshape(N, n))
        np.multiply(np.maximum(self._upper - q0, dq_b), self._r_q, out=self._hi_q.reshape(N, n))
        np.minimum(self._cos_cone - shaft_cos, dq_b @ grad, out=self._lo_c)
        self._lo_c *= 1.0 / _CONE_SCALE
        tip_b = dq_b @ Jp.T  # (N, 3) linearised tip displacement of the braking plan
        lo_w, hi_w = self._lo_w.reshape(N, 3), self._hi_w.reshape(N, 3)
        np.minimum(self._ws_lower - p0, tip_b, out=lo_w)
        np.maximum(self._ws_upper - p0, tip_b, out=hi_w)
        lo_w *= 1.0 / _WORKSPACE_SCALE_M
        hi_w *= 1.0 / _WORKSPACE_SCALE_M
        return P_nz, g, A_nz, self._lo, self._hi

    def _jerk_bands(self, u_prev: NDArray[np.float64], a_prev: NDArray[np.float64]) -> NDArray[np.float64]:
        """Write the jerk-reachable acceleration bands (and the terminal-rest bound they allow); return the
        braking plan's speeds (N, n) within them (the position rows are relaxed to contain that plan)."""
        n, h = self.n, self._h
        reach = self._j_reach
        lo = np.maximum(-self._a_band, a_prev[None, :] - reach)
        hi = np.minimum(self._a_band, a_prev[None, :] + reach)
        lo = np.minimum(lo, hi)  # a_prev beyond a later step's share: that step may only come back toward it
        r_v = self._r_vel
        self._lo_a[:] = (lo * h[:, None] * r_v).ravel()
        self._hi_a[:] = (hi * h[:, None] * r_v).ravel()
        self._lo_a[:n] += u_prev * r_v  # step 0's row is u_0 itself (u_{-1} = u_prev)
        self._hi_a[:n] += u_prev * r_v
        # Braking: the acceleration most against the motion in each step's band.
        toward_rest = np.where(u_prev >= 0.0, lo, -hi)  # (N, n), as a signed rate of |u|
        speed_free = np.abs(u_prev)[None, :] + np.cumsum(toward_rest * h[:, None], axis=0)
        if self._terminal_rest:  # as without jerk: a band of a h_0 / 2 left open for ADMM
            end = speed_free[-1] + 0.5 * h[0] * self._a_band[0]
            self._hi_v[-n:] = np.minimum(np.maximum(end, 0.0), self._v_max) * r_v
        return np.maximum(speed_free, 0.0)

    def qp(self, q0: NDArray[np.float64], u_prev: NDArray[np.float64], target: ServoTarget,
           R0: NDArray[np.float64] | None, a_prev: NDArray[np.float64] | None = None) -> QPData:
        P_nz, g, A_nz, lo, hi = self.evaluate(q0, u_prev, target, R0, a_prev)
        return QPData(self.csc(self.P_sparsity, P_nz), g, self.csc(self.A_sparsity, A_nz), lo.copy(), hi.copy())

    def first_velocity(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """u_0 from a solution vector."""
        return x[self.n * self.N: self.n * self.N + self.n]

    def second_velocity(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """u_1 (u_0 if the horizon has one step) from a solution vector."""
        k = min(1, self.N - 1)
        return x[self.n * (self.N + k): self.n * (self.N + k + 1)]


class MPCController(Controller):
    name = "mpc"

    def __init__(self, psm: PSM, config: ServoConfig) -> None:
        super().__init__(psm, config)
        cfg = config.mpc
        self.problem = MPCProblem(psm, cfg, self.safety, self.dt)
        self.fallback = DLSLaw(psm, config.dls, self.safety.v_max)
        self._qp = InPlaceQP(osqp_settings(cfg))
        self._cold = True
        # A, with the sparsity OSQP was set up on; its nonzeros are replaced each step (active rows).
        self._A = self.problem.csc(self.problem.A_sparsity, np.zeros(self.problem.A_sparsity.nnz()))
        # Jerk-bounded setpoints (servo.jerk): every proposal, the fallback's and the hold's too.
        self.jerk = None if cfg.jerk_limit_scale is None else JerkLimiter(
            psm.max_acceleration, cfg.jerk_limit_scale * psm.max_jerk, self.dt)
        self._v_aim = self.safety.v_max - (0.0 if self.jerk is None else self.jerk.j_max * self.dt ** 2)
        self.stop_guard = None if self.jerk is None or not cfg.stop_guard else StopGuard(
            self.jerk, self.safety.lower, self.safety.upper, self.safety.violation)

    def _on_reset(self) -> None:
        self._cold = True
        self._qp.cold_start(self.problem.n_vars, self.problem.n_rows)  # a new start: not the previous run's plan

    def _rotation(self, q: NDArray[np.float64], target: ServoTarget) -> NDArray[np.float64] | None:
        return None if target.R_rc is None else self.safety.tip_pose_rotation(q)

    def _propose(self, q: NDArray[np.float64], qd: NDArray[np.float64], target: ServoTarget) -> Proposal:
        P_nz, g, A_nz, lo, hi = self.problem.evaluate(q, qd, target, self._rotation(q, target), self._qdd)
        if self._qp.is_setup:  # in place: the sparsity never changes (bounds within +-OSQP_INFTY, see MPCProblem)
            self._qp.update(P_nz, g, A_nz, lo, hi)
        else:
            self._qp.setup(self.problem.csc(self.problem.P_sparsity, P_nz), g,
                           self.problem.csc(self.problem.A_sparsity, A_nz), lo, hi)
        # The first solve after a reset has no warm start: allow it more ADMM iterations.
        sol = self._qp.solve(self.config.mpc.cold_start_max_iter if self._cold else None)
        self._cold = False
        if sol.solved:
            u0 = self.problem.first_velocity(sol.x)
            if np.isfinite(u0).all():
                # With jerk bands the first step's band (j dt^2) is below OSQP's tolerance, so u_0 is only
                # known to it; the plan's intent is its velocity at the end of the next step, reachable from
                # the present acceleration within the jerk limit, and the limiter heads there.
                intent = u0 if self.jerk is None else self.problem.second_velocity(sol.x)
                return Proposal(self._smooth(intent.copy()), CommandSource.MPC, sol.status, sol.iterations,
                                self._active_rows(sol.x, A_nz, lo, hi))
        qd_fallback = self._smooth(self.fallback.velocity(q, target))
        return Proposal(qd_fallback, CommandSource.DLS_FALLBACK, sol.status, sol.iterations)

    def _smooth(self, qd: NDArray[np.float64]) -> NDArray[np.float64]:
        """The proposal through the jerk limiter, when one is configured (a non-finite one is left to the
        safety filter, which brakes)."""
        if self.jerk is None or not np.isfinite(qd).all():
            return qd
        # Aimed inside the velocity limit by the limiter's largest one-period overshoot (j dt^2), so that
        # the filter need never trim the limited command there: a trim of 1e-3 v_max in one tick would be a
        # jerk spike of ~12x the limit at 500 Hz.
        v = self.jerk.next_velocity(self._qd, self._qdd, np.clip(qd, -self._v_aim, self._v_aim))
        return v if self.stop_guard is None else self.stop_guard.apply(self._q, self._qd, self._qdd, v)

    def _active_rows(self, x: NDArray[np.float64], A_nz: NDArray[np.float64], lo: NDArray[np.float64],
                     hi: NDArray[np.float64]) -> int:
        """Limit rows (`MPCProblem.limit_rows`) within `MPCProblem.active_tol` of a bound at the solution."""
        self._A.data[:] = A_nz
        Ax = self._A @ x
        tol = self.problem.active_tol
        active = self.problem.limit_rows & ((Ax - lo <= tol) | (hi - Ax <= tol))
        return int(np.count_nonzero(active))

    def _brake_velocity(self) -> NDArray[np.float64]:
        """The hold: rest, through the jerk limiter when one is configured (a ramped deceleration, no a / dt
        spike); without, rest, which the filter brakes to at the acceleration limits."""
        return self._smooth(super()._brake_velocity())
