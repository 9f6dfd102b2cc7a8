"""The task refuses a planned path that would leave the command rules before it starts (servo/task.py).

At PLAN (the pre-grasp path, and the grasp and close paths after it) a refusal returns to FOLLOW, logged
with the rule; a later refusal (here the lift) is FAILED. No refused path is ever streamed.
"""

from __future__ import annotations

import numpy as np

from planner.frames import transform
from planner.ik import analytic_ik
from planner.kinematics import PSM
from servo.task import TaskState
from tests.servo.test_task import CENTRE_RC, FakePlanner, Plan, estimate, grasped_script, make_task, run, states


class OncePlanner(FakePlanner):
    """First returns `first(psm, T_rc_needle)`, then the fake planner's reachable grasp."""

    def __init__(self, psm: PSM, first) -> None:
        super().__init__(psm)
        self.first = first

    def plan(self, T_rc_needle: np.ndarray, q_current: np.ndarray) -> Plan:
        if self.calls == 0:
            self.calls += 1
            return self.first(self.psm, T_rc_needle)
        return super().plan(T_rc_needle, q_current)


def _good(psm: PSM, T_rc_needle: np.ndarray) -> Plan:
    return FakePlanner(psm).plan(T_rc_needle, psm.q_home)


def _refused_then_done(psm: PSM, first, path: str, rule: str) -> None:
    task = make_task(psm, planner=OncePlanner(psm, first))
    outs = run(task, psm, grasped_script(psm), 30.0)
    s = states(task)
    assert s[:4] == ["follow", "plan", "follow", "plan"], s
    reason = task.transitions[2].reason
    assert reason.startswith(f"path refused: {path} path refused before it starts: rule {rule!r}"), reason
    assert s[-1] == "done"
    # Nothing of the refused plan was streamed: no trajectory output before the second PLAN.
    t_second_plan = task.transitions[3].t
    assert not any(o.mode == "trajectory" for o in outs if o.t <= t_second_plan)


def test_pregrasp_path_across_the_cone_is_refused_at_plan(psm: PSM) -> None:
    def outside_cone(psm: PSM, T: np.ndarray) -> Plan:
        plan = _good(psm, T)
        q_pre = plan.q_pregrasp.copy()
        q_pre[0] = -1.2  # yaw -69 deg: outside the 60 deg cone (crossed first), inside the joint's +-91 deg
        return Plan(plan.q, q_pre)

    _refused_then_done(psm, outside_cone, "pregrasp", "rcm_cone")


def test_grasp_path_out_of_the_workspace_is_refused_at_plan(psm: PSM) -> None:
    def grasp_above_box(psm: PSM, T: np.ndarray) -> Plan:
        plan = _good(psm, T)
        R = psm.fk(psm.q_home)[:3, :3]
        q = analytic_ik(psm, transform(R, np.array([CENTRE_RC[0], CENTRE_RC[1], -0.055])))  # box top: -60 mm
        return Plan(q, plan.q_pregrasp)

    _refused_then_done(psm, grasp_above_box, "grasp", "workspace")


def test_a_refused_lift_fails_the_task_and_holds(psm: PSM) -> None:
    """A 50 mm lift from 100 mm below the RCM would end 50 mm below it, above the box's -60 mm top."""
    centre = np.array([CENTRE_RC[0], CENTRE_RC[1], -0.10])
    task = make_task(psm, lift_m=0.05)
    offset = {}

    def script(t: float, task):
        if task.state in (TaskState.VERIFY, TaskState.RETURN):
            tip = psm.fk(task._q)[:3, 3]
            offset.setdefault("d", centre - tip)
            return estimate(t, tip + offset["d"])
        return estimate(t, centre)

    outs = run(task, psm, script, 30.0)
    assert states(task)[-2:] == ["close", "failed"]
    reason = task.transitions[-1].reason
    assert reason.startswith("lift path refused before it starts: rule 'workspace'"), reason
    assert "tool tip z in /rc [m]" in reason
    assert outs[-1].state is TaskState.FAILED
    assert not any(o.state is TaskState.VERIFY for o in outs)
    np.testing.assert_array_equal(outs[-1].q, outs[-2].q)  # the arm holds where the close path ended
