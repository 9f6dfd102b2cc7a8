"""No command outside the joint, velocity or RCM limits, whatever the state, target or proposal.

Seeded random states (inside the limits) and targets (many outside the workspace and the cone). The
quick run checks 5000 commands per controller (2500 states, 2 steps each); `make test-all` runs 10^5
independent random states (the issue's count). The cold-start iteration budget is the normal one here:
it changes how often the MPC falls back, never whether a command is safe (the filter guarantees that).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.kinematics import PSM
from servo import make_controller
from servo.config import MPCConfig, ServoConfig
from servo.safety import SafetyFilter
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
