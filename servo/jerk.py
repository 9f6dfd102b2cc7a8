"""Jerk-bounded setpoints (issue 16): a second-order rate limiter between a law and the safety filter.

`JerkLimiter.next_velocity` moves each joint's setpoint velocity toward the law's proposal with
``|a| <= a_max`` and ``|a - a_prev| <= j_max dt`` per control period, where ``a = (v - v_prev) / dt``: the
third difference of the streamed positions is then ``<= j_max`` by construction, whatever the proposal
(an MPC solve, its DLS fallback, or the hold's rest). It heads for the proposal on the time-optimal
switching curve ``a* ~ sign(e) sqrt(2 j_max |e|)`` (``e`` the velocity still to gain; its discrete form in
`next_velocity`), the acceleration from which ramping down at the jerk limit arrives with ``a = 0``, and
closes the last step exactly, so it neither overshoots by more than one period's jerk step nor chatters.

Why a limiter and not jerk rows in the QP: at 1 kHz the first step's jerk band is ``j dt^2`` ~ 1e-5 of the
velocity range, and OSQP's ADMM, stopped at eps 1e-3 of it, solved only 72-93 % of closed-loop steps with
such rows however they were scaled (docs/moving-grasp.md). ADMM's own tolerance is a jerk source too:
1e-3 v_max of tick-to-tick noise is ~50x the jerk limit. The limiter bounds both, exactly.

The safety filter stays the last stage: its braking bound (joint limits at the acceleration limit) and
its scaling at the cone and box may still change a command; those steps are reported as its events, and
the ablation reports their jerk apart (experiments/servo_metrics.py).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from planner.errors import ConfigError

Array = NDArray[np.float64]


class JerkLimiter:
    """Per joint: acceleration `a_max` [rad/s^2, m/s^2], jerk `j_max` [rad/s^3, m/s^3], period `dt` [s]."""

    def __init__(self, a_max: Array, j_max: Array, dt: float) -> None:
        self.a_max = np.asarray(a_max, dtype=float).copy()
        self.j_max = np.asarray(j_max, dtype=float).copy()
        if self.a_max.shape != self.j_max.shape or not (self.a_max > 0).all() or not (self.j_max > 0).all():
            raise ConfigError("jerk limits", (self.a_max.tolist(), self.j_max.tolist()),
                              "positive acceleration and jerk limits, one per joint")
        if not dt > 0.0:
            raise ConfigError("dt", dt, "a positive control period [s]")
        self.dt = float(dt)
        self._da = self.j_max * self.dt  # the largest change of acceleration in one period

    def next_velocity(self, v_prev: Array, a_prev: Array, v_wanted: Array) -> Array:
        """The next setpoint velocity toward `v_wanted`, from velocity `v_prev` and acceleration `a_prev`."""
        e = v_wanted - v_prev
        # The switching curve, discrete: the largest a whose own period (a dt) plus its ramp down to 0 at the
        # jerk limit, one step a period (a^2 / 2j - a dt / 2), gains no more than e. Below it the
        # acceleration rises (at most one jerk step), above it it falls: bang-bang in the jerk.
        j, dt = self.j_max, self.dt
        a_star = np.sign(e) * np.minimum(j * (np.sqrt(0.25 * dt * dt + 2.0 * np.abs(e) / j) - 0.5 * dt), self.a_max)
        # Where one period can close e within a jerk step, and the next can then bring the acceleration to 0
        # within another, close it exactly (no overshoot, no chatter).
        a_close = e / self.dt
        closing = (np.abs(a_close - a_prev) <= self._da) & (np.abs(a_close) <= self._da)
        a_star = np.where(closing, a_close, a_star)
        a = np.clip(a_star, a_prev - self._da, a_prev + self._da)
        a = np.clip(a, -self.a_max, self.a_max)
        return v_prev + a * self.dt
