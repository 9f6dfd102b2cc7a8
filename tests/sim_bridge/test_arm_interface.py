"""The arm and jaw behind CRTK-named interfaces: refusal of bad commands, tracking, move_jp."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.kinematics import PSM
from sim_bridge.errors import InvalidCommand, JointLimitViolation
from sim_bridge.interfaces import ArmInterface, ClockInterface, JawInterface


@pytest.fixture
def fresh(world):
    world.reset()
    return world


def test_sim_parts_satisfy_the_protocols(fresh):
    assert isinstance(fresh.arm, ArmInterface)
    assert isinstance(fresh.arm.jaw, JawInterface)
    assert isinstance(fresh.clock, ClockInterface)


def test_starts_at_home(fresh):
    js = fresh.arm.measured_js()
    np.testing.assert_allclose(js.position, fresh.params.q_home, atol=1e-12)
    assert js.name == PSM.default().joint_names


@pytest.mark.parametrize(("joint", "value"), [(0, 1.6), (2, -0.001), (2, 0.2401), (4, -1.5), (5, 2.0)])
def test_servo_jp_refuses_out_of_limit_commands_naming_joint_value_range(fresh, joint, value):
    q = fresh.params.q_home.copy()
    q[joint] = value
    before = fresh.arm.setpoint_js().position
    with pytest.raises(JointLimitViolation) as exc:
        fresh.arm.servo_jp(q)
    spec = fresh.params.joints[joint]
    assert (exc.value.joint, exc.value.value, exc.value.lower, exc.value.upper) == (
        spec.name, value, spec.lower, spec.upper)
    assert spec.name in str(exc.value)
    np.testing.assert_array_equal(fresh.arm.setpoint_js().position, before)  # nothing was sent


def test_servo_jp_refuses_nan_and_wrong_shape(fresh):
    q = fresh.params.q_home.copy()
    q[3] = math.nan
    with pytest.raises(InvalidCommand):
        fresh.arm.servo_jp(q)
    with pytest.raises(InvalidCommand):
        fresh.arm.servo_jp(q[:5])
    with pytest.raises(InvalidCommand):
        fresh.arm.move_jp([0.0, 0.0, math.inf, 0.0, 0.0, 0.0])


def test_jaw_refuses_out_of_range(fresh):
    with pytest.raises(JointLimitViolation) as exc:
        fresh.arm.jaw.servo_jp(math.radians(85))
    assert exc.value.joint == "jaw"
    with pytest.raises(JointLimitViolation):
        fresh.arm.jaw.move_jp(math.radians(-41))
    with pytest.raises(InvalidCommand):
        fresh.arm.jaw.servo_jp(math.nan)


def test_streamed_servo_jp_is_tracked(fresh):
    """A 1 Hz, 0.2 rad yaw sine and a 20 mm insertion sine, streamed at the control rate."""
    arm, w = fresh.arm, fresh
    q0 = arm.measured_js().position.copy()
    worst = np.zeros(6)
    for k in range(1, round(1.0 / w.period) + 1):
        t = k * w.period
        q = q0.copy()
        q[0] = 0.2 * math.sin(2 * math.pi * t)
        q[2] = q0[2] + 0.02 * math.sin(2 * math.pi * t)
        q[4] = 0.5 * math.sin(2 * math.pi * t)
        arm.servo_jp(q)
        w.tick()
        if t > 0.1:
            worst = np.maximum(worst, np.abs(arm.measured_js().position - q))
    # One control period of lag at the peak speed bounds the error: 1.26 rad/s x 2 ms = 2.5 mrad.
    assert worst[0] < 3e-3
    assert worst[2] < 3e-4  # [m]
    assert worst[4] < 7e-3
    assert abs(arm.measured_js().t - w.clock.now()) < 1e-12


def test_move_jp_runs_within_limits_and_ends_at_the_goal(fresh):
    arm, w = fresh.arm, fresh
    goal = np.array([0.3, -0.2, 0.15, 0.5, 0.3, -0.3])
    arm.move_jp(goal)
    arm.jaw.move_jp(math.radians(30))
    assert arm.is_busy()
    assert arm.jaw.is_busy()
    peak = np.zeros(6)
    ticks = 0
    while arm.is_busy() or arm.jaw.is_busy():
        w.tick()
        ticks += 1
        peak = np.maximum(peak, np.abs(arm.setpoint_js().velocity))
        assert ticks < 5000
    w.run_for(0.3)
    np.testing.assert_allclose(arm.measured_js().position, goal, atol=2e-4)
    assert arm.jaw.measured_js().position[0] == pytest.approx(math.radians(30), abs=2e-3)
    vmax = np.array([j.max_velocity for j in fresh.params.joints])
    assert np.all(peak <= vmax * 1.0001)


def test_measured_cp_is_nominal_fk_of_measured_js(fresh):
    arm = fresh.arm
    arm.move_jp([0.1, 0.1, 0.14, 0.2, -0.2, 0.1])
    while arm.is_busy():
        fresh.tick()
    np.testing.assert_allclose(arm.measured_cp().T_rc_tip, PSM.default().fk(arm.measured_js().position), atol=1e-12)


def test_servo_jp_cancels_a_running_move(fresh):
    arm = fresh.arm
    arm.move_jp([0.3, 0.0, 0.12, 0.0, 0.0, 0.0])
    fresh.tick()
    arm.servo_jp(arm.setpoint_js().position)
    assert not arm.is_busy()
