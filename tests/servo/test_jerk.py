"""Jerk-bounded setpoints (issue 16, servo.jerk): the limiter's bounds hold on any input, it reaches a
constant velocity in about the analytic minimum time, and the MPC's stream with it stays within the jerk
limit where without it it is tens of times over."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.errors import ConfigError
from planner.kinematics import PSM
from servo import make_controller
from servo.config import MPCConfig, ServoConfig
from servo.jerk import JerkLimiter
from servo.types import CommandSource, ServoTarget

A_MAX, J_MAX, DT = np.array([1.5, 0.2]), np.array([15.0, 2.0]), 0.002


def _third_difference(q: np.ndarray, dt: float) -> np.ndarray:
    return np.abs(np.diff(q, n=3, axis=0)) / dt ** 3


def test_the_bounds_hold_on_any_proposal() -> None:
    lim = JerkLimiter(A_MAX, J_MAX, DT)
    rng = np.random.default_rng(3)
    v, a, q = np.zeros(2), np.zeros(2), [np.zeros(2)]
    for k in range(5000):
        wanted = rng.uniform(-1.0, 1.0, 2) * (1.0 if k % 400 < 200 else 0.01)  # jumps, then noise
        v_next = lim.next_velocity(v, a, wanted)
        a, v = (v_next - v) / DT, v_next
        q.append(q[-1] + v * DT)
        assert np.all(np.abs(a) <= A_MAX * (1 + 1e-12))
    assert np.all(_third_difference(np.array(q), DT) <= J_MAX * (1 + 1e-6))


@pytest.mark.parametrize("dv", [0.01, 0.5])
def test_a_velocity_step_takes_about_the_minimum_time_and_does_not_overshoot(dv: float) -> None:
    """From rest to dv at rest in acceleration: the time-optimal jerk-limited profile takes 2 sqrt(dv / j)
    when the acceleration limit is not reached, dv / a + a / j when it is."""
    a, j = float(A_MAX[0]), float(J_MAX[0])
    t_min = 2.0 * math.sqrt(dv / j) if dv <= a * a / j else dv / a + a / j
    lim = JerkLimiter(A_MAX[:1], J_MAX[:1], DT)
    v, acc, t, peak = np.zeros(1), np.zeros(1), 0.0, 0.0
    while not (abs(v[0] - dv) < 1e-9 and abs(acc[0]) < 1e-9) and t < 10.0:
        v_next = lim.next_velocity(v, acc, np.array([dv]))
        acc, v, t = (v_next - v) / DT, v_next, t + DT
        peak = max(peak, float(v[0]))
    assert t == pytest.approx(t_min, abs=4 * DT + 0.02 * t_min)
    assert peak <= dv + J_MAX[0] * DT ** 2  # at most one period's jerk step past it


def test_limits_must_be_positive() -> None:
    with pytest.raises(ConfigError):
        JerkLimiter(np.array([1.0]), np.array([0.0]), DT)
    with pytest.raises(ConfigError):
        JerkLimiter(np.array([1.0]), np.array([1.0]), 0.0)


def _follow(psm: PSM, jerk_scale: float | None, seconds: float = 2.0) -> tuple[np.ndarray, list, float]:
    """The MPC at 500 Hz after a goal that jumps 8 mm, then moves at 12 mm/s and turns at 0.3 rad/s."""
    cfg = ServoConfig(control_rate_hz=500.0, mpc=MPCConfig(jerk_limit_scale=jerk_scale))
    ctrl = make_controller("mpc", cfg, psm)
    ctrl.reset(psm.q_home)
    T0 = psm.fk(psm.q_home)
    v, w = np.array([0.010, -0.006, 0.004]), np.array([0.0, 0.3, 0.0])
    qs, cmds = [psm.q_home.copy()], []
    n = round(seconds / cfg.dt)
    for k in range(1, n + 1):
        t = k * cfg.dt
        p = T0[:3, 3] + np.array([0.008, 0.0, 0.0]) + v * t
        R = T0[:3, :3]
        goal = ServoTarget(p, R).moving(v, np.zeros(3)) if k < n // 2 else ServoTarget(p, R).moving(v, w)
        cmd = ctrl.step(goal)
        qs.append(cmd.q)
        cmds.append(cmd)
    lag = float(np.linalg.norm(psm.fk(qs[-1])[:3, 3] - (T0[:3, 3] + [0.008, 0, 0] + v * n * cfg.dt)))
    return np.array(qs), cmds, lag


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def test_the_mpcs_stream_is_jerk_bounded_with_the_limiter_and_not_without(psm: PSM) -> None:
    on, cmds, lag_on = _follow(psm, 1.0)
    off, _, lag_off = _follow(psm, None)
    dt = 1.0 / 500.0
    peak_on = float(np.max(_third_difference(on, dt) / psm.max_jerk))
    peak_off = float(np.max(_third_difference(off, dt) / psm.max_jerk))
    assert peak_on <= 1.0 + 1e-6  # no filter event here: the limiter's bound is the stream's
    assert not any(c.events for c in cmds)
    assert peak_off > 10.0  # the test can fail: without it, the jump and ADMM's noise are tens of times over
    solved = np.mean([c.source is CommandSource.MPC for c in cmds])
    assert solved >= 0.999
    # The cost in tracking: both settle on the moving goal, with the limiter within 0.5 mm of without.
    assert lag_on <= lag_off + 0.0005


def test_the_hold_brakes_jerk_bounded_to_rest(psm: PSM) -> None:
    cfg = ServoConfig(control_rate_hz=500.0, mpc=MPCConfig(jerk_limit_scale=1.0))
    ctrl = make_controller("mpc", cfg, psm)
    ctrl.reset(psm.q_home)
    p0 = psm.fk(psm.q_home)[:3, 3]
    qs = [psm.q_home.copy()]
    for _ in range(300):  # 0.6 s toward a goal 10 mm away: moving fast when the hold starts
        qs.append(ctrl.step(ServoTarget.position(p0 + np.array([0.01, 0.0, 0.0]))).q)
    assert np.max(np.abs(ctrl.setpoint_velocity)) > 0.01
    for _ in range(500):
        qs.append(ctrl.brake().q)
    q = np.array(qs)
    assert np.max(_third_difference(q, cfg.dt) / psm.max_jerk) <= 1.0 + 1e-6
    assert np.max(np.abs(ctrl.setpoint_velocity)) == 0.0  # at rest, exactly


def test_the_limited_command_never_needs_the_filters_velocity_trim(psm: PSM) -> None:
    """A proposal beyond the velocity limit (a DLS fallback's, say): the limited command reaches the limit
    and the filter never has to trim or clamp it (a trim is a jerk spike)."""
    cfg = ServoConfig(control_rate_hz=500.0, mpc=MPCConfig(jerk_limit_scale=1.0))
    ctrl = make_controller("mpc", cfg, psm)
    ctrl.reset(psm.q_home)
    v_max = ctrl.safety.v_max
    wanted = np.zeros(psm.n_joints)
    wanted[0] = 2.0 * v_max[0]  # the outer yaw: 0.8 s toward its limit is ~0.4 rad of its +-1.59 rad
    events, peak = [], 0.0
    for _ in range(400):  # 0.8 s: the limit is reached after v / a + a / j = 0.6 s
        out = ctrl._advance(ctrl._smooth(wanted))  # what _propose hands the filter
        events.extend(out.events)
        peak = max(peak, float(np.max(np.abs(out.qd) / v_max)))
    assert events == []
    assert peak == pytest.approx(1.0, abs=1e-3)  # it did reach the limit


def test_a_path_after_a_jerk_limited_hold_keeps_the_stream_jerk_bounded(psm: PSM) -> None:
    """The paper's protocol: FOLLOW, then PLAN holds (the jerk-limited brake) and the pre-grasp path starts
    from the setpoint; the stream stays within the jerk limit across the hand-off, whether the brake has
    finished or not."""
    from servo.task import PickupTask, TaskConfig, TaskState
    from tests.servo.test_task import EYE, FakePlanner, estimate

    cfg = ServoConfig(control_rate_hz=500.0, mpc=MPCConfig(jerk_limit_scale=1.0))
    task = PickupTask(psm, make_controller("mpc", cfg, psm), FakePlanner(psm), EYE, EYE,
                      TaskConfig(still_hold_s=0.2))
    task.start(0.0, psm.q_home)
    centre = np.array([-0.01, 0.005, -0.14])
    t, qs = 0.0, []
    while t < 4.0 and task.state not in (TaskState.GRASP, TaskState.FAILED):
        t += cfg.dt
        # The needle moves for 0.3 s, then rests: PLAN comes while the arm is still following at speed.
        c = centre + np.array([0.02, 0.0, 0.0]) * min(t, 0.3)
        qs.append(task.step(t, estimate(t, c, still=t > 0.3)).q)
    assert task.state is TaskState.GRASP
    assert np.max(_third_difference(np.array(qs), cfg.dt) / psm.max_jerk) <= 1.0 + 1e-6


def _track_hand(psm: PSM, law: str, jerk_scale: float | None, seconds: float = 6.0) -> tuple[float, float]:
    """RMS [m] of the tip against a hand-like goal (three sinusoids of 4-8 mm at 0.45-0.9 Hz, the wander of
    configs/dynamic_grasp.yaml) seen at 25 Hz with 0.4 mm and 3 mm/s noise, carried between frames by
    its frame's velocity (the task's prediction); and the share of ticks where the jerk limit binds."""
    cfg = ServoConfig(control_rate_hz=500.0, mpc=MPCConfig(jerk_limit_scale=jerk_scale))
    ctrl = make_controller(law, cfg, psm)
    ctrl.reset(psm.q_home)
    p0 = psm.fk(psm.q_home)[:3, 3]
    amp, hz = np.array([0.008, 0.006, 0.004]), np.array([0.7, 0.45, 0.9])
    rng = np.random.default_rng(0)
    per_frame = round(cfg.control_rate_hz / 25.0)
    errors, qs = [], []
    for k in range(round(seconds / cfg.dt)):
        t = k * cfg.dt
        if k % per_frame == 0:
            t_frame = t
            p_frame = p0 + amp * np.sin(2 * np.pi * hz * t) + rng.normal(0.0, 0.0004, 3)
            v_frame = amp * 2 * np.pi * hz * np.cos(2 * np.pi * hz * t) + rng.normal(0.0, 0.003, 3)
        q = ctrl.step(ServoTarget.position(p_frame + v_frame * (t - t_frame)).moving(v_frame, None)).q
        qs.append(q)
        if t > 1.0:  # past the first approach
            errors.append(np.linalg.norm(psm.fk(q)[:3, 3] - (p0 + amp * np.sin(2 * np.pi * hz * t))))
    jerk = _third_difference(np.array(qs), cfg.dt)[round(1.0 / cfg.dt):] / psm.max_jerk
    binds = 0.0 if jerk_scale is None else float(np.mean(jerk.max(axis=1) >= 0.99 * jerk_scale))
    return float(np.sqrt(np.mean(np.square(errors)))), binds


@pytest.fixture(scope="module")
def hand_baselines(psm: PSM) -> tuple[float, float, float]:
    """DLS's tip RMS on `_track_hand`'s goal, and the MPC's at 1.0x with the share of ticks its limit binds."""
    dls_rms, _ = _track_hand(psm, "dls", None)
    ringing_rms, binds_1x = _track_hand(psm, "mpc", 1.0)
    return dls_rms, ringing_rms, binds_1x


@pytest.mark.parametrize("scale", [1.5, 1.9])
def test_from_1_5x_the_mpc_follows_a_hand_seen_at_25_hz_better_than_dls(
        psm: PSM, hand_baselines: tuple[float, float, float], scale: float) -> None:
    """The scenario configs' 1.5x, and 1.9x (docs/moving-grasp.md#the-limiters-scale): the MPC's prediction
    keeps the tip well inside DLS's v tau lag of the hand (2.6 and 2.2 mm RMS against 4.8). At 1.0x the
    limiter, after the solve, makes the loop ring: the test can fail, and shows the weakness kept (the
    limit binds on most ticks at every scale)."""
    mpc_rms, binds = _track_hand(psm, "mpc", scale)
    dls_rms, ringing_rms, binds_1x = hand_baselines
    assert mpc_rms <= 0.6 * dls_rms
    assert mpc_rms <= 0.003
    assert ringing_rms >= 2.0 * dls_rms  # 1.0x: ~10 mm RMS against DLS's ~5
    assert binds > 0.5  # ADMM's per-tick tolerance alone is ~50x the limit: the limiter is always at work
    assert binds_1x > 0.5
