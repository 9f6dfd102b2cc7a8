"""The MPC's QP: a second solver agrees, the unconstrained closed form agrees, KKT holds at a limit, and the
in-place fast path (servo.qp) gives the public osqp API's answer on the MPC's own QPs, on checked versions only."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from planner.errors import NeedlePickupError
from planner.frames import so3_exp, transform
from planner.kinematics import PSM
from servo.config import MPCConfig, SafetyConfig, ServoConfig
from servo.dls import dls_velocity
from servo.errors import ServoError, UnsupportedSolverVersion
from servo.mpc import MPCController
from servo.qp import OSQP_FAST_PATH_VERSIONS, InPlaceQP, osqp_settings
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
    assert res.info.status_val == osqp.SolverStatus.OSQP_SOLVED, res.info.status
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


# ------------------------------------------------------------------ the fast path against the public API

def _random_qps(psm: PSM, mpc: MPCController, n: int, seed: int) -> list[tuple[np.ndarray, ...]]:
    """(P_nz, g, A_nz, l, u) of `n` random states and targets, from the MPC's own problem builder.

    A random walk, as a warm-started solver sees it but in bigger steps than a control tick: joints
    within the inner half of their Cartesian range, moving ~0.02 rad (2 mm) a QP at up to ~0.1 rad/s
    (0.02 m/s); targets up to ~20 mm away, every third with an orientation goal.
    """
    rng = np.random.default_rng(seed)
    lo, hi = psm.cartesian_lower.copy(), psm.upper.copy()
    lo[psm.insertion_index] = 0.08
    mid, half = 0.5 * (lo + hi), 0.25 * (hi - lo)
    scale = np.where(np.arange(psm.n_joints) == psm.insertion_index, 0.1, 1.0)  # [m] vs [rad]
    q = mid.copy()
    out = []
    for k in range(n):
        q = np.clip(q + rng.normal(0.0, 0.02, psm.n_joints) * scale, mid - half, mid + half)
        qd = rng.normal(0.0, 0.05, psm.n_joints) * scale
        T = psm.fk(q)
        p_goal = T[:3, 3] + rng.normal(0.0, 0.01, 3)
        if k % 3 == 2:
            target = ServoTarget.pose(transform(T[:3, :3] @ so3_exp(rng.normal(0.0, 0.2, 3)), p_goal))
        else:
            target = ServoTarget.position(p_goal)
        P_nz, g, A_nz, lower, upper = mpc.problem.evaluate(q, qd, target, mpc._rotation(q, target))
        out.append((P_nz.copy(), g.copy(), A_nz.copy(), lower.copy(), upper.copy()))
    return out


@pytest.mark.parametrize("horizon", [10, 20])
def test_fast_path_gives_the_public_api_solution(psm: PSM, horizon: int) -> None:
    """A warm-started sequence of random QPs, as the controller runs it (set up once, then updated in place;
    the first solve with the cold-start cap): `InPlaceQP` and ``osqp.OSQP.update()`` / ``solve()`` return
    the same status, iteration count and solution, to 1e-8."""
    cfg = MPCConfig(horizon=horizon)
    mpc = MPCController(psm, ServoConfig(mpc=cfg))
    prob = mpc.problem
    settings = osqp_settings(cfg)
    fast, public = InPlaceQP(settings), osqp.OSQP()
    statuses, constrained = [], 0
    for k, (P_nz, g, A_nz, lower, upper) in enumerate(_random_qps(psm, mpc, 12, seed=horizon)):
        if k == 0:
            P, A = prob.csc(prob.P_sparsity, P_nz), prob.csc(prob.A_sparsity, A_nz)
            fast.setup(P, g, A, lower, upper)
            public.setup(P, g, A, lower, upper, **settings)
            sol = fast.solve(cfg.cold_start_max_iter)
            public.update_settings(max_iter=cfg.cold_start_max_iter)
            res = public.solve(raise_error=False)
            public.update_settings(max_iter=cfg.max_iter)
        else:
            fast.update(P_nz, g, A_nz, lower, upper)
            public.update(q=g, l=lower, u=upper, Px=P_nz, Ax=A_nz)
            sol = fast.solve()
            res = public.solve(raise_error=False)
        assert sol.status == res.info.status
        assert sol.solved == (res.info.status_val == osqp.SolverStatus.OSQP_SOLVED)
        assert sol.iterations == res.info.iter
        np.testing.assert_allclose(sol.x, res.x, rtol=0.0, atol=1e-8)
        statuses.append(sol.status)
        Ax = prob.csc(prob.A_sparsity, A_nz) @ sol.x
        at_bound = np.isclose(Ax, lower, atol=1e-6) | np.isclose(Ax, upper, atol=1e-6)
        constrained += int(np.any(at_bound & (lower < upper)))
    assert statuses.count("solved") >= 10, statuses  # the comparison is of real solutions
    assert constrained >= 3  # and of QPs with active inequalities, not only the unconstrained optimum


def test_an_unchecked_osqp_version_is_refused(psm: PSM, monkeypatch: pytest.MonkeyPatch) -> None:
    """The fast path uses osqp's private `_solver`: another version must fail loudly, naming both versions."""
    assert osqp.__version__ in OSQP_FAST_PATH_VERSIONS  # the pinned one (pyproject.toml) is checked above
    monkeypatch.setattr(osqp, "__version__", "1.2.0")
    with pytest.raises(UnsupportedSolverVersion) as info:
        MPCController(psm, ServoConfig())
    err = info.value
    assert isinstance(err, ServoError)
    assert isinstance(err, NeedlePickupError)
    assert (err.package, err.installed, err.supported) == ("osqp", "1.2.0", OSQP_FAST_PATH_VERSIONS)
    assert "osqp 1.2.0" in str(err)
    assert "1.1.3" in str(err)
