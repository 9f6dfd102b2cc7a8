"""The MPC's QP: a second solver agrees, the unconstrained closed form agrees, KKT holds at a limit."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from planner.kinematics import PSM
from servo.config import MPCConfig, SafetyConfig, ServoConfig
from servo.dls import dls_velocity
from servo.mpc import MPCController
from servo.types import ServoTarget

TIGHT = MPCConfig(eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=100_000)


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def _solve_osqp(qp, eps: float = 1e-10):
    s = osqp.OSQP()
    s.setup(qp.P, qp.g, qp.A, qp.lower, qp.upper, verbose=False, eps_abs=eps, eps_rel=eps, polishing=True,
            max_iter=200_000)
    res = s.solve(raise_error=False)
    assert res.info.status_val == 1, res.info.status
    return res


def _full(P: sp.csc_matrix) -> np.ndarray:
    return (P + sp.triu(P, 1).T).toarray()


def _transient_qp(psm: PSM):
    mpc = MPCController(psm, ServoConfig(mpc=TIGHT))
    q = psm.q_home + np.array([0.1, -0.05, 0.0, 0.3, 0.2, -0.1])
    qd = np.array([0.05, 0.0, -0.01, 0.0, 0.1, 0.0])
    return mpc.problem.qp(q, qd, ServoTarget.position([-0.03, 0.02, -0.15]), None)


def test_qp_matches_qpoases(psm: PSM) -> None:
    """The same P, g, A, l, u solved by OSQP and by qpOASES (CasADi's conic): equal to 1e-5."""
    qp = _transient_qp(psm)
    x_osqp = _solve_osqp(qp).x
    H = ca.DM(_full(qp.P))
    A = ca.DM(qp.A.toarray())
    solver = ca.conic("qp", "qpoases", {"h": H.sparsity(), "a": A.sparsity()}, {"printLevel": "none"})
    big = 1e20
    sol = solver(h=H, g=qp.g, a=A, lba=np.maximum(qp.lower, -big), uba=np.minimum(qp.upper, big))
    assert solver.stats()["success"]
    x_qpoases = np.array(sol["x"]).ravel()
    # The displacement part z is determined by u through the equality rows; compare everything.
    np.testing.assert_allclose(x_osqp, x_qpoases, atol=1e-5)
    active = np.isclose(qp.A @ x_osqp, qp.lower, atol=1e-8) | np.isclose(qp.A @ x_osqp, qp.upper, atol=1e-8)
    n_eq = int(np.sum(qp.lower == qp.upper))
    assert active.sum() > n_eq  # a genuinely constrained instance (acceleration rows are active)


def test_unconstrained_first_move_is_the_least_squares_answer(psm: PSM) -> None:
    """With no inequality active, u equals the stacked least-squares solution built from the definition.

    Terminal rest is off here: it is an equality on u_{N-1} that the closed form below does not model.
    """
    cfg = ServoConfig(mpc=dataclasses.replace(TIGHT, terminal_rest=False))
    mpc = MPCController(psm, cfg)
    q = psm.q_home + np.array([0.05, 0.05, 0.01, 0.0, 0.1, 0.0])
    p_goal = psm.fk(q)[:3, 3] + np.array([0.0005, -0.0003, 0.0004])
    tau = cfg.mpc.time_constant_s
    # Start already moving at the DLS velocity, so that the plan needs only small accelerations.
    J = psm.jacobian(q)[:3]
    r0 = psm.fk(q)[:3, 3] - p_goal
    u_prev = dls_velocity(J, -r0, 1e-9, 1.0 / tau)
    qp = mpc.problem.qp(q, u_prev, ServoTarget.position(p_goal), None)
    res = _solve_osqp(qp)
    Ax = qp.A @ res.x
    eq = qp.lower == qp.upper
    inside = (Ax > qp.lower + 1e-9) & (Ax < qp.upper - 1e-9)
    assert np.all(inside | eq), "the instance must have no active inequality"

    # Independent closed form: variables u_0..u_{N-1}; rows sqrt(h w_p)(J u_k - v*_k), sqrt(h w_v) u_k,
    # sqrt(w_a / h)(u_k - u_{k-1}) with u_{-1} = u_prev.
    m, n, N = cfg.mpc, psm.n_joints, cfg.mpc.horizon
    h = np.full(N, cfg.dt * m.prediction_periods)
    h[0] = cfg.dt
    t = np.concatenate(([0.0], np.cumsum(h)[:-1]))
    rows, rhs = [], []
    for k in range(N):
        v_star = -(r0 / tau) * np.exp(-t[k] / tau)
        blk = np.zeros((3, n * N))
        blk[:, k * n:(k + 1) * n] = J
        rows.append(np.sqrt(h[k] * m.w_position) * blk)
        rhs.append(np.sqrt(h[k] * m.w_position) * v_star)
        reg = np.zeros((n, n * N))
        reg[:, k * n:(k + 1) * n] = np.eye(n)
        rows.append(np.sqrt(h[k] * m.w_velocity) * reg)
        rhs.append(np.zeros(n))
        acc = reg.copy()
        if k > 0:
            acc[:, (k - 1) * n:k * n] = -np.eye(n)
        rows.append(np.sqrt(m.w_acceleration / h[k]) * acc)
        rhs.append(np.sqrt(m.w_acceleration / h[k]) * (u_prev if k == 0 else np.zeros(n)))
    u_ls = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    u_mpc = res.x[n * N:]
    np.testing.assert_allclose(u_mpc, u_ls, atol=1e-6 * max(1.0, np.abs(u_ls).max()))
    np.testing.assert_allclose(mpc.problem.first_velocity(res.x), u_ls[:n], atol=1e-7)


def test_kkt_at_an_active_joint_limit(psm: PSM) -> None:
    """Pitch near its upper limit, target beyond it: the pitch limit row is active and KKT holds.

    The workspace box is widened so that only the joint limit can bind (at 53 deg of pitch the default box
    edge is near).
    """
    wide = SafetyConfig(workspace_lower_rc=(-0.3, -0.3, -0.3), workspace_upper_rc=(0.3, 0.3, -0.01))
    mpc = MPCController(psm, ServoConfig(mpc=TIGHT, safety=wide))
    q = psm.q_home.copy()
    q[1] = psm.upper[1] - 2e-4
    target = ServoTarget.position(psm.fk(np.array([0.0, psm.upper[1] + 0.2, 0.12, 0, 0, 0]))[:3, 3])
    qp = mpc.problem.qp(q, np.zeros(6), target, None)
    res = _solve_osqp(qp)
    x, y = res.x, res.y
    P = _full(qp.P)
    stationarity = P @ x + qp.g + qp.A.T @ y
    assert np.abs(stationarity).max() < 1e-7
    Ax = qp.A @ x
    assert np.all(Ax >= qp.lower - 1e-8)
    assert np.all(Ax <= qp.upper + 1e-8)
    tol = 1e-8
    upper_active = y > tol
    lower_active = y < -tol
    assert np.all(np.abs(Ax[upper_active] - qp.upper[upper_active]) < 1e-7)
    assert np.all(np.abs(Ax[lower_active] - qp.lower[lower_active]) < 1e-7)
    # The joint-position rows for pitch (rows 3*6N + 6k + 1) hit the upper limit within the horizon.
    n, N = 6, mpc.problem.N
    pitch_rows = 3 * n * N + n * np.arange(N) + 1
    assert upper_active[pitch_rows].any(), "the pitch limit should bind"


def test_qp_stays_feasible_when_braking_cannot_stop_in_time(psm: PSM) -> None:
    """Retracting at 0.09 m/s, 1 mm below the workspace's top (z): no plan can stop inside the box (it
    takes 20 mm at 0.2 m/s^2) nor reach rest within the horizon (a T = 0.036 m/s), as after a DLS fallback.
    The QP still has a solution, and the plan that brakes every joint at the limit satisfies every row."""
    cfg = ServoConfig(mpc=TIGHT)
    mpc = MPCController(psm, cfg)
    q = psm.q_home.copy()
    q[2] += (psm.fk(q)[2, 3] - (cfg.safety.workspace_upper_rc[2] - 1e-3))  # tip 1 mm below the top face
    assert psm.fk(q)[2, 3] == pytest.approx(cfg.safety.workspace_upper_rc[2] - 1e-3, abs=1e-9)
    u_prev = np.zeros(6)
    u_prev[2] = -0.09  # retracting: the tip moves up, toward the face
    qp = mpc.problem.qp(q, u_prev, ServoTarget.position([0.0, 0.0, -0.03]), None)
    res = _solve_osqp(qp)  # asserts 'solved'
    Ax = qp.A @ res.x
    assert np.all(Ax >= qp.lower - 1e-7)
    assert np.all(Ax <= qp.upper + 1e-7)

    # The braking plan, built from the definitions: step 0 may use a h_0, the later steps 0.9 a h_k.
    N, m = cfg.mpc.horizon, cfg.mpc
    h = np.full(N, cfg.dt * m.prediction_periods)
    h[0] = cfg.dt
    share = np.full(N, 0.9)
    share[0] = 1.0
    a = psm.max_acceleration
    U = np.sign(u_prev) * np.maximum(np.abs(u_prev) - np.cumsum(h * share)[:, None] * a, 0.0)  # (N, n)
    step = np.vstack([h[0] * U[0]] + [0.5 * h[k] * (U[k - 1] + U[k]) for k in range(1, N)])  # trapezoid
    dq = np.cumsum(step, axis=0)
    x_brake = np.concatenate(((dq / (cfg.dt * m.prediction_periods)).ravel(), U.ravel()))
    Ab = qp.A @ x_brake
    assert np.all(Ab >= qp.lower - 1e-9)
    assert np.all(Ab <= qp.upper + 1e-9)
    # And it is needed: without the relaxation the workspace rows would exclude it (z goes 20 mm up).
    ws_top = cfg.safety.workspace_upper_rc[2] - m.workspace_margin_m - psm.fk(q)[2, 3]
    assert (psm.jacobian(q)[2] @ dq[-1]) > ws_top + 1e-3
