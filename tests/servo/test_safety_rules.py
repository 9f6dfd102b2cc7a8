"""The safety filter takes its position rules from planner.command_rules, with the answers it gave before."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from planner.kinematics import PSM
from servo.config import ServoConfig
from servo.safety import SafetyFilter


def _old_violation(f: SafetyFilter, psm: PSM, q: np.ndarray) -> str | None:
    """The filter's own rule test before the shared rules (issue 13), verbatim."""
    outside = (q < f.lower) | (q > f.upper) | np.isnan(q)
    if outside.any():
        return f"joint:{psm.joint_names[int(np.argmax(outside))]}"
    if math.cos(q[0]) * math.cos(q[1]) < f.cos_cone:
        return "rcm_cone"
    m = psm.pinocchio
    pin.framesForwardKinematics(m.model, m.data, q)
    p = m.data.oMf[m.tip_frame_id].translation
    if ((p < f.ws_lower) | (p > f.ws_upper)).any():
        return "workspace"
    return None


def test_filter_rules_are_the_shared_rules_with_the_same_answers() -> None:
    psm = PSM.default()
    cfg = ServoConfig()
    f = SafetyFilter(psm, cfg.safety, cfg.dt)
    r = f.rules
    np.testing.assert_array_equal(r.lower, psm.cartesian_lower)
    np.testing.assert_array_equal(r.upper, f.upper)
    np.testing.assert_array_equal(r.limits.max_velocity, f.v_max)
    assert r.cos_cone == f.cos_cone
    rng = np.random.default_rng(4)
    span = psm.upper - psm.lower
    Q = rng.uniform(psm.lower - 0.05 * span, psm.upper + 0.05 * span, size=(20_000, 6))
    Q[rng.random(Q.shape) < 0.001] = np.nan
    answers = [f.violation(q) for q in Q]
    assert answers == [_old_violation(f, psm, q) for q in Q]
    kinds = {a.split(":")[0] if a else None for a in answers}
    assert kinds == {None, "joint", "rcm_cone", "workspace"}  # every branch exercised
    assert "joint:insertion" in answers
