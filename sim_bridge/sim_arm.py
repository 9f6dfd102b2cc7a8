"""The simulated PSM behind `ArmInterface` / `JawInterface` (CRTK names).

Commands are checked (shape, finite, then the command rules of `planner.command_rules`: the NOMINAL joint
limits of the kinematic config with the insertion >= the 45 mm RCM rule, and the cone, the tip box and the
velocity limit when given `command_rules` with them; docs/psm.md) and refused with a typed error naming the
joint or quantity, value and range: a second line of defence behind the servo and the task's path check;
nothing is ever clamped. The velocity a `servo_jp` command asks for is its step from the current set-point
over the time since that set-point was set (at least one tick): a jump after a pause is a fast command too.
An accepted command becomes the target of MuJoCo's joint position servos, written once per
control tick: ``ctrl = q_true_cmd + (kv / kp) * v_true_cmd`` (velocity feed-forward, the velocity being the
finite difference of successive streamed commands, or the trajectory's velocity for `move_jp`).
Measurements are the TRUE joints mapped back through the reality gap (what the encoders would say). A
gap with non-rigid parts (`RealityGap.is_rigid` false) adds `GapDynamics`: the servo stops short, the link
lags through backlash, the wrist deflects under the grip and the shaft sags, and `measured_js` reads the
motor side (docs/reality-gap.md, "Presets"); `gap_state` snapshots it for the trial record.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.command_rules import JOINT_RULES, CommandLimits, CommandRules
from planner.kinematics import PSM
from planner.psm_params import JawSpec, PSMParams
from sim_bridge.errors import CommandOutsideRules, InvalidCommand, JointLimitViolation
from sim_bridge.gap_model import GapDynamics, GapState, grip_load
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
                 gap: JointGap, clock: SimTime, velocity_feedforward: bool,
                 command_rules: CommandRules | None = None) -> None:
        self._d = mj.data
        self._ids = ids
        self._targets = targets
        self._clock = clock
        p = params
        self._nominal = PSM(p)
        # Default: the joint rules only (the sim config has no cone or box; the servo's are SafetyConfig's).
        self._rules = command_rules or CommandRules(self._nominal, CommandLimits.for_psm(self._nominal,
                                                                                       velocity_scale=None))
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
        self._setpoint_t = clock.now()  # when the set-point was last set [s] (the streamed velocity's base)
        self._traj: QuinticMove | None = None
        self._last_servo_tick = -10
        self._mj = mj
        self._dyn: GapDynamics | None = None
        self._ff_true = np.zeros(n)  # the last command's velocity feed-forward, TRUE coordinates
        if gap.config is not None and not gap.config.is_rigid:
            R_world_rc = self._d.xmat[ids.rcm_body].reshape(3, 3)
            self._dyn = GapDynamics(gap.config, gap, self._nominal, R_world_rc.T @ mj.model.opt.gravity)
            self._jaw_torque_limit = float(mj.model.actuator_forcerange[ids.jaw_ctrl][1])
            self._start_gap_episode(None)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def jaw(self) -> SimJaw:
        return self._jaw

    # ------------------------------------------------------------------------- measured

    def measured_js(self) -> JointState:
        d, ids = self._d, self._ids
        q = self._gap.to_measured(d.qpos[ids.arm_qpos_adr]) if self._dyn is None \
            else self._dyn.measured(d.qpos[ids.arm_qpos_adr], self._grip_load())
        v = d.qvel[ids.arm_dof_adr] / self._gap.scales
        return JointState(self._names, q, v, d.actuator_force[ids.arm_ctrl].copy(), self._clock.now())

    def setpoint_js(self) -> JointState:
        return JointState(self._names, self._setpoint.copy(), self._setpoint_v.copy(), np.zeros(len(self._names)),
                          self._clock.now())

    def measured_cp(self) -> CartesianState:
        # Nominal FK of the measured joints (what the dVRK reports), from the one kinematic model.
        return CartesianState(self._nominal.fk(self.measured_js().position), self._clock.now())

    # ------------------------------------------------------------------------- commands

    def _check(self, q: ArrayLike, streamed: bool = False) -> NDArray[np.float64]:
        v = _as_command(q, len(self._names), "joint command")
        bad = self._rules.position_violation(v)
        if bad is None and streamed and self._rules.limits.max_velocity is not None:
            dt = max(self._clock.period, self._clock.now() - self._setpoint_t)
            bad = self._rules.first_violation(v, (v - self._setpoint) / dt)
        if bad is None:
            return v
        if bad.rule in JOINT_RULES:  # the insertion rule reports its 45 mm as the lower limit
            raise JointLimitViolation(bad.quantity, bad.value, bad.lower, bad.upper)
        raise CommandOutsideRules(bad.rule, bad.quantity, bad.value, bad.lower, bad.upper)

    def servo_jp(self, q: ArrayLike) -> None:
        qc = self._check(q, streamed=True)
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
        self._setpoint_t = self._clock.now()
        if self._dyn is None:
            self._targets[:-1] = self._gap.to_true(q) + self._ff * self._gap.velocity_to_true(v)
            return
        self._dyn.command(q)
        self._ff_true = self._ff * self._gap.velocity_to_true(v)
        self._targets[:-1] = self._dyn.true_joints(self._grip_load()) + self._ff_true

    def _before_step(self, t_next: float) -> None:
        if self._traj is not None:
            q, v = self._traj.sample(t_next)
            self._apply(q, v)
            if t_next >= self._traj.t_end:
                self._traj = None
        self._jaw._before_step(t_next)
        if self._dyn is not None:  # the grip load changes while the arm holds still
            self._targets[:-1] = self._dyn.true_joints(self._grip_load()) + self._ff_true

    def _reset(self, episode_seed: int | None = None) -> None:
        self._traj = None
        self._setpoint = self._gap.to_measured(self._targets[:-1].copy())
        self._setpoint_v = np.zeros(len(self._names))
        self._setpoint_t = self._clock.now()
        self._last_servo_tick = -10
        self._jaw._reset()
        if self._dyn is not None:
            self._start_gap_episode(episode_seed)

    # ------------------------------------------------------------------------- the reality gap

    def _grip_load(self) -> float:
        return grip_load(float(self._d.actuator_force[self._ids.jaw_ctrl]), self._jaw_torque_limit)

    def _start_gap_episode(self, episode_seed: int | None) -> None:
        """Draw the episode's random gap and put the TRUE arm at rest where it now holds the home command
        (the env reset it to the rigid map's home)."""
        assert self._dyn is not None
        self._setpoint = self._gap.to_measured(self._targets[:-1].copy())  # the home command
        self._dyn.reset(self._setpoint, episode_seed)
        self._ff_true = np.zeros(len(self._names))
        q_true = self._dyn.true_joints(0.0)
        self._targets[:-1] = q_true
        d, ids = self._d, self._ids
        d.qpos[ids.arm_qpos_adr] = q_true
        d.qvel[ids.arm_dof_adr] = 0.0
        mujoco.mj_forward(self._mj.model, d)

    def gap_state(self) -> GapState:
        """The reality gap now, for the trial record (ground truth: never for the control loop)."""
        d, ids = self._d, self._ids
        q_true = d.qpos[ids.arm_qpos_adr].copy()
        q_meas = self.measured_js().position
        if self._dyn is not None:
            return self._dyn.state(self._clock.now(), q_meas, q_true, self._grip_load())
        z = np.zeros(len(self._names))
        c = self._setpoint.copy()
        return GapState(self._clock.now(), c, c.copy(), c.copy(), q_meas, q_true, self._gap.offsets.copy(), z, z.copy(),
                        z.copy(), z.copy(), 0.0)
