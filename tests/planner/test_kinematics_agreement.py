"""The numpy, CasADi and Pinocchio models, all derived from configs/psm_lnd400006.yaml, agree."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from planner.casadi_fk import fk_function, jacobian_function
from planner.frames import pose_error
from planner.kinematics import PSM
from tests.planner.sampling import random_configs

N_CONFIGS = 1000
AGREEMENT_TOL = 1e-9  # issue 2: models agree to 1e-9


@pytest.fixture(scope="module")
def configs(psm: PSM) -> np.ndarray:
    # Full joint range here (insertion from 0): agreement must hold everywhere, not just where IK is used.
    return random_configs(psm, N_CONFIGS, seed=11, min_insertion=0.0)


def test_home_check_values(psm: PSM) -> None:
    """docs/psm.md: home (0, 0, 0.12, 0, 0, 0) -> tip (0, 0, -0.1135), R = [[0,1,0],[1,0,0],[0,0,-1]]."""
    T = psm.fk([0.0, 0.0, 0.12, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, -0.1135], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], [[0, 1, 0], [1, 0, 0], [0, 0, -1]], atol=1e-12)


def test_yaw_and_pitch_directions(psm: PSM) -> None:
    """+yaw moves the tip toward +x, +pitch toward -y (docs/psm.md)."""
    home = psm.fk(psm.q_home)[:3, 3]
    q = psm.q_home.copy()
    q[0] = 0.1
    assert psm.fk(q)[0, 3] - home[0] > 0.01
    q = psm.q_home.copy()
    q[1] = 0.1
    assert psm.fk(q)[1, 3] - home[1] < -0.01


def test_straight_wrist_tip_depth(psm: PSM) -> None:
    """With a straight wrist the tip is at z = -(q3 - 0.0065) for any insertion (docs/psm.md)."""
    for q3 in (0.0, 0.05, 0.12, 0.24):
        T = psm.fk([0.0, 0.0, q3, 0.7, 0.0, 0.0])
        np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, -(q3 - 0.0065)], atol=1e-12)


def test_numpy_casadi_pinocchio_fk_agree(psm: PSM, configs: np.ndarray) -> None:
    fk_ca = fk_function(psm.params)
    model, data, fid = psm.pinocchio.model, psm.pinocchio.data, psm.pinocchio.tip_frame_id
    worst_ca = worst_pin = 0.0
    for q in configs:
        T = psm.fk(q)
        worst_ca = max(worst_ca, float(np.abs(np.array(fk_ca(q)) - T).max()))
        pin.framesForwardKinematics(model, data, q)
        worst_pin = max(worst_pin, float(np.abs(data.oMf[fid].homogeneous - T).max()))
    assert worst_ca < AGREEMENT_TOL
    assert worst_pin < AGREEMENT_TOL


def test_jacobians_agree_across_models(psm: PSM, configs: np.ndarray) -> None:
    jac_ca = jacobian_function(psm.params)
    model, data, fid = psm.pinocchio.model, psm.pinocchio.data, psm.pinocchio.tip_frame_id
    for q in configs[:200]:
        J = psm.jacobian(q)
        np.testing.assert_allclose(np.array(jac_ca(q)), J, atol=AGREEMENT_TOL)
        J_pin = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J_pin, J, atol=AGREEMENT_TOL)


def test_jacobian_matches_finite_differences(psm: PSM, configs: np.ndarray) -> None:
    """Central differences of the pose (position and rotation log) against the analytic Jacobian."""
    h = 1e-6
    for q in configs[:200]:
        J = psm.jacobian(q)
        J_fd = np.empty_like(J)
        for i in range(psm.n_joints):
            dq = np.zeros(psm.n_joints)
            dq[i] = h
            J_fd[:, i] = pose_error(psm.fk(q + dq), psm.fk(q - dq)) / (2.0 * h)
        # Central-difference truncation error ~ h^2 * |d3 FK| ~ 1e-12; rounding ~ eps / h ~ 1e-10.
        np.testing.assert_allclose(J_fd, J, atol=1e-8)
