"""A goal moving at a known constant velocity (issue 16): the MPC tracks its prediction over the horizon, the
DLS law reacts to the error and lags by v tau."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import InvalidInput
from planner.frames import rotation_angle, so3_exp
from planner.kinematics import PSM
from servo import make_controller
from servo.config import ServoConfig
from servo.types import ServoTarget

V_GOAL_RC = np.array([0.010, -0.006, 0.004])  # [m/s]: 12.3 mm/s, a hand-held needle's drift (issue 16: 5-15)


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def _steady_lag(psm: PSM, kind: str, feedforward: bool, seconds: float = 2.0) -> float:
    """|tip - goal| [m] after `seconds` of following a goal that starts at the tip and moves at V_GOAL_RC."""
    cfg = ServoConfig()
    ctrl = make_controller(kind, cfg, psm)
    ctrl.reset(psm.q_home)
    p0 = psm.fk(psm.q_home)[:3, 3]
    n = round(seconds / cfg.dt)
    for k in range(1, n + 1):
        goal = ServoTarget.position(p0 + V_GOAL_RC * k * cfg.dt)
        cmd = ctrl.step(goal.moving(V_GOAL_RC) if feedforward else goal)
    return float(np.linalg.norm(psm.fk(cmd.q)[:3, 3] - (p0 + V_GOAL_RC * n * cfg.dt)))


def test_dls_lags_a_moving_goal_by_v_tau(psm: PSM) -> None:
    """The DLS law is first order with gain 1 / tau: its steady lag is |v| tau (to the damping's ~1 %), with or
    without the goal's velocity (it ignores it)."""
    tau = ServoConfig().dls.time_constant_s
    expected = float(np.linalg.norm(V_GOAL_RC)) * tau
    assert _steady_lag(psm, "dls", False) == pytest.approx(expected, rel=0.03)
    assert _steady_lag(psm, "dls", True) == pytest.approx(expected, rel=0.03)


def test_the_mpc_with_the_goals_prediction_lags_a_tenth_of_dls_at_most(psm: PSM) -> None:
    """With `v_rc` the MPC tracks the goal's constant-velocity prediction: its steady lag is at most a tenth of
    the DLS law's (issue 16's test). Without it, it decays the error as DLS does and lags about as much (its
    velocity and acceleration weights add ~10 %)."""
    dls = _steady_lag(psm, "dls", False)
    mpc = _steady_lag(psm, "mpc", True)
    assert mpc <= 0.1 * dls, (mpc, dls)
    assert _steady_lag(psm, "mpc", False) == pytest.approx(dls, rel=0.2)  # 2.73 against 2.46 mm


def test_a_still_goals_velocity_changes_nothing(psm: PSM) -> None:
    """`moving(0)` gives the very commands of a still goal (the gradient's goal term is exactly 0)."""
    cmds = []
    for moving in (False, True):
        ctrl = make_controller("mpc", ServoConfig(), psm)
        ctrl.reset(psm.q_home)
        goal = ServoTarget.position(psm.fk(psm.q_home)[:3, 3] + [0.004, -0.002, 0.003])
        cmds.append([ctrl.step(goal.moving(np.zeros(3)) if moving else goal).q for _ in range(200)])
    np.testing.assert_array_equal(np.array(cmds[0]), np.array(cmds[1]))


def test_a_goal_velocity_must_be_a_finite_3_vector() -> None:
    goal = ServoTarget.position([0.0, 0.0, -0.12])
    with pytest.raises(InvalidInput):
        goal.moving([0.0, np.nan, 0.0])
    with pytest.raises(InvalidInput):
        goal.moving([0.0, 0.0])


def _steady_rotation_lag(psm: PSM, kind: str, feedforward: bool, seconds: float = 2.0) -> float:
    """The angle [rad] between the tip and a goal that starts at the tip's pose and turns at W_GOAL_RC."""
    cfg = ServoConfig()
    ctrl = make_controller(kind, cfg, psm)
    ctrl.reset(psm.q_home)
    T0 = psm.fk(psm.q_home)
    n = round(seconds / cfg.dt)
    for k in range(1, n + 1):
        goal = ServoTarget(T0[:3, 3].copy(), so3_exp(W_GOAL_RC * k * cfg.dt) @ T0[:3, :3])
        cmd = ctrl.step(goal.moving(np.zeros(3), W_GOAL_RC) if feedforward else goal)
    R_goal = so3_exp(W_GOAL_RC * n * cfg.dt) @ T0[:3, :3]
    return rotation_angle(psm.fk(cmd.q)[:3, :3].T @ R_goal)


W_GOAL_RC = np.array([0.0, 0.15, 0.1])  # [rad/s]: ~10 deg/s, a hand turning the needle (the wander's 0.1 rad at 0.3 Hz)


def test_the_mpc_with_the_goals_turn_lags_a_tenth_of_the_mpc_without(psm: PSM) -> None:
    """Rotation feedforward: with `w_rc` the MPC tracks the goal's constant-rate turn; without it the error
    decays at the time constant tau and the lag is about |w| tau (0.036 rad here, plus the weights' bias)."""
    without = _steady_rotation_lag(psm, "mpc", False)
    tau = ServoConfig().mpc.time_constant_s
    assert without == pytest.approx(float(np.linalg.norm(W_GOAL_RC)) * tau, rel=0.3)
    assert _steady_rotation_lag(psm, "mpc", True) <= 0.1 * without
