"""`ServoCommand.active_rows` (issue 16's constraint activity): 0 far from every limit, > 0 where the MPC's
plan rides a limit row, counted against the QP's own rows at its solution."""

from __future__ import annotations

import numpy as np
import pytest

from planner.kinematics import PSM
from servo import make_controller
from servo.config import SafetyConfig, ServoConfig
from servo.types import ServoTarget


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def _active(psm: PSM, safety: SafetyConfig, goal_offset: np.ndarray, steps: int = 600) -> list[int]:
    ctrl = make_controller("mpc", ServoConfig(safety=safety), psm)
    ctrl.reset(psm.q_home)
    goal = ServoTarget.position(psm.fk(psm.q_home)[:3, 3] + goal_offset)
    return [ctrl.step(goal).active_rows for _ in range(steps)]


def test_no_row_is_active_settled_far_from_every_limit(psm: PSM) -> None:
    rows = _active(psm, SafetyConfig(), np.array([0.002, 0.0, 0.0]))
    assert rows[-1] == 0


def test_a_workspace_wall_between_tip_and_goal_is_active_at_rest_on_it(psm: PSM) -> None:
    tip = psm.fk(psm.q_home)[:3, 3]
    lo, hi = np.array(SafetyConfig().workspace_lower_rc), np.array(SafetyConfig().workspace_upper_rc)
    hi[0] = tip[0] + 0.003  # a wall 3 mm along +x, the goal 10 mm along it: the tip settles on the wall
    rows = _active(psm, SafetyConfig(workspace_lower_rc=tuple(lo), workspace_upper_rc=tuple(hi)),
                   np.array([0.010, 0.0, 0.0]))
    assert rows[-1] > 0
