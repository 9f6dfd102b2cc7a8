"""The simulated arm as the second line of defence: with the servo's rules it refuses a streamed command
that is too fast (also after a pause), out of the RCM cone or out of the tip box; it never clamps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.command_rules import CommandLimits, CommandRules
from planner.kinematics import PSM
from sim_bridge.errors import CommandOutsideRules
from sim_bridge.world import SimWorld

CONE_RAD = math.radians(60.0)  # servo.config.SafetyConfig's default


@pytest.fixture(scope="module")
def ruled():
    psm = PSM.default()
    rules = CommandRules(psm, CommandLimits.for_psm(psm, velocity_scale=1.0, cone_half_angle_rad=CONE_RAD))
    w = SimWorld(command_rules=rules)
    yield w
    w.close()


@pytest.fixture
def fresh(ruled):
    ruled.reset()
    return ruled


def _vmax(world: SimWorld) -> np.ndarray:
    return np.array([j.max_velocity for j in world.params.joints])


@pytest.mark.parametrize("joint", [0, 2, 4])
def test_a_step_faster_than_the_velocity_limit_is_refused_and_not_sent(fresh, joint):
    arm, dt = fresh.arm, fresh.period
    q = arm.setpoint_js().position.copy()
    arm.servo_jp(q)
    fresh.tick()
    ok = q.copy()
    ok[joint] += 0.99 * _vmax(fresh)[joint] * dt
    arm.servo_jp(ok)  # just inside: accepted
    fresh.tick()
    bad = ok.copy()
    bad[joint] += 1.01 * _vmax(fresh)[joint] * dt
    with pytest.raises(CommandOutsideRules) as exc:
        arm.servo_jp(bad)
    assert exc.value.rule == "velocity"
    assert fresh.params.joints[joint].name in str(exc.value)
    assert exc.value.value == pytest.approx(1.01 * _vmax(fresh)[joint], rel=1e-9)
    np.testing.assert_array_equal(arm.setpoint_js().position, ok)  # nothing was sent


def test_a_jump_after_a_pause_is_judged_over_the_pause(fresh):
    arm, dt, vmax = fresh.arm, fresh.period, _vmax(fresh)
    q = arm.setpoint_js().position.copy()
    fresh.run_for(10 * dt)
    slow = q.copy()
    slow[0] += 9.0 * vmax[0] * dt  # nine ticks' worth after ten ticks of rest: accepted
    arm.servo_jp(slow)
    fresh.run_for(10 * dt)
    fast = slow.copy()
    fast[0] += 12.0 * vmax[0] * dt  # twelve ticks' worth after ten
    with pytest.raises(CommandOutsideRules) as exc:
        arm.servo_jp(fast)
    assert exc.value.rule == "velocity"


def test_a_command_outside_the_cone_is_refused(fresh):
    q = fresh.arm.setpoint_js().position.copy()
    q[0], q[1] = 0.9, 0.9  # cos 0.9 cos 0.9 = 0.386 < cos 60 deg: outside the cone, inside each joint range
    with pytest.raises(CommandOutsideRules) as exc:
        fresh.arm.move_jp(q)
    assert exc.value.rule == "rcm_cone"
    assert not fresh.arm.is_busy()


def test_a_planned_move_is_not_held_to_the_stream_velocity(fresh):
    """`move_jp` plans its own velocity-limited path: a far goal is a goal, not a fast command."""
    q = fresh.arm.setpoint_js().position.copy()
    q[0] += 0.3
    fresh.arm.move_jp(q)
    while fresh.arm.is_busy():
        fresh.tick()
    fresh.arm.servo_jp(q)  # streaming from the end of the move: a zero step
