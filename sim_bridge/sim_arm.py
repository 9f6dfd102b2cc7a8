"""The simulated PSM behind `ArmInterface` / `JawInterface` (CRTK names).

Commands are checked (shape, finite, within the NOMINAL limits of the kinematic config) and refused with a
typed error naming the joint, value and range: a second line of defence behind the servo; nothing is
ever clamped. An accepted command becomes the target of MuJoCo's joint position servos, written once per
control tick: ``ctrl = q_true_cmd + (kv / kp) * v_true_cmd`` (velocity feed-forward, the velocity being the
finite difference of successive streamed commands, or the trajectory's velocity for `move_jp`).
Measurements are the TRUE joints mapped back through the reality gap (what the encoders would say).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.kinematics import PSM
from planner.psm_params import JawSpec, PSMParams
from sim_bridge.errors import InvalidCommand, JointLimitViolation
from sim_bridge.handles import BenchIds, MjHandles, SimTime
from sim_bridge.interfaces import CartesianState, JointState
from sim_bridge.reality_gap import JointGap
from sim_bridge.trajectory import QuinticMove

JAW_NAME = ("jaw",)


def _as_command(x: ArrayLike, size: int, what: str) -> NDArray[np.float64]:
    try:
        v = np.array(x, dtype=np.float64).reshape(-1) if np.ndim(x) else np.array([x], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidCommand(f"{what} must be numeric, got {type(x).__name__}") from exc
    if v.shape != (size,):
        raise InvalidCommand(f"{what} must have {size} values, got shape {np.shape(x)}")
    if not np.isfinite(v).all():
        raise InvalidCommand(f"{what} must be finite, got {v.tolist()}")
    return v


class SimJaw:
    """The jaw angle [rad] = sum of the two blade joints; below 0 squeezes.

    `targets` is the env's servo-target vector (arm joints, then the jaw); the jaw writes its last entry.
    """

    def __init__(self, mj: MjHandles, ids: BenchIds, targets: NDArray[np.float64], jaw: JawSpec, clock: SimTime,
                 velocity_feedforward: bool) -> None:
        self._d = mj.data
        self._ids = ids
        self._targets = targets
        self._clock = clock
        self.lower, self.upper = jaw.lower, jaw.upper
        self._vmax = np.array([jaw.max_velocity])
        self._amax = np.array([jaw.max_acceleration])
        self._ff = float(ids.servo_kv[-1] / ids.servo_kp[-1]) if velocity_feedforward else 0.0
        self._setpoint = float(targets[-1])
        self._traj: QuinticMove | None = None
        self._last_servo_tick = -10

    def _check(self, angle: ArrayLike) -> float:
        a = float(_as_command(angle, 1, "jaw angle")[0])
        if not self.lower <= a <= self.upper:
            raise JointLimitViolation("jaw", a, self.lower, self.upper)
        return a

    def measured_js(self) -> JointState:
        d, ids = self._d, self._ids
        q = np.array([d.qpos[ids.jaw_qpos_adr].sum()])
        v = np.array([d.qvel[ids.jaw_dof_adr].sum()])
        return JointState(JAW_NAME, q, v, np.array([d.actuator_force[ids.jaw_ctrl]]), self._clock.now())

    def setpoint_js(self) -> JointState:
        return JointState(JAW_NAME, np.array([self._setpoint]), np.zeros(1), np.zeros(1), self._clock.now())

    def servo_jp(self, angle: float) -> None:
        a = self._check(angle)
        self._traj = None
        tick = self._clock.tick_index
        v = (a - self._setpoint) / self._clock.period if self._last_servo_tick == tick - 1 else 0.0
        self._last_servo_tick = tick
        self._apply(a, v)

    def move_jp(self, angle: float) -> None:
        a = self._check(angle)
        self._traj = QuinticMove.plan(np.array([self._setpoint]), np.array([a]), self._clock.now(), self._vmax,
                                      self._amax)

    def is_busy(self) -> bool:
        return self._traj is not None

    def _apply(self, a: float, v: float) -> None:
        self._setpoint = a
        self._targets[-1] = a + self._ff * v

    def _before_step(self, t_next: float) -> None:
        if self._traj is not None:
            q, v = self._traj.sample(t_next)
            self._apply(float(q[0]), float(v[0]))
            if t_next >= self._traj.t_end:
                self._traj = None

    def _reset(self) -> None:
        self._traj = None
        self._setpoint = float(self._targets[-1])
        self._last_servo_tick = -10


class SimArm:
    """The simulated PSM: `servo_jp` streams at the control rate; `move_jp` runs a quintic trajectory.

    It reads the joints through `mj` and `ids` and writes the servo targets into `targets` (the env's
    action vector, TRUE joint coordinates: arm joints then the jaw), mapping through the reality `gap`.
    """

    def __init__(self, mj: MjHandles, ids: BenchIds, targets: NDArray[np.float64], params: PSMParams,
                 gap: JointGap, clock: SimTime, velocity_feedforward: bool) -> None:
        self._d = mj.data
        self._ids = ids
        self._targets = targets
        self._clock = clock
        p = params
        self._nominal = PSM(p)
        self._names = tuple(j.name for j in p.joints)
        self._lower = [j.lower for j in p.joints]
        self._upper = [j.upper for j in p.joints]
        self._vmax = np.array([j.max_velocity for j in p.joints])
        self._amax = np.array([j.max_acceleration for j in p.joints])
        n = len(self._names)
        self._ff = (ids.servo_kv[:n] / ids.servo_kp[:n]) if velocity_feedforward else np.zeros(n)
        self._gap = gap
        self._jaw = SimJaw(mj, ids, targets, p.jaw, clock, velocity_feedforward)
        self._setpoint = gap.to_measured(targets[:-1].copy())
        self._setpoint_v = np.zeros(n)
        self._traj: QuinticMove | None = None
        self._last_servo_tick = -10

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def jaw(self) -> SimJaw:
        return self._jaw

    # ------------------------------------------------------------------------- measured

    def measured_js(self) -> JointState:
        d, ids = self._d, self._ids
        q = self._gap.to_measured(d.qpos[ids.arm_qpos_adr])
        v = d.qvel[ids.arm_dof_adr] / self._gap.scales
        return JointState(self._names, q, v, d.actuator_force[ids.arm_ctrl].copy(), self._clock.now())

    def setpoint_js(self) -> JointState:
        return JointState(self._names, self._setpoint.copy(), self._setpoint_v.copy(), np.zeros(len(self._names)),
                          self._clock.now())

    def measured_cp(self) -> CartesianState:
        # Nominal FK of the measured joints (what the dVRK reports), from the one kinematic model.
        return CartesianState(self._nominal.fk(self.measured_js().position), self._clock.now())

    # ------------------------------------------------------------------------- commands

    def _check(self, q: ArrayLike) -> NDArray[np.float64]:
        v = _as_command(q, len(self._names), "joint command")
        for name, x, lo, hi in zip(self._names, v.tolist(), self._lower, self._upper, strict=True):
            if not lo <= x <= hi or math.isnan(x):
                raise JointLimitViolation(name, x, lo, hi)
        return v

    def servo_jp(self, q: ArrayLike) -> None:
        qc = self._check(q)
        self._traj = None
        tick = self._clock.tick_index
        v = (qc - self._setpoint) / self._clock.period if self._last_servo_tick == tick - 1 \
            else np.zeros(len(self._names))
        self._last_servo_tick = tick
        self._apply(qc, v)

    def move_jp(self, q: ArrayLike) -> None:
        qc = self._check(q)
        self._traj = QuinticMove.plan(self._setpoint, qc, self._clock.now(), self._vmax, self._amax)

    def is_busy(self) -> bool:
        return self._traj is not None

    # ------------------------------------------------------------------------- plumbing (SimWorld)

    def _apply(self, q: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        self._setpoint = q
        self._setpoint_v = v
        self._targets[:-1] = self._gap.to_true(q) + self._ff * self._gap.velocity_to_true(v)

    def _before_step(self, t_next: float) -> None:
        if self._traj is not None:
            q, v = self._traj.sample(t_next)
            self._apply(q, v)
            if t_next >= self._traj.t_end:
                self._traj = None
        self._jaw._before_step(t_next)

    def _reset(self) -> None:
        self._traj = None
        self._setpoint = self._gap.to_measured(self._targets[:-1].copy())
        self._setpoint_v = np.zeros(len(self._names))
        self._last_servo_tick = -10
        self._jaw._reset()
