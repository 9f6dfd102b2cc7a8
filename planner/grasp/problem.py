"""The grasp optimisation problem in CasADi symbols: variables, parameters, cost terms and constraints.

Built once per PSM and config and parametric in everything that changes between plans (the needle's pose
and geometry, the flip branch, the current joints, the prior and the weights), so one compiled problem
serves every plan; the NLP solver (`planner.grasp.nlp`) and the grid fallback (`planner.grasp.fallback`)
evaluate the *same* expressions.

Variables ``x = (s, roll, tilt, depth, q1..q6, qp1..qp6)``: the grasp parameters, the joints at the grasp
and the joints at the pre-grasp, scaled for the solver by `X_SCALE` (depth in mm, insertion in dm, so every
variable is O(1)). The pre-grasp joints are there because backing the tip off along -z_tip swings the
shaft about the RCM and so changes the wrist angles: a grasp with its wrist near a limit can have an
unreachable pre-grasp (4 % of random needles before they were added).

Objective ``w . (prior NLL, joint margin, distance, manipulability deficit)``:
- prior NLL: `planner.grasp.prior.prior_nll_terms` plus the branch's constant [nats];
- joint margin: ``sum_i hinge(band_i - (q_i - lo_i))^2 + hinge(band_i - (hi_i - q_i))^2) / band_i^2``, zero
  farther than ``band_i = joint_margin_band * (hi_i - lo_i)`` from both limits, 1 per joint at a limit;
- distance: ``sum_i ((q_i - q_current_i) / (hi_i - lo_i))^2``;
- manipulability deficit: ``(hinge(m0 - m) / m0)^2`` with ``m = |det J_w,wrist(q)|``, the volume spanned by
  the roll, wrist-pitch and wrist-yaw axes (from the symbolic geometric Jacobian; it equals
  cos(wrist pitch) for this tool), zero above the threshold m0.

Constraints ``g = 0`` (12 rows): the tool tip at the grasp pose, ``FK(q) = T_rc_needle T_needle_tip(theta)``,
and at the pre-grasp, ``FK(qp) = T_rc_grasp Tz(-backoff)``: each as the position error scaled by
`POSITION_SCALE` and the rotation error ``vee(R_g^T R_fk - R_fk^T R_g) / 2`` (the sine of the angle times
the axis; its spurious zero at a half turn is excluded by the numpy check of every solution). Bounds: s
within the keep-out arcs, |tilt| <= tilt_max, depth range, and the joint limits of q and qp with insertion
>= ``psm.cartesian_lower`` (the RCM rule, 45 mm). The other RCM rule, no goal within 1 mm of the RCM, is
implied: with insertion >= 45 mm the wrist-pitch point is >= 45 - 15.6 = 29.4 mm from the RCM and the tip
within 9.1 mm of it, so >= 20 mm away. The cost terms depend on (theta, q) only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.casadi_fk import fk_expression, jacobian_function
from planner.checks import as_transform, as_vector
from planner.grasp.config import CostWeights
from planner.grasp.params import NeedleGeometry, grasp_pose_terms
from planner.grasp.prior import GraspPrior, prior_nll_terms
from planner.kinematics import PSM

__all__ = ["N_COST_X", "N_Q", "N_THETA", "N_X", "POSITION_SCALE", "X_SCALE", "GraspProblem", "ParamIndex"]

N_THETA = 4
N_Q = 6
N_COST_X = N_THETA + N_Q  # the cost terms' arguments: (theta, q)
N_X = N_COST_X + N_Q
# Scale of each variable for the solver: s, roll, tilt [1]; depth [1e-3 m]; q1, q2 [rad]; insertion
# [0.1 m]; q4..q6 [rad]; the same for the pre-grasp joints. The solver sees x / X_SCALE, all of order 1.
_Q_SCALE = [1.0, 1.0, 0.1, 1.0, 1.0, 1.0]
X_SCALE = np.array([1.0, 1.0, 1.0, 1e-3, *_Q_SCALE, *_Q_SCALE])
# The FK position rows are divided by 1 cm (the needle's scale), so 1 rad and 1 cm weigh alike.
POSITION_SCALE = 0.01
# The roll is bounded to two turns round the prior's mean: the cost is periodic in it, and a bound keeps
# the iterate from drifting through turns. Any roll has an image in that window.
ROLL_WINDOW = 2.0 * math.pi
# Compiled map functions kept for `GraspProblem.cost_terms_many`: one per grid size in use (seed scan,
# fallback grid, a test's brute-force grid, the DLS subset), with room to spare.
_MAX_MAPS = 8


class ParamIndex:
    """Layout of the parameter vector ``p`` of the problem."""

    R_RC_NEEDLE = slice(0, 9)  # rotation of T_rc_needle, row-major
    P_RC_NEEDLE = slice(9, 12)  # [m]
    RADIUS = 12  # [m]
    ARC_ANGLE = 13  # [rad]
    TAIL_END_ANGLE = 14  # [rad]
    FLIP_SIGN = 15  # +1 / -1
    Q_CURRENT = slice(16, 22)
    PRIOR = slice(22, 30)  # GraspPrior.as_vector()
    NLL_OFFSET = 30  # GraspPrior.log_normalizer(flip) [nats]
    WEIGHTS = slice(31, 35)  # CostWeights.as_vector()
    BACKOFF = 35  # pre-grasp distance behind the grasp along -z_tip [m]
    SIZE = 36


@dataclass(frozen=True)
class VariableBounds:
    """Scaled bounds for the solver (``lbx``, ``ubx``) and the unscaled ones."""

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    lbx: NDArray[np.float64]
    ubx: NDArray[np.float64]


class GraspProblem:
    """The symbolic problem and its compiled functions (see the module docstring)."""

    def __init__(self, psm: PSM, joint_margin_band: float, manipulability_threshold: float) -> None:
        self.psm = psm
        self.joint_margin_band = joint_margin_band
        self.manipulability_threshold = manipulability_threshold
        lo = np.array(psm.cartesian_lower, dtype=np.float64)
        hi = np.array(psm.upper, dtype=np.float64)
        self.joint_lower, self.joint_upper = lo, hi
        joint_range = hi - lo
        band = joint_margin_band * joint_range

        xs = ca.SX.sym("xs", N_X)
        x = xs * ca.DM(X_SCALE)
        p = ca.SX.sym("p", ParamIndex.SIZE)
        theta, q, q_pre = x[:N_THETA], x[N_THETA:N_COST_X], x[N_COST_X:]

        T_g = self._grasp_pose(theta, p)
        T_pre = ca.vertcat(ca.horzcat(T_g[:3, :3], T_g[:3, 3] - p[ParamIndex.BACKOFF] * T_g[:3, 2]), T_g[3, :])
        g = ca.vertcat(self._pose_residual(T_g, fk_expression(psm.params, q)),
                       self._pose_residual(T_pre, fk_expression(psm.params, q_pre)))

        prior = [p[ParamIndex.PRIOR][i] for i in range(8)]
        nll = prior_nll_terms(theta[0], theta[1], theta[2], theta[3], prior, ca.cos) + p[ParamIndex.NLL_OFFSET]
        margin = 0
        for i in range(psm.n_joints):
            below = ca.fmax(0.0, band[i] - (q[i] - lo[i]))
            above = ca.fmax(0.0, band[i] - (hi[i] - q[i]))
            margin += (below * below + above * above) / (band[i] * band[i])
        distance = ca.sumsqr((q - p[ParamIndex.Q_CURRENT]) / ca.DM(joint_range))
        J = jacobian_function(psm.params)(q)
        manip = ca.fabs(ca.det(J[3:6, 3:6]))
        deficit = ca.fmax(0.0, manipulability_threshold - manip) / manipulability_threshold
        terms = ca.vertcat(nll, margin, distance, deficit * deficit)
        f = ca.dot(p[ParamIndex.WEIGHTS], terms)

        self.nlp = {"x": xs, "p": p, "f": f, "g": g}
        x_cost = ca.SX.sym("x", N_COST_X)
        xs_of_cost = ca.vertcat(x_cost, ca.SX.zeros(N_Q)) / ca.DM(X_SCALE)
        terms_fn = ca.Function("grasp_terms_scaled", [xs, p], [terms, manip])
        self.terms = ca.Function("grasp_cost_terms", [x_cost, p], terms_fn(xs_of_cost, p),
                                 ["x", "p"], ["terms", "manipulability"])
        self.objective = ca.Function("grasp_objective", [xs, p], [f], ["xs", "p"], ["f"])
        self.constraints = ca.Function("grasp_constraints", [xs, p], [g], ["xs", "p"], ["g"])
        self.grad_objective = ca.Function("grasp_grad_f", [xs, p], [ca.gradient(f, xs)], ["xs", "p"], ["grad_f"])
        self.jac_constraints = ca.Function("grasp_jac_g", [xs, p], [ca.jacobian(g, xs)], ["xs", "p"], ["jac_g"])
        th = ca.SX.sym("theta", N_THETA)
        self.pose = ca.Function("T_rc_grasp", [th, p], [self._grasp_pose(th, p)], ["theta", "p"], ["T_rc_grasp"])
        self._maps: dict[int, ca.Function] = {}

    @staticmethod
    def _pose_residual(T_goal: ca.SX, T_fk: ca.SX) -> ca.SX:
        R_g, p_g = T_goal[:3, :3], T_goal[:3, 3]
        R_fk, p_fk = T_fk[:3, :3], T_fk[:3, 3]
        E = R_g.T @ R_fk
        g_rot = 0.5 * ca.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])
        return ca.vertcat((p_fk - p_g) / POSITION_SCALE, g_rot)

    @staticmethod
    def _grasp_pose(theta: ca.SX, p: ca.SX) -> ca.SX:
        R, pos = grasp_pose_terms(theta[0], theta[1], theta[2], theta[3], p[ParamIndex.FLIP_SIGN],
                                  p[ParamIndex.RADIUS], p[ParamIndex.ARC_ANGLE], p[ParamIndex.TAIL_END_ANGLE],
                                  ca.sin, ca.cos)
        R_nt = ca.vertcat(*[ca.horzcat(*row) for row in R])
        p_nt = ca.vertcat(*pos)
        R_rn = ca.reshape(p[ParamIndex.R_RC_NEEDLE], 3, 3).T
        p_rn = p[ParamIndex.P_RC_NEEDLE]
        return ca.vertcat(ca.horzcat(R_rn @ R_nt, R_rn @ p_nt + p_rn), ca.DM([[0.0, 0.0, 0.0, 1.0]]))

    # --------------------------------------------------------------------------------------- packing

    def pack(self, T_rc_needle: ArrayLike, needle: NeedleGeometry, flip: bool, q_current: ArrayLike,
             prior: GraspPrior, weights: CostWeights, backoff: float) -> NDArray[np.float64]:
        """The parameter vector ``p`` (`ParamIndex`) of one plan and branch."""
        T = as_transform(T_rc_needle, "T_rc_needle")
        qc = as_vector(q_current, self.psm.n_joints, "q_current")
        p = np.empty(ParamIndex.SIZE)
        p[ParamIndex.R_RC_NEEDLE] = T[:3, :3].reshape(-1)
        p[ParamIndex.P_RC_NEEDLE] = T[:3, 3]
        p[ParamIndex.RADIUS] = needle.radius
        p[ParamIndex.ARC_ANGLE] = needle.arc_angle
        p[ParamIndex.TAIL_END_ANGLE] = needle.tail_end_angle
        p[ParamIndex.FLIP_SIGN] = -1.0 if flip else 1.0
        p[ParamIndex.Q_CURRENT] = qc
        p[ParamIndex.PRIOR] = prior.as_vector()
        p[ParamIndex.NLL_OFFSET] = prior.log_normalizer(flip)
        p[ParamIndex.WEIGHTS] = weights.as_vector()
        p[ParamIndex.BACKOFF] = backoff
        return p

    def bounds(self, s_range: tuple[float, float], roll_center: float, tilt_max: float,
               depth_range: tuple[float, float]) -> VariableBounds:
        """Variable bounds: s in `s_range`, roll within `ROLL_WINDOW` of `roll_center`, the tilt, the depth,
        and the joint limits with the RCM rule (grasp and pre-grasp joints)."""
        lower = np.r_[s_range[0], roll_center - ROLL_WINDOW, -tilt_max, depth_range[0], self.joint_lower,
                      self.joint_lower]
        upper = np.r_[s_range[1], roll_center + ROLL_WINDOW, tilt_max, depth_range[1], self.joint_upper,
                      self.joint_upper]
        return VariableBounds(lower, upper, lower / X_SCALE, upper / X_SCALE)

    # ----------------------------------------------------------------------------------- evaluation

    def cost_terms(self, theta: ArrayLike, q: ArrayLike, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """The four unweighted cost terms (prior NLL, margin, distance, manipulability deficit) at one point."""
        x = np.r_[np.asarray(theta, dtype=np.float64), np.asarray(q, dtype=np.float64)]
        return np.asarray(self.terms(x, p)[0]).reshape(-1)

    def cost_terms_many(self, X: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
        """The cost terms (N, 4) at N points `X` (N, 10) = (theta, q), in one call of a map compiled per N
        (the grids have fixed sizes; the cache keeps the last `_MAX_MAPS` sizes)."""
        n = X.shape[0]
        fn = self._maps.pop(n, None)
        if fn is None:
            fn = self.terms.map(n)
        self._maps[n] = fn  # most recently used last
        while len(self._maps) > _MAX_MAPS:
            self._maps.pop(next(iter(self._maps)))
        return np.asarray(fn(X.T, p)[0]).T

    def manipulability(self, q: ArrayLike) -> float:
        """``|det J_w,wrist(q)|``, the wrist manipulability that the deficit term uses."""
        x = np.r_[np.zeros(N_THETA), np.asarray(q, dtype=np.float64)]
        p = np.ones(ParamIndex.SIZE)  # any p with non-zero spreads: m depends on q only
        return float(self.terms(x, p)[1])
