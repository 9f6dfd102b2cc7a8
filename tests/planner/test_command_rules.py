"""The command rules (planner.command_rules): each rule's known answer, batch = one sample, the batch FK."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.command_rules import CommandLimits, CommandRules, shaft_cos, tip_positions_rc
from planner.errors import InvalidInput
from planner.kinematics import PSM

CONE = math.radians(60.0)
WS_LO, WS_HI = (-0.15, -0.10, -0.22), (0.10, 0.10, -0.06)


@pytest.fixture(scope="module")
def rules(psm: PSM) -> CommandRules:
    return CommandRules(psm, CommandLimits.for_psm(psm, include_jaw=True, cone_half_angle_rad=CONE,
                                                   workspace_lower_rc=WS_LO, workspace_upper_rc=WS_HI))


def home7(psm: PSM) -> np.ndarray:
    return np.append(psm.q_home, 0.0)


def test_home_is_inside(psm: PSM, rules: CommandRules) -> None:
    assert rules.first_violation(home7(psm), np.zeros(7), np.zeros(7)) is None


@pytest.mark.parametrize(("index", "value", "rule", "lower", "upper"), [
    (2, 0.03, "min_insertion", 0.045, 0.240),  # inside the joint's range, below the RCM rule
    (2, 0.044999, "min_insertion", 0.045, 0.240),
    (2, -0.001, "joint_limit", 0.0, 0.240),  # outside the joint's own range: named by that range
    (2, 0.2401, "joint_limit", 0.0, 0.240),
    (4, -1.5, "joint_limit", -1.396, 1.396),
    (6, 1.5, "joint_limit", -0.698, 1.396),  # the jaw
    (0, math.nan, "joint_limit", -1.588, 1.588),
])
def test_joint_rules(psm: PSM, rules: CommandRules, index: int, value: float, rule: str, lower: float,
                     upper: float) -> None:
    q = home7(psm)
    q[index] = value
    v = rules.first_violation(q)
    assert v is not None
    assert (v.rule, v.quantity, v.index, v.lower, v.upper) == (rule, rules.limits.names[index], index, lower, upper)
    assert v.value == value or (math.isnan(v.value) and math.isnan(value))
    if not math.isnan(value):
        assert v.limit == (lower if value < lower else upper)
    assert rule in str(v)


def test_cone(psm: PSM, rules: CommandRules) -> None:
    q = home7(psm)
    q[0], q[1], q[2] = -0.9, 0.6, 0.15  # cos 0.9 cos 0.6 = 0.51: inside the 60 deg cone (and the box)
    assert rules.first_violation(q) is None
    q[1] = 0.65  # cos 0.9 cos 0.65 = 0.494: 60.4 deg off the port axis
    v = rules.first_violation(q)
    assert v is not None
    assert v.rule == "rcm_cone"
    assert v.value == pytest.approx(math.acos(math.cos(0.9) * math.cos(0.65)), abs=1e-15)
    assert v.limit == pytest.approx(CONE)


def test_workspace(psm: PSM, rules: CommandRules) -> None:
    q = home7(psm)
    q[2] = 0.06  # straight down: the tip is 53.5 mm below the RCM, above the box's top (-60 mm)
    v = rules.first_violation(q)
    assert v is not None
    assert (v.rule, v.quantity, v.index) == ("workspace", "tool tip z in /rc [m]", 2)
    assert v.value == pytest.approx(psm.fk(q[:6])[2, 3], abs=1e-15)
    assert v.limit == WS_HI[2]


def test_velocity_and_acceleration(psm: PSM, rules: CommandRules) -> None:
    q, qd, qdd = home7(psm), np.zeros(7), np.zeros(7)
    qd[3] = psm.max_velocity[3] * (1 + 1e-10)  # rounding slack
    assert rules.first_violation(q, qd, qdd) is None
    qd[3] = psm.max_velocity[3] * 1.001
    v = rules.first_violation(q, qd, qdd)
    assert v is not None
    assert (v.rule, v.quantity, v.index) == ("velocity", "tool_roll velocity", 3)
    assert v.limit == psm.max_velocity[3]
    qd[3] = 0.0
    qdd[6] = -psm.params.jaw.max_acceleration * 1.001
    v = rules.first_violation(q, qd, qdd)
    assert v is not None
    assert (v.rule, v.quantity, v.limit) == ("acceleration", "jaw acceleration",
                                                               -psm.params.jaw.max_acceleration)


def test_rules_without_numbers_are_not_checked(psm: PSM) -> None:
    joints_only = CommandRules(psm, CommandLimits.for_psm(psm, velocity_scale=None))
    q = psm.q_home.copy()
    q[2] = 0.05  # above the default box's top, inside the joint rules
    assert joints_only.first_violation(q, np.full(6, 100.0), np.full(6, 100.0)) is None
    q[2] = 0.04
    v = joints_only.first_violation(q)
    assert v is not None
    assert v.rule == "min_insertion"


def test_batch_gives_the_one_sample_answer(psm: PSM, rules: CommandRules) -> None:
    """Random rows, many near or beyond the cone and box: the batch's first row and rule are the loop's."""
    rng = np.random.default_rng(11)
    lo, hi = rules.lower.copy(), rules.upper.copy()
    for trial in range(200):
        k = 40
        Q = rng.uniform(lo - 0.02 * (hi - lo), hi + 0.02 * (hi - lo), size=(k, 7)) if trial % 4 == 0 else \
            rng.uniform(lo, hi, size=(k, 7))
        QD = rng.normal(0.0, 0.4, (k, 7)) * rules.limits.max_velocity
        QDD = rng.normal(0.0, 0.4, (k, 7)) * rules.limits.max_acceleration
        expected = next(((i, v) for i in range(k) if (v := rules.first_violation(Q[i], QD[i], QDD[i])) is not None),
                        None)
        assert rules.first_violation_batch(Q, QD, QDD) == expected
    # exactly on the boundary of the box: both say the same (the pre-test defers to the exact test)
    q = home7(psm)
    q[2] = 0.06
    q[2] += psm.fk(q[:6])[2, 3] - WS_HI[2]  # straight down, z = -(reach): the tip now at z = -60 mm
    assert psm.fk(q[:6])[2, 3] == pytest.approx(WS_HI[2], abs=1e-15)
    Q = np.tile(q, (3, 1))
    expected = rules.first_violation(q)
    assert rules.first_violation_batch(Q) == (None if expected is None else (0, expected))


def test_batch_fk_matches_fk(psm: PSM) -> None:
    rng = np.random.default_rng(2)
    Q = rng.uniform(psm.lower, psm.upper, size=(300, 6))
    P = tip_positions_rc(psm, Q)
    np.testing.assert_allclose(P, np.array([psm.fk(q)[:3, 3] for q in Q]), atol=1e-15, rtol=0)


def test_shaft_cos_is_cos_yaw_cos_pitch() -> None:
    assert shaft_cos(np.array([0.3, 0.4, 0.1])) == math.cos(0.3) * math.cos(0.4)


def test_bad_limits_are_refused(psm: PSM) -> None:
    with pytest.raises(InvalidInput, match="cone_half_angle_rad"):
        CommandLimits.for_psm(psm, cone_half_angle_rad=2.0)
    with pytest.raises(InvalidInput, match="workspace"):
        CommandLimits.for_psm(psm, workspace_lower_rc=(0.0, 0.0, 0.0), workspace_upper_rc=(0.1, -0.1, 0.1))
    with pytest.raises(InvalidInput, match="together"):
        CommandLimits.for_psm(psm, workspace_lower_rc=(0.0, 0.0, 0.0))
    rules = CommandRules(psm, CommandLimits.for_psm(psm))
    with pytest.raises(InvalidInput, match="shape"):
        rules.first_violation(np.zeros(5))
