"""The stop guard (issue 16): a jerk-limited command is streamed only if the arm could still stop from where
it leads, at the jerk limit, inside every position rule of the safety filter (docs/moving-grasp.md#the-stop-guard).

The safety filter brakes as if the acceleration could jump to its limit in one tick (its braking bound,
``v dt + v^2 / 2a <= distance``) and scales a step that would leave the cone or the box in one tick. A
jerk-limited command cannot follow either: its acceleration ramps, so it needs ``~ v a_max / 2 j_max``
more distance to stop (0.15 rad for a wrist at 3 rad/s), and when the filter acts on it the cut is a jerk
spike of 10-2000x the limit (the README's `dynamic_grasp` and `limits_edge` runs). The guard brakes
earlier, at the jerk limit, so that the filter never has to:

1. From the limited command's next state ``(q + v dt, v, a)``, each joint's time-optimal stop at the jerk
   and acceleration limits (`stop_offset`, closed form) gives the joint vector where the arm would come to
   rest.
2. A joint whose rest point is beyond its limit (less `stop_margin`) is braked instead: the limiter's own
   step toward rest from the present state, jerk-bounded by construction.
3. If the rest point breaks the RCM cone, the two outer joints (the cone is cos q1 cos q2: theirs alone,
   `planner.command_rules.shaft_cos`) are braked; if it breaks any other rule (the tip box), every joint.

By induction the guard keeps a stop available: a state it accepted can stop inside, and braking from it
follows that stop. The closed form is the continuous-time stop; the discrete one differs by less than
`stop_margin` (tests/servo/test_stop_guard.py, against the limiter stepped to rest). The rest point is
tested, not the path to it: for the joint limits that is exact (each joint moves monotonically to rest);
for the cone and box it is not a proof, and the filter stays the last stage.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from servo.jerk import JerkLimiter

Array = NDArray[np.float64]

# The outer yaw and pitch: the only joints in the RCM cone's angle (planner.command_rules.shaft_cos).
CONE_JOINTS = slice(0, 2)


def stop_offset(v: Array, a: Array, a_max: Array, j_max: Array) -> Array:
    """Per joint, the signed displacement [rad, m] until rest from velocity `v` and acceleration `a`, on the
    time-optimal stop with ``|a| <= a_max`` and ``|da/dt| <= j_max`` (continuous time). The acceleration
    ramps to the peak deceleration (``a_max`` or lower, a triangle), holds it, and ramps back to 0 as the
    velocity reaches 0; a deceleration already harder than that reaches rest while easing off."""
    s = np.where(v != 0.0, np.sign(v), np.sign(a))  # the direction of travel; at rest, of the acceleration
    u, b, A, J = np.abs(v), s * a, a_max, j_max  # mirrored: u >= 0 toward +, b its acceleration
    disc = b * b - 2.0 * J * u
    easing = (b < 0.0) & (disc >= 0.0) & (b * b / 2.0 >= J * u)  # braking harder than needed: rest while easing
    # Easing off (jerk +J from b < 0): rest at the first root of u + b t + J t^2 / 2.
    t0 = (-b - np.sqrt(np.maximum(disc, 0.0))) / J
    d_easing = u * t0 + b * t0 ** 2 / 2.0 + J * t0 ** 3 / 6.0
    # Otherwise ramp down to -a_p, hold -a_p for t2, ramp back to 0 at rest.
    a_tri = np.sqrt(np.maximum(J * u + b * b / 2.0, 0.0))
    a_p = np.minimum(a_tri, A)
    t1 = np.maximum((b + a_p) / J, 0.0)
    t2 = np.maximum((u + b * b / (2.0 * J) - a_p * a_p / J) / A, 0.0) * (a_tri > A)
    t3 = a_p / J
    d1 = u * t1 + b * t1 ** 2 / 2.0 - J * t1 ** 3 / 6.0
    u1 = u + b * t1 - J * t1 ** 2 / 2.0
    d2 = u1 * t2 - a_p * t2 ** 2 / 2.0
    u2 = u1 - a_p * t2
    d3 = u2 * t3 - a_p * t3 ** 2 / 2.0 + J * t3 ** 3 / 6.0
    d = np.where(easing, d_easing, d1 + d2 + d3)
    return s * np.maximum(d, 0.0)


class StopGuard:
    """Keeps a jerk-limited stop inside the filter's position rules (module docstring).

    Args:
        limiter: the jerk limiter whose commands are guarded (its `a_max`, `j_max`, `dt`).
        lower, upper: the filter's joint limits [rad, m].
        violation: the filter's position test (`SafetyFilter.violation`): the rule a joint vector breaks, or None.
    """

    def __init__(self, limiter: JerkLimiter, lower: Array, upper: Array,
                 violation: Callable[[Array], str | None]) -> None:
        self.limiter = limiter
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.violation = violation

    def stop_margin(self, v: Array) -> Array:
        """Slack [rad, m] between the continuous stop and the limiter's discrete one: a period's travel at
        `v` plus one jerk step's (measured bound: tests/servo/test_stop_guard.py)."""
        dt = self.limiter.dt
        return np.abs(v) * dt + self.limiter.j_max * dt ** 3

    def rest_point(self, q: Array, v_prev: Array, v: Array) -> Array:
        """Where the arm comes to rest if it steps from `q` at `v` (from `v_prev`) and then stops."""
        dt = self.limiter.dt
        a = (v - v_prev) / dt
        return q + v * dt + stop_offset(v, a, self.limiter.a_max, self.limiter.j_max)

    def apply(self, q: Array, v_prev: Array, a_prev: Array, v: Array) -> Array:
        """The command `v` (the limiter's, from state `q`, `v_prev`, `a_prev`), with the joints that could
        no longer stop inside the rules braked at the jerk limit instead."""
        rest = self.rest_point(q, v_prev, v)
        m = self.stop_margin(v)
        out = (rest > self.upper - m) | (rest < self.lower + m)
        if out.any():
            v = np.where(out, self._brake(v_prev, a_prev), v)
            rest = self.rest_point(q, v_prev, v)
        rule = self.violation(np.clip(rest, self.lower, self.upper))  # the joints are handled above
        if rule == "rcm_cone":
            v = v.copy()
            v[CONE_JOINTS] = self._brake(v_prev, a_prev)[CONE_JOINTS]
        elif rule is not None and not rule.startswith("joint:"):
            v = self._brake(v_prev, a_prev)
        return v

    def _brake(self, v_prev: Array, a_prev: Array) -> Array:
        return self.limiter.next_velocity(v_prev, a_prev, np.zeros_like(v_prev))
