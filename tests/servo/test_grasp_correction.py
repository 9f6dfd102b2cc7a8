"""`servo.grasp_correction`: the grasp moved with the needle's relative pose, against the analytic answer."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import Unreachable
from planner.frames import inverse, so3_exp, transform
from planner.ik import analytic_ik
from planner.kinematics import PSM
from servo.grasp_correction import correct_grasp


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def _grasp(psm: PSM) -> tuple[np.ndarray, np.ndarray]:
    T_rc_needle = transform(so3_exp([0.3, -0.2, 0.5]), [-0.01, 0.005, -0.14])
    R = psm.fk(psm.q_home)[:3, :3]
    return T_rc_needle, analytic_ik(psm, transform(R, T_rc_needle[:3, 3] + [0.004, 0.0, 0.0]))


def test_an_unchanged_needle_leaves_the_grasp(psm: PSM) -> None:
    T, q = _grasp(psm)
    fix = correct_grasp(psm, T, q, T, q)
    np.testing.assert_allclose(fix.q, q, atol=1e-9)
    assert fix.shift_m < 1e-12
    assert fix.angle_rad < 1e-7


@pytest.mark.parametrize("seed", range(5))
def test_the_grasp_moves_rigidly_with_the_needle(psm: PSM, seed: int) -> None:
    """A needle displaced by D (rc) gives the grasp D @ FK(q_plan): the tool keeps its pose on the needle."""
    rng = np.random.default_rng(seed)
    T, q = _grasp(psm)
    D_rc = transform(so3_exp(rng.normal(0.0, 0.01, 3)), rng.normal(0.0, 0.001, 3))
    D_about_needle = transform(np.eye(3), T[:3, 3]) @ D_rc @ transform(np.eye(3), -T[:3, 3])
    T_now = D_about_needle @ T
    fix = correct_grasp(psm, T, q, T_now, q)
    np.testing.assert_allclose(psm.fk(fix.q), T_now @ inverse(T) @ psm.fk(q), atol=1e-9)
    assert fix.shift_m == pytest.approx(np.linalg.norm(psm.fk(fix.q)[:3, 3] - psm.fk(q)[:3, 3]), abs=1e-12)


def test_a_needle_moved_out_of_reach_is_unreachable(psm: PSM) -> None:
    T, q = _grasp(psm)
    far = transform(T[:3, :3], -T[:3, 3] * 0.0)  # the needle at the RCM: no insertion reaches it
    with pytest.raises(Unreachable):
        correct_grasp(psm, T, q, far, q)
