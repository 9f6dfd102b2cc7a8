"""No command outside the joint, velocity or RCM limits, whatever the state, target, proposal or plan.

Servo laws: seeded random states (inside the limits) and targets (many outside the workspace and the
cone). The quick run checks 5000 commands per controller (2500 states, 2 steps each); `make test-all` runs
10^5 independent random states (the issue's count).
Planned paths: random grasp plans from random moving servo states, planned and checked as the task does
(`PickupTask.paths`); every command of every accepted path is checked here, 0 violations over >= 10^3
paths (quick) and >= 10^4 (slow). The cold-start iteration budget is the normal one here:
it changes how often the MPC falls back, never whether a command is safe (the filter guarantees that).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.command_rules import tip_positions_rc
from planner.errors import JointLimitError, PathOutsideLimits, Unreachable
from planner.ik import analytic_ik
from planner.kinematics import PSM
from planner.trajectory import JointState, JointTrajectory
from servo import make_controller
from servo.config import MPCConfig, ServoConfig
from servo.safety import SafetyFilter
from servo.task import PickupTask
from servo.types import ServoTarget
from tests.servo.sampling import random_safe_states, random_targets


def _violations(psm: PSM, f: SafetyFilter, q_prev: np.ndarray, q: np.ndarray) -> list[str]:
    bad = []
    if not np.isfinite(q).all():
        return ["nonfinite"]
    if np.any(q < f.lower) or np.any(q > f.upper):
        bad.append("joint")
    if np.any(np.abs(q - q_prev) / f.dt > f.v_max * (1 + 1e-9)):
        bad.append("velocity")
    if math.cos(q[0]) * math.cos(q[1]) < f.cos_cone - 1e-12:
        bad.append("rcm_cone")
    p = psm.fk(q)[:3, 3]
    if np.any(p < f.ws_lower - 1e-12) or np.any(p > f.ws_upper + 1e-12):
        bad.append("workspace")
    return bad


def _run(kind: str, n_states: int, steps_per_state: int, seed: int) -> None:
    psm = PSM.default()
    ctrl = make_controller(kind, ServoConfig(mpc=MPCConfig(cold_start_max_iter=MPCConfig().max_iter)), psm)
    Q, QD = random_safe_states(psm, ctrl.safety, n_states, seed)
    targets = random_targets(n_states, seed + 1)
    found: dict[str, int] = {}
    for q, qd, p in zip(Q, QD, targets, strict=True):
        ctrl.reset(q, qd)
        target = ServoTarget.position(p)
        prev = q
        for _ in range(steps_per_state):
            cmd = ctrl.step(target)
            for v in _violations(psm, ctrl.safety, prev, cmd.q):
                found[v] = found.get(v, 0) + 1
            prev = cmd.q
    assert found == {}, f"{kind}: {found} violations in {n_states * steps_per_state} commands"


@pytest.mark.parametrize("kind", ["mpc", "dls"])
def test_no_command_outside_limits_quick(kind: str) -> None:
    _run(kind, 2_500, 2, seed=5)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["mpc", "dls"])
def test_no_command_outside_limits_1e5(kind: str) -> None:
    _run(kind, 100_000, 1, seed=6)


def test_filter_alone_against_adversarial_proposals() -> None:
    """Random, huge and non-finite proposed velocities straight into the filter: every output is safe."""
    psm = PSM.default()
    cfg = ServoConfig()
    f = SafetyFilter(psm, cfg.safety, cfg.dt)
    Q, QD = random_safe_states(psm, f, 20_000, seed=8)
    rng = np.random.default_rng(9)
    for q, qd in zip(Q, QD, strict=True):
        proposal = rng.normal(0.0, 1.0, 6) * f.v_max * rng.choice([0.1, 1.0, 10.0, 1e6])
        if rng.random() < 0.05:
            proposal[rng.integers(6)] = rng.choice([np.nan, np.inf, -np.inf])
        out = f.apply(q, qd, proposal)
        assert _violations(psm, f, q, out.q) == []
        if not np.isfinite(proposal).all():
            assert "nonfinite_proposal" in out.events


def test_braking_bound_keeps_joints_stoppable() -> None:
    """Driving a joint at full speed toward its limit: it stops at the limit within the acceleration."""
    psm = PSM.default()
    cfg = ServoConfig()
    f = SafetyFilter(psm, cfg.safety, cfg.dt)
    q = psm.q_home.copy()
    qd = np.zeros(6)
    overrides = 0
    for _ in range(5000):
        out = f.apply(q, qd, np.array([0.0, 0.0, 0.0, 0.0, 100.0, 0.0]))  # wrist pitch, hard positive
        assert np.abs(out.qd - qd)[4] <= f.a_max[4] * f.dt * (1 + 1e-9) + 1e-12
        overrides += any(e.startswith("override") for e in out.events)
        q, qd = out.q, out.qd
    assert q[4] == pytest.approx(f.upper[4], abs=1e-6)
    assert abs(qd[4]) < 1e-6
    assert overrides == 0


def test_shaft_direction_formula_matches_fk() -> None:
    """The cone uses cos(q1) cos(q2); check it against the FK's shaft (frame 3 z axis) for random q."""
    psm = PSM.default()
    rng = np.random.default_rng(3)
    for q in rng.uniform(psm.lower, psm.upper, size=(200, 6)):
        z3 = psm.link_frames(q)[2][:3, 2]
        assert SafetyFilter.shaft_cos(q) == pytest.approx(float(-z3[2]), abs=1e-12)


# ------------------------------------------------------------------------------- planned paths (task)

def _command_violations(psm: PSM, task: PickupTask, traj: JointTrajectory) -> list[str]:
    """Every command the task streams from `traj` (one per control tick, as `PickupTask._play`), checked
    here without the rules module's decisions: limits from the PSM, cone cos q1 cos q2 (checked against the
    FK above), tip by the batch FK (checked against `PSM.fk` in tests/planner), motion from the dVRK."""
    dt, sc = task.dt, task.controller.config.safety
    t = np.append(np.arange(0.0, traj.duration, dt), traj.duration)
    s = traj.sample_at(t)
    jaw = psm.params.jaw
    lo, hi = np.append(psm.cartesian_lower, jaw.lower), np.append(psm.upper, jaw.upper)
    v_max = np.append(psm.max_velocity, jaw.max_velocity) * (1 + 1e-9)
    a_max = np.append(psm.max_acceleration, jaw.max_acceleration) * (1 + 1e-9)
    bad = []
    if not np.isfinite(s.q).all() or np.any(s.q < lo) or np.any(s.q > hi):
        bad.append("joint")
    if np.any(np.cos(s.q[:, 0]) * np.cos(s.q[:, 1]) < math.cos(sc.cone_half_angle_rad) - 1e-12):
        bad.append("rcm_cone")
    p = tip_positions_rc(psm, s.q[:, :6])
    if np.any(p < np.array(sc.workspace_lower_rc) - 1e-12) or np.any(p > np.array(sc.workspace_upper_rc) + 1e-12):
        bad.append("workspace")
    if np.any(np.abs(s.qd) > v_max) or np.any(np.abs(np.diff(s.q, axis=0)) > v_max * dt):
        bad.append("velocity")
    if np.any(np.abs(s.qdd) > a_max):
        bad.append("acceleration")
    return bad


def _run_paths(n_plans: int, seed: int, rate_hz: float) -> tuple[int, dict[str, int], dict[str, int]]:
    """Random grasp plans from random servo states, planned as the task plans them (its own `paths`):
    pre-grasp from the moving setpoint, grasp and close checked at PLAN, then the lift (10 mm up, >= 1.5 s)
    and the return home, each from where the previous one ends. Returns (paths planned, violations in
    accepted paths, refusals by rule)."""
    psm = PSM.default()
    controller = make_controller("dls", ServoConfig(control_rate_hz=rate_hz), psm)
    task = PickupTask(psm, controller, _NoPlanner(), np.eye(4), np.eye(4))
    cfg, paths, f = task.cfg, task.paths, task.controller.safety
    Q, QD = random_safe_states(psm, f, n_plans, seed)
    G, _ = random_safe_states(psm, f, n_plans, seed + 1)
    rng = np.random.default_rng(seed + 2)
    n_paths, found, refused = 0, {}, {}
    rest = np.zeros(7)
    for q0, qd0, q_grasp in zip(Q, QD, G, strict=True):
        T = psm.fk(q_grasp)
        T_pre = T.copy()
        T_pre[:3, 3] -= rng.uniform(0.005, 0.03) * T[:3, 2]  # backed off along the approach (tip z)
        try:
            q_pre = analytic_ik(psm, T_pre, q_ref=q_grasp)
            T_lift = T.copy()
            T_lift[:3, 3] += np.array([0.0, 0.0, cfg.lift_m])
            q_lift = analytic_ik(psm, T_lift, q_ref=q_grasp)
        except Unreachable:
            continue
        jaw0 = rng.uniform(psm.params.jaw.lower, psm.params.jaw.upper)
        open_, closed = cfg.jaw_open_rad, cfg.jaw_closed_rad
        steps = [  # (start, goal, what, min duration): the task's sequence of paths
            (JointState(np.append(q0, jaw0), np.append(qd0, 0.0), rest), np.append(q_pre, open_), "pregrasp", 0.0),
            (None, np.append(q_grasp, open_), "grasp", 0.0),
            (None, np.append(q_grasp, closed), "close", 0.0),
            (None, np.append(q_lift, closed), "lift", cfg.lift_min_duration_s),
            (None, np.append(psm.q_home, closed), "return", 0.0),
        ]
        start = steps[0][0]
        for start_k, goal, what, min_s in steps:
            start = start_k or start
            n_paths += 1
            try:
                traj = paths.plan(start, goal, what, min_s)
            except (PathOutsideLimits, JointLimitError) as exc:
                rule = exc.rule if isinstance(exc, PathOutsideLimits) else "segment range"
                refused[rule] = refused.get(rule, 0) + 1
                break
            for v in _command_violations(psm, task, traj):
                found[v] = found.get(v, 0) + 1
            end = traj.at_time(traj.duration)
            start = JointState(end.q, end.qd, end.qdd)
    return n_paths, found, refused


class _NoPlanner:
    def plan(self, T_rc_needle: np.ndarray, q_current: np.ndarray) -> None:  # never called here
        raise AssertionError("not used")


def _check_paths(n_plans: int, seed: int, rate_hz: float, min_paths: int) -> None:
    n_paths, found, refused = _run_paths(n_plans, seed, rate_hz)
    assert n_paths >= min_paths
    assert found == {}, f"{found} violations in the accepted ones of {n_paths} planned paths"
    # The population must exercise the check: moving starts overshoot into the cone and the box.
    assert refused.get("rcm_cone", 0) + refused.get("workspace", 0) > 0.01 * n_paths, refused
    assert sum(refused.values()) < 0.5 * n_paths, refused


def test_no_planned_command_outside_limits_quick() -> None:
    """At the shipped trial configs' 500 Hz (configs/default.yaml), to keep the quick suite fast."""
    _check_paths(400, seed=21, rate_hz=500.0, min_paths=1_000)


@pytest.mark.slow
def test_no_planned_command_outside_limits_1e4() -> None:
    _check_paths(4_000, seed=22, rate_hz=1000.0, min_paths=10_000)
