"""Planned paths checked before they start (planner.trajectory.check_path): known answers for each rule.

Each path starts inside every rule, moving outward (as a servo setpoint may when PLAN takes over), and
Ruckig's time-optimal stop carries it across one rule before it comes back to its target. The refusal must
name that rule, at a sample time strictly inside the path where the state really breaks it, with every
earlier sample inside.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.command_rules import CommandLimits, CommandRules
from planner.errors import PathOutsideLimits
from planner.kinematics import PSM
from planner.trajectory import CheckedPaths, JointState, MotionLimits, TrajectoryPlanner, check_path, plan_move

RATE_HZ = 1000.0
CONE = math.radians(60.0)
WS_LO, WS_HI = (-0.15, -0.10, -0.22), (0.10, 0.10, -0.06)  # servo.config.SafetyConfig's defaults


def make_rules(psm: PSM, ws_hi: tuple[float, float, float] = WS_HI) -> CommandRules:
    return CommandRules(psm, CommandLimits.for_psm(psm, include_jaw=True, cone_half_angle_rad=CONE,
                                                   workspace_lower_rc=WS_LO, workspace_upper_rc=ws_hi))


@pytest.fixture(scope="module")
def planner(psm: PSM) -> TrajectoryPlanner:
    return TrajectoryPlanner(MotionLimits.for_psm(psm))


def moving_start(psm: PSM, q: dict[int, float], qd: dict[int, float]) -> JointState:
    q7, qd7 = np.append(psm.q_home, 0.0), np.zeros(7)
    for i, v in q.items():
        q7[i] = v
    for i, v in qd.items():
        qd7[i] = v
    return JointState(q7, qd7, np.zeros(7))


def refusal(rules: CommandRules, planner: TrajectoryPlanner, start: JointState) -> PathOutsideLimits:
    assert rules.first_violation(start.q, start.qd) is None, "the start must be inside the rules"
    traj = plan_move(planner, start, start.q)  # stop, come back, end at rest where it started
    with pytest.raises(PathOutsideLimits) as info:
        check_path(traj, rules, RATE_HZ, "pregrasp")
    e = info.value
    assert 0.0 < e.t < traj.duration
    assert e.duration == traj.duration
    s = traj.at_time(e.t)
    v = rules.first_violation(s.q, s.qd, s.qdd)
    assert v is not None
    assert (v.rule, v.quantity, v.value) == (e.rule, e.quantity, e.value)
    before = traj.sample(RATE_HZ)
    early = before.t < e.t
    assert rules.first_violation_batch(before.q[early], before.qd[early], before.qdd[early]) is None
    assert e.rule in str(e)
    assert f"t = {e.t:.4f} s" in str(e)
    assert "pregrasp" in str(e)
    return e


def test_path_across_the_cone_is_refused(psm: PSM, planner: TrajectoryPlanner) -> None:
    # Yaw -0.9 rad (cone 60 deg = 1.047 rad) at the servo's 0.785 rad/s outward: it stops ~0.2 rad further.
    e = refusal(make_rules(psm), planner, moving_start(psm, {0: -0.9, 2: 0.17}, {0: -0.785}))
    assert e.rule == "rcm_cone"
    assert e.quantity == "shaft angle from the port axis [rad]"
    assert e.value > CONE
    assert e.limit == pytest.approx(CONE)


def test_path_below_45_mm_insertion_is_refused(psm: PSM, planner: TrajectoryPlanner) -> None:
    """With the default box the tip leaves the box's top (60 mm below the RCM: insertion >= 66.5 mm straight
    down) before the insertion reaches 45 mm, so this case uses a box that reaches 10 mm below the RCM."""
    rules = make_rules(psm, ws_hi=(0.10, 0.10, -0.01))
    e = refusal(rules, planner, moving_start(psm, {2: 0.05}, {2: -0.1}))  # 50 mm, retracting at 0.1 m/s
    assert (e.rule, e.quantity, e.limit, e.lower) == ("min_insertion", "insertion", 0.045, 0.045)
    assert e.value < 0.045
    with pytest.raises(PathOutsideLimits) as info:  # the default box: refused too, on the box
        check_path(plan_move(planner, moving_start(psm, {2: 0.08}, {2: -0.1}), np.append(psm.q_home, 0.0)),
                   make_rules(psm), RATE_HZ)
    assert info.value.rule == "workspace"


def test_path_out_of_the_workspace_is_refused(psm: PSM, planner: TrajectoryPlanner) -> None:
    # Yaw 0.4 rad at insertion 0.2 m: the tip at x = 76 mm, moving +x toward the box's 100 mm side.
    e = refusal(make_rules(psm), planner, moving_start(psm, {0: 0.4, 2: 0.2}, {0: 0.785}))
    assert (e.rule, e.quantity, e.limit) == ("workspace", "tool tip x in /rc [m]", 0.10)
    assert e.value > 0.10


def test_a_limit_crossed_between_samples_is_found_at_the_extremum(psm: PSM, planner: TrajectoryPlanner) -> None:
    """Yaw at 0.05 rad/s outward stops 2.66 mrad further, at t = 0.081 s of 0.232 s; 1.6 mrad from the cone,
    it crosses it for a moment. At 2 Hz the samples are t = 0 and the end (both inside); Ruckig's extremum
    is not. (Ruckig 0.19.4 reports this extremum right, when it falls in a jerk phase; it misses one inside a
    constant-acceleration phase, docs/psm.md: the control-rate samples are the check that counts.)"""
    start = moving_start(psm, {0: -(CONE + 0.001) + 0.0026628, 2: 0.17}, {0: -0.05})
    traj = plan_move(planner, start, start.q)
    rules = make_rules(psm)
    samples = traj.sample(2.0)
    assert samples.t.size == 2
    assert rules.first_violation_batch(samples.q, samples.qd, samples.qdd) is None  # the samples miss it
    with pytest.raises(PathOutsideLimits) as info:
        check_path(traj, rules, 2.0)
    assert info.value.rule == "rcm_cone"
    assert info.value.t == pytest.approx(0.0808, abs=1e-3)
    assert info.value.t in traj.extremum_times().tolist()


def test_paths_inside_the_rules_pass_and_are_the_planners(psm: PSM, planner: TrajectoryPlanner) -> None:
    """A rest-to-rest path between two inside points passes; `plan_move` is `segment` (+ time scaling)."""
    rules = make_rules(psm)
    a = np.append(psm.q_home, 0.0)
    b = a + np.array([0.2, -0.15, 0.03, 0.5, 0.3, -0.2, 1.0])
    start = JointState(a, np.zeros(7), np.zeros(7))
    traj = CheckedPaths(planner, rules, RATE_HZ).plan(start, b, "test")
    ref = planner.segment(start, b)
    assert traj.duration == ref.duration
    for t in np.linspace(0.0, traj.duration, 7):
        np.testing.assert_array_equal(traj.at_time(float(t)).q, ref.at_time(float(t))[0])
    slow = plan_move(planner, start, b, min_duration_s=3.0 * traj.duration)
    assert slow.duration == pytest.approx(3.0 * traj.duration, rel=1e-9)
    check_path(slow, rules, RATE_HZ)


def test_the_range_check_uses_the_insertion_rule(psm: PSM) -> None:
    """Ruckig's own range check (MotionLimits) has the 45 mm rule, not the joint's 0."""
    assert MotionLimits.for_psm(psm).lower[psm.insertion_index] == 0.045
