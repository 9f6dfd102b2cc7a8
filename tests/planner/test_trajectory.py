"""Ruckig trajectories: every sample within the velocity, acceleration and jerk limits; exact endpoints."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import InvalidInput, JointLimitError
from planner.kinematics import PSM
from planner.trajectory import JointState, MotionLimits, TrajectoryPlanner
from tests.planner.sampling import random_configs

RATE_HZ = 1000.0
REL = 1e-9  # relative slack for floating point on velocity and acceleration bounds


@pytest.fixture(scope="module")
def planner(psm: PSM) -> TrajectoryPlanner:
    return TrajectoryPlanner(MotionLimits.for_psm(psm))


def random_waypoints(psm: PSM, k: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    jaw = psm.params.jaw
    q = random_configs(psm, k, seed)
    return np.column_stack([q, rng.uniform(jaw.lower, jaw.upper, k)])


def test_limits_include_jaw(psm: PSM) -> None:
    lim = MotionLimits.for_psm(psm)
    assert lim.names[-1] == "jaw"
    assert lim.n_dof == 7
    np.testing.assert_allclose(lim.max_velocity[:6], psm.max_velocity)


@pytest.mark.parametrize("seed", range(5))
def test_samples_within_limits_and_exact_endpoints(psm: PSM, planner: TrajectoryPlanner, seed: int) -> None:
    W = random_waypoints(psm, 4, seed)  # home-pre-grasp-grasp-home has 4 waypoints too
    traj = planner.through_waypoints(W)
    s = traj.sample(RATE_HZ)
    lim = planner.limits
    assert s.t[0] == 0.0
    assert s.t[-1] == traj.duration
    np.testing.assert_allclose(s.q[0], W[0], atol=1e-12)
    np.testing.assert_allclose(s.q[-1], W[-1], atol=1e-12)
    np.testing.assert_allclose(s.qd[-1], 0.0, atol=1e-12)
    # Each waypoint is reached, at rest, at its segment boundary.
    for k, t0 in enumerate(traj.segment_start_times):
        state = traj.at_time(float(t0))
        np.testing.assert_allclose(state.q, W[k], atol=1e-12)
        np.testing.assert_allclose(state.qd, 0.0, atol=1e-12)
    assert np.all(s.q >= lim.lower - 1e-12)
    assert np.all(s.q <= lim.upper + 1e-12)
    assert np.all(np.abs(s.qd) <= lim.max_velocity * (1 + REL))
    assert np.all(np.abs(s.qdd) <= lim.max_acceleration * (1 + REL))
    # Jerk is piecewise constant, so a finite difference of acceleration is a mean jerk: bounded exactly.
    jerk = np.diff(s.qdd, axis=0) / np.diff(s.t)[:, None]
    assert np.all(np.abs(jerk) <= lim.max_jerk * (1 + 1e-6))
    # Time-optimality sanity: the slowest DoF reaches its velocity or acceleration bound.
    assert np.max(np.abs(s.qd) / lim.max_velocity) > 0.5 or np.max(np.abs(s.qdd) / lim.max_acceleration) > 0.5


def test_state_to_state_segment_reaches_target_velocity(psm: PSM, planner: TrajectoryPlanner) -> None:
    W = random_waypoints(psm, 2, seed=9)
    v1 = 0.2 * planner.limits.max_velocity * np.sign(W[1] - W[0])
    traj = planner.segment(JointState(W[0], np.zeros(7), np.zeros(7)), W[1], target_velocity=v1)
    q, qd, _ = traj.at_time(traj.duration)
    np.testing.assert_allclose(q, W[1], atol=1e-12)
    np.testing.assert_allclose(qd, v1, atol=1e-12)


def test_overshoot_past_a_limit_is_refused(psm: PSM, planner: TrajectoryPlanner) -> None:
    """Starting at full speed toward the yaw limit, just short of it, would overshoot: refuse it."""
    lim = planner.limits
    q0 = np.append(psm.q_home, 0.0)
    q0[0] = lim.upper[0] - 0.05
    v0 = np.zeros(7)
    v0[0] = lim.max_velocity[0]
    with pytest.raises(JointLimitError) as info:
        planner.segment(JointState(q0, v0, np.zeros(7)), q0)
    assert info.value.joint == "outer_yaw"


def test_bad_waypoints(psm: PSM, planner: TrajectoryPlanner) -> None:
    W = random_waypoints(psm, 3, seed=4)
    with pytest.raises(InvalidInput):
        planner.through_waypoints(W[:1])
    with pytest.raises(InvalidInput):
        planner.through_waypoints(W[:, :6])
    W_nan = W.copy()
    W_nan[1, 2] = np.nan
    with pytest.raises(InvalidInput, match="waypoint 1"):
        planner.through_waypoints(W_nan)
    W_out = W.copy()
    W_out[2, 4] = 1.5
    with pytest.raises(JointLimitError, match="wrist_pitch"):
        planner.through_waypoints(W_out)
    with pytest.raises(InvalidInput, match=r"start\.qd"):
        planner.segment(JointState(W[0], np.full(7, 100.0), np.zeros(7)), W[1])


def test_sample_and_at_time_reject_bad_arguments(psm: PSM, planner: TrajectoryPlanner) -> None:
    traj = planner.through_waypoints(random_waypoints(psm, 2, seed=5))
    with pytest.raises(InvalidInput):
        traj.sample(0.0)
    with pytest.raises(InvalidInput):
        traj.at_time(traj.duration + 1.0)
    with pytest.raises(InvalidInput):
        traj.at_time(float("nan"))
