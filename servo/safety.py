"""The last stage of every controller: makes the next setpoint safe, whatever the law proposed.

Guarantees, for every command, given that the previous setpoint was safe (which `reset` checks):
  - joint limits, with the insertion >= the RCM rule (45 mm), including a braking bound so each joint can
    still stop before its limit at the acceleration limit: ``v dt + v^2 / (2 a) <= distance to limit``;
  - |velocity| <= velocity_scale * the dVRK limit, with velocity = (setpoint change) / dt;
  - the shaft inside the RCM cone, and the tool tip inside the workspace box;
  - no NaN: a non-finite proposal is replaced by braking.
The acceleration limit is kept too, except when it conflicts with one of the above; each such override,
and every clamp or scaling, is reported as an event so that it is never silent.

The position rules and the state check are the command rules every path shares (`planner.command_rules`,
docs/psm.md), here with the servo's velocity limit (velocity_scale x the dVRK's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from planner.command_rules import JOINT_RULES, CommandLimits, CommandRules
from planner.command_rules import shaft_cos as _shaft_cos
from planner.kinematics import PSM
from servo.config import SafetyConfig
from servo.errors import StateOutsideLimits

_BISECTION_STEPS = 30  # 2^-30 of a step: far below any joint resolution
# A correction no larger than this share of the velocity limit is a solver-tolerance trim (OSQP solves to
# eps 1e-4), reported as 'trim:...'; anything larger is a real 'clamp:...'. Both are reported.
TRIM_FRACTION = 1e-3


@dataclass(frozen=True)
class FilterResult:
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    events: tuple[str, ...]


class SafetyFilter:
    def __init__(self, psm: PSM, safety: SafetyConfig, dt: float) -> None:
        self.psm = psm
        self.dt = dt
        self.lower = psm.cartesian_lower.copy()
        self.upper = psm.upper.copy()
        self.v_max = psm.max_velocity * safety.velocity_scale
        self.a_max = psm.max_acceleration.copy()
        self._a_max2 = np.concatenate((self.a_max, self.a_max))  # for both directions at once
        self.cos_cone = math.cos(safety.cone_half_angle_rad)
        self.ws_lower = np.array(safety.workspace_lower_rc)
        self.ws_upper = np.array(safety.workspace_upper_rc)
        self._pin = psm.pinocchio
        self._names = psm.joint_names
        self.rules = CommandRules(psm, CommandLimits.for_psm(
            psm, velocity_scale=safety.velocity_scale, cone_half_angle_rad=safety.cone_half_angle_rad,
            workspace_lower_rc=safety.workspace_lower_rc, workspace_upper_rc=safety.workspace_upper_rc))

    # ------------------------------------------------------------------------------------- geometry

    shaft_cos = staticmethod(_shaft_cos)  # cos of the shaft's angle from the port axis (planner.command_rules)

    def tip_rc(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.rules.tip_rc(q)

    def tip_pose_rotation(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        pin.framesForwardKinematics(self._pin.model, self._pin.data, q)
        return self._pin.data.oMf[self._pin.tip_frame_id].rotation.copy()

    def violation(self, q: NDArray[np.float64]) -> str | None:
        """The first rule that joint vector `q` breaks ('joint:<name>', 'rcm_cone', 'workspace'), or None."""
        v = self.rules.position_violation(q)  # one vector test when inside (hot path)
        if v is None:
            return None
        return f"joint:{v.quantity}" if v.rule in JOINT_RULES else v.rule

    def check_state(self, q: NDArray[np.float64], qd: NDArray[np.float64]) -> None:
        """Raise `StateOutsideLimits` unless (q, qd) is a state the filter can keep safe."""
        if not (np.isfinite(q).all() and np.isfinite(qd).all()):
            raise StateOutsideLimits("state", math.nan, "finite joint positions and velocities")
        rule = self.violation(q)
        if rule is not None:
            if rule.startswith("joint:"):
                i = self._names.index(rule[6:])
                raise StateOutsideLimits(f"q[{i}] ({self._names[i]})", float(q[i]),
                                         f"[{self.lower[i]:.6g}, {self.upper[i]:.6g}]")
            if rule == "rcm_cone":
                raise StateOutsideLimits("shaft angle from the port axis [rad]", math.acos(self.shaft_cos(q)),
                                         f"<= {math.acos(self.cos_cone):.6g}")
            p = self.tip_rc(q)
            outside = float(np.max(np.maximum(self.ws_lower - p, p - self.ws_upper)))
            raise StateOutsideLimits("tool tip distance outside the workspace box [m]", outside,
                                     f"0 (box {self.ws_lower.tolist()} .. {self.ws_upper.tolist()})")
        bad = np.flatnonzero(np.abs(qd) > self.v_max * (1 + 1e-9))
        if bad.size:
            i = int(bad[0])
            raise StateOutsideLimits(f"qd[{i}] ({self._names[i]})", float(qd[i]), f"+-{self.v_max[i]:.6g}")

    # --------------------------------------------------------------------------------------- filter

    def _braking_bound(self, distance: NDArray[np.float64]) -> NDArray[np.float64]:
        """Largest v >= 0 with v dt + v^2 / (2 a) <= distance: it can still stop before the limit.

        `distance` stacks the distances to the upper limits, then to the lower ones (2n): one call a step.
        """
        a, dt = self._a_max2, self.dt
        return a * (np.sqrt(dt * dt + 2.0 * np.maximum(distance, 0.0) / a) - dt)

    def apply(self, q_prev: NDArray[np.float64], qd_prev: NDArray[np.float64],
              qd_proposed: NDArray[np.float64]) -> FilterResult:
        """The safe next setpoint for a proposed joint velocity, from the (safe) previous setpoint."""
        events: list[str] = []
        dt = self.dt
        v = qd_proposed
        if not np.isfinite(v).all():
            events.append("nonfinite_proposal")
            v = np.zeros_like(qd_prev)  # brake: the acceleration clamp below decelerates toward 0

        brake = self._braking_bound(np.concatenate((self.upper - q_prev, q_prev - self.lower)))
        n = q_prev.size
        hard_hi = np.minimum(self.v_max, brake[:n])
        hard_lo = np.maximum(-self.v_max, -brake[n:])
        hi = np.minimum(hard_hi, qd_prev + self.a_max * dt)
        lo = np.maximum(hard_lo, qd_prev - self.a_max * dt)
        conflict = lo > hi
        if conflict.any():
            for i in np.flatnonzero(conflict):
                events.append(f"override:acceleration:{self._names[i]}")
            lo = np.where(conflict, hard_lo, lo)
            hi = np.where(conflict, hard_hi, hi)
        v_clamped = np.minimum(np.maximum(v, lo), hi)
        change = np.abs(v_clamped - v)
        if (change > 0.0).any():
            trim = TRIM_FRACTION * self.v_max
            events.extend(f"{'trim' if change[i] <= trim[i] else 'clamp'}:velocity:{self._names[i]}"
                          for i in np.flatnonzero(change > 0.0))

        q_next = np.minimum(np.maximum(q_prev + v_clamped * dt, self.lower), self.upper)
        rule = self.violation(q_next)
        if rule is not None:
            events.append(f"scale:{rule}")
            lo_a, hi_a = 0.0, 1.0
            step = q_next - q_prev
            for _ in range(_BISECTION_STEPS):
                mid = 0.5 * (lo_a + hi_a)
                if self.violation(q_prev + mid * step) is None:
                    lo_a = mid
                else:
                    hi_a = mid
            q_next = q_prev + lo_a * step
        qd = (q_next - q_prev) / dt
        return FilterResult(q=q_next, qd=qd, events=tuple(events))
