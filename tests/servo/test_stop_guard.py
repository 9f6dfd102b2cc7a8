"""`servo.stop_guard`: the jerk-limited stop in closed form against the limiter stepped to rest, and the
MPC's jerk-limited commands braking early enough that the safety filter never cuts them at a joint limit,
the RCM cone or the tip box."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.kinematics import PSM
from servo import make_controller
from servo.config import MPCConfig, SafetyConfig, ServoConfig
from servo.jerk import JerkLimiter
from servo.stop_guard import stop_offset

A_MAX, J_MAX, DT = 12.566, 125.66, 0.002  # a wrist joint's limits (configs/psm_lnd400006.yaml), 500 Hz


def _stepped_to_rest(v: float, a: float) -> float:
    """The farthest displacement along the motion while the limiter brakes from (v, a) to rest."""
    lim = JerkLimiter(np.array([A_MAX]), np.array([J_MAX]), DT)
    vel, acc, x, far = np.array([v]), np.array([a]), 0.0, 0.0
    sign = math.copysign(1.0, v if v != 0.0 else a)
    for _ in range(5000):
        nxt = lim.next_velocity(vel, acc, np.zeros(1))
        acc, vel = (nxt - vel) / DT, nxt
        x += float(vel[0]) * DT
        far = max(far, sign * x)
        if vel[0] == 0.0 and abs(acc[0]) < 1e-9:
            return sign * far
    raise AssertionError("the limiter did not come to rest")


@pytest.mark.parametrize("v", [2.0, 0.5])
def test_the_stop_from_a_constant_velocity_is_the_analytic_one(v: float) -> None:
    d = float(stop_offset(np.array([v]), np.zeros(1), np.array([A_MAX]), np.array([J_MAX]))[0])
    if v >= A_MAX ** 2 / J_MAX:  # reaches a_max: ramp, hold, ramp
        assert d == pytest.approx(v * v / (2 * A_MAX) + v * A_MAX / (2 * J_MAX), rel=1e-12)
    else:  # a triangle of peak sqrt(v j)
        assert d == pytest.approx(v * math.sqrt(v / J_MAX), rel=1e-12)


def test_the_closed_form_bounds_the_limiters_stop_from_any_state_and_is_tight() -> None:
    """Brute force on a grid of velocities and accelerations (either sign): the closed form is never short
    of the discrete stop, and the room it gives away is small: beyond one period's travel at the initial
    velocity, at most the distance a period's lead of the ramp makes, |a| dt |a| / j, plus 4 mrad (measured
    on this grid: < 3 mrad; the wrist's range is 2.8 rad)."""
    for v in np.linspace(-3.0, 3.0, 25):
        for a in np.linspace(-A_MAX, A_MAX, 25):
            closed = float(stop_offset(np.array([v]), np.array([a]), np.array([A_MAX]), np.array([J_MAX]))[0])
            discrete = _stepped_to_rest(float(v), float(a))
            assert abs(closed) >= abs(discrete) - 1e-12, (v, a)
            assert abs(closed) - abs(discrete) <= (abs(v) + a * a / J_MAX) * DT + 0.004, (v, a)


def _push(psm: PSM, joint: int, sign: float, guard: bool, safety: SafetyConfig | None = None,
          seconds: float = 1.5) -> tuple[list[str], float, np.ndarray]:
    """The jerk-limited MPC's command path, fed a proposal of twice the velocity limit on one joint toward
    its limit: the filter's events, the stream's peak jerk over the limit, the last joint vector."""
    cfg = ServoConfig(control_rate_hz=500.0, mpc=MPCConfig(jerk_limit_scale=1.0, stop_guard=guard),
                      safety=safety or SafetyConfig())
    ctrl = make_controller("mpc", cfg, psm)
    ctrl.reset(psm.q_home)
    wanted = np.zeros(psm.n_joints)
    wanted[joint] = sign * 2.0 * ctrl.safety.v_max[joint]
    events: list[str] = []
    qs = [psm.q_home.copy()]
    for _ in range(round(seconds / cfg.dt)):
        out = ctrl._advance(ctrl._smooth(wanted))  # what _propose hands the filter
        events.extend(out.events)
        qs.append(out.q)
    q = np.array(qs)
    jerk = np.abs(np.diff(q, n=3, axis=0)) / cfg.dt ** 3 / psm.max_jerk
    return events, float(jerk.max()), q[-1]


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def test_a_wrist_racing_to_its_limit_brakes_at_the_jerk_limit_and_the_filter_never_cuts(psm: PSM) -> None:
    events, peak, q = _push(psm, 4, 1.0, guard=True)
    assert events == []
    assert peak <= 1.0 + 1e-6
    assert psm.upper[4] - 0.02 <= q[4] <= psm.upper[4]  # it did go to the limit, and stopped there
    events_off, peak_off, _ = _push(psm, 4, 1.0, guard=False)
    assert any(e.startswith(("trim", "clamp")) for e in events_off)  # the test can fail: the filter cut
    assert peak_off > 2.0


def test_at_the_cone_only_the_outer_joints_brake_and_the_filter_never_scales(psm: PSM) -> None:
    cone = SafetyConfig(cone_half_angle_rad=0.1396)  # limits_edge.yaml's 8 deg
    events, peak, q = _push(psm, 0, 1.0, guard=True, safety=cone)
    assert events == []
    assert peak <= 1.0 + 1e-6
    theta = math.acos(math.cos(q[0]) * math.cos(q[1]))
    assert 0.1396 - 0.01 <= theta <= 0.1396
    events_off, peak_off, _ = _push(psm, 0, 1.0, guard=False, safety=cone)
    assert "scale:rcm_cone" in events_off
    assert peak_off > 2.0


def test_at_the_tip_box_every_joint_brakes_and_the_filter_never_scales(psm: PSM) -> None:
    tip_z = float(psm.fk(psm.q_home)[2, 3])
    box = SafetyConfig(workspace_lower_rc=(-0.15, -0.10, tip_z - 0.02))  # 20 mm deeper than home
    events, peak, q = _push(psm, 2, 1.0, guard=True, safety=box)
    assert events == []
    assert peak <= 1.0 + 1e-6
    assert tip_z - 0.02 <= float(psm.fk(q)[2, 3]) <= tip_z - 0.015
    events_off, peak_off, _ = _push(psm, 2, 1.0, guard=False, safety=box)
    assert "scale:workspace" in events_off
    assert peak_off > 2.0
