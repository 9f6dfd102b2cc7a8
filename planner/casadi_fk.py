"""Symbolic forward kinematics of the PSM in CasADi, built from the same `PSMParams` and MDH formula.

The PyPI wheel of Pinocchio has no ``pinocchio.casadi``, so the MPC and the grasp optimiser take their
symbolic FK and Jacobians from here (docs/stack.md).
"""

from __future__ import annotations

import casadi as ca

from planner.mdh import link_entries
from planner.psm_params import PSMParams


def _matrix(rows: list[list[object]]) -> ca.SX:
    return ca.vertcat(*[ca.horzcat(*r) for r in rows])


def fk_expression(params: PSMParams, q: ca.SX) -> ca.SX:
    """``T_rc_tip`` (4x4 SX) as an expression of the symbolic joint vector `q` (n x 1 SX)."""
    T = ca.SX.eye(4)
    for i, spec in enumerate(params.joints):
        T = T @ _matrix(link_entries(spec, q[i], ca.sin, ca.cos))
    R_6_tip = ca.DM(params.R_6_tip)
    return ca.vertcat(ca.horzcat(T[:3, :3] @ R_6_tip, T[:3, 3]), ca.DM([[0.0, 0.0, 0.0, 1.0]]))


def fk_function(params: PSMParams) -> ca.Function:
    """``fk(q) -> T_rc_tip``, a compiled CasADi function of an (n,) joint vector."""
    q = ca.SX.sym("q", params.n_joints)
    return ca.Function("psm_fk", [q], [fk_expression(params, q)], ["q"], ["T_rc_tip"])


def jacobian_function(params: PSMParams) -> ca.Function:
    """``jac(q) -> J`` (6 x n): the geometric Jacobian ``[v_tip; omega]`` in ``/rc``, derived symbolically.

    The linear rows are d p / d q. The angular rows come from ``skew(omega) = dR/dq_i R^T``, which CasADi
    differentiates exactly; no hand-written cross products, so this is an independent check of
    `PSM.jacobian`.
    """
    q = ca.SX.sym("q", params.n_joints)
    T = fk_expression(params, q)
    p = T[:3, 3]
    R = T[:3, :3]
    Jv = ca.jacobian(p, q)
    cols = []
    for i in range(params.n_joints):
        dR = ca.jacobian(ca.reshape(R, 9, 1), q[i])
        W = ca.reshape(dR, 3, 3) @ R.T
        cols.append(ca.vertcat(W[2, 1], W[0, 2], W[1, 0]))
    Jw = ca.horzcat(*cols)
    return ca.Function("psm_jacobian", [q], [ca.vertcat(Jv, Jw)], ["q"], ["J"])
