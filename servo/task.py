"""The pick-up task as an explicit state machine: the paper's protocol (Sec. III-D, IV-A; docs/architecture.md).

HOME -> FOLLOW -> PLAN -> PREGRASP -> GRASP -> CLOSE -> VERIFY -> RETURN -> DONE, or FAILED.

- FOLLOW: the controller (MPC or DLS) keeps the tip `follow_offset_ws` above the needle target along ws z
  (the paper: 2.5 cm). When the estimate's still flag has held for `still_hold_s`, go to PLAN.
- PLAN: the grasp planner picks q_pregrasp and q_grasp; `Unreachable` returns to FOLLOW (the assistant
  must move the needle) and is logged with its reason.
- PREGRASP, GRASP, RETURN: Ruckig trajectories (from `planner`), streamed one sample per tick. With
  `replan_at_pregrasp`, the grasp is planned again at the pre-grasp on the newest estimate (`_pregrasp_plan`);
  with `correct_at_grasp`, the grasp pose is corrected at the grasp on the needle-to-tool relative pose
  seen there (`_grasp_correction`, `servo.grasp_correction`), each step logged as a GRASP -> GRASP transition.
- Every Ruckig path is checked before it starts, at the control rate and Ruckig's extrema, against the
  command rules (docs/psm.md; the cone and box of `SafetyConfig`, the dVRK's move_jp limits), and refused,
  never clipped, with `PathOutsideLimits` (rule, quantity, value, limit, sample time). PLAN checks the
  pre-grasp, grasp and close paths: a refusal returns to FOLLOW as `Unreachable` does, reason logged. A
  later refusal (lift, return, a re-planned approach path) is FAILED with the reason; the arm stays at rest.
- CLOSE: the jaw closes to `jaw_closed_rad` and settles.
- VERIFY: the tip lifts `lift_m` along ws z in at least `lift_min_duration_s` and holds `lift_hold_s`; the
  grasp is verified by vision when the needle rose with the tool (within `verify_tolerance_m`), measured
  on MEASURED estimates (TRACKING, not a COASTING prediction) before and after the lift.
- A LOST estimate, or one older than `max_estimate_age_s`, makes the arm brake to rest at the
  acceleration limits and wait there; nothing is ever extrapolated from an old estimate.
- With `latency_aware` (on by default), FOLLOW and PLAN use the estimate predicted from its capture time
  to the control tick (`NeedleEstimate.predicted_to`), and "older than" means older than the stream's
  measured latency by more than `freshness_margin_frames` frame periods (`servo.freshness`), never more
  than `max_prediction_s`. VERIFY still compares measured estimates at their capture times.
- With `grasp_moving` (issue 16, `servo.task_moving`, docs/moving-grasp.md) the needle need never be still:
  PLAN follows from tracking alone and keeps servoing while it plans; PREGRASP, GRASP and CLOSE servo in
  closed loop on the moving, predicted grasp pose; the jaws close when the tool is within tolerance of it
  now and, predicted, at the end of the closing time. VERIFY and RETURN are as above.
Every state has a timeout; every transition is logged with its time and reason.

The task sees the world only as numbers: the measured joints it is given and the estimates. The caller
streams `TaskOutput.q` with ``servo_jp`` and `TaskOutput.jaw` with ``jaw/servo_jp``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimation.state import NeedleEstimate, TrackStatus
from planner.checks import as_transform, as_vector
from planner.command_rules import CommandLimits, CommandRules
from planner.errors import ConfigError, PathOutsideLimits, PlannerError, Unreachable
from planner.frames import inverse, transform
from planner.ik import analytic_ik
from planner.kinematics import PSM
from planner.trajectory import CheckedPaths, JointState, JointTrajectory, MotionLimits, TrajectoryPlanner
from servo.controller import Controller
from servo.errors import require
from servo.freshness import StreamLatency
from servo.grasp_check import needle_rise_ws
from servo.pbvs import pbvs_error, point_velocity_ee
from servo.task_corrections import EndOfMoveCorrections
from servo.task_moving import MovingGrasp
from servo.task_types import (
    TERMINAL,
    GraspPlanLike,
    GraspPlannerLike,
    TaskConfig,
    TaskOutput,
    TaskState,
    Transition,
)
from servo.types import ServoTarget

_START_ACCEL_SHARE = 0.999  # a path's start acceleration within 0.1 % of the limit (`PickupTask._setpoint7`)


class PickupTask(EndOfMoveCorrections, MovingGrasp):
    """The paper's protocol as a state machine (module docstring), stepped once per control tick.

    `marker_points_needle` (3, 3) [m], the marker centres in the needle frame in `MarkerId` order (the
    estimator's needle model), makes VERIFY measure the rise on the markers seen in both images before
    and after the lift, where the estimate is held by measurements. Without it the needle's centre is
    used, which drifts when the jaws hide a marker (the pose then rotates freely about the line through
    the two markers still seen, and the centre is off that line).
    """

    def __init__(self, psm: PSM, controller: Controller, grasp_planner: GraspPlannerLike,
                 T_rc_ws: ArrayLike, T_ws_ee: ArrayLike, config: TaskConfig | None = None,
                 marker_points_needle: ArrayLike | None = None) -> None:
        self.psm = psm
        self.controller = controller
        self.grasp_planner = grasp_planner
        self.T_rc_ws = as_transform(T_rc_ws, "T_rc_ws")
        self.T_ws_ee = as_transform(T_ws_ee, "T_ws_ee")
        self.T_rc_ee = self.T_rc_ws @ self.T_ws_ee
        self.cfg = config or TaskConfig()
        self.marker_points_needle: NDArray[np.float64] | None = None
        if marker_points_needle is not None:
            m = np.asarray(marker_points_needle, dtype=float)
            if m.shape != (3, 3) or not np.isfinite(m).all():
                raise ConfigError("marker_points_needle", m.shape, "a finite (3, 3) array [m], one row per marker")
            self.marker_points_needle = m
        self.dt = controller.dt
        self.trajectories = TrajectoryPlanner(MotionLimits.for_psm(psm))
        sc = controller.config.safety  # the servo's cone and box; the dVRK's move_jp limits (Ruckig's)
        self.paths = CheckedPaths(self.trajectories, CommandRules(psm, CommandLimits.for_psm(
            psm, include_jaw=True, cone_half_angle_rad=sc.cone_half_angle_rad,
            workspace_lower_rc=sc.workspace_lower_rc, workspace_upper_rc=sc.workspace_upper_rc)), 1.0 / self.dt)
        self.transitions: list[Transition] = []
        self.state = TaskState.HOME
        self._t_state = 0.0
        self._jaw = 0.0
        self._q = psm.q_home.copy()
        self._qd = np.zeros(psm.n_joints)
        self._traj: JointTrajectory | None = None
        self._traj_t0 = 0.0
        self._still_since: float | None = None
        self._replan_after = -math.inf
        self._plan: GraspPlanLike | None = None
        self._plan_needle: NDArray[np.float64] | None = None  # T_rc_needle the adopted plan was made on
        self._planning_needle: NDArray[np.float64] | None = None  # ... and the one being planned on
        self._grasp_corrections = 0
        self._legs: list[NDArray[np.float64]] = []  # the rest of a correction's retreat and new approach
        self._lift_before: NeedleEstimate | None = None
        self.verify_measure = ""  # how the last VERIFY measured the rise ('markers TAIL, TIP' or 'centre')
        self._t_plan = math.inf
        # The grasp plan is ready this long after PLAN starts [s] (compute on the sim clock, set by the
        # trial's episode: experiments/trial/compute.py); the arm holds meanwhile. 0: ready at once.
        self.planning_latency_s = 0.0
        self._planning: tuple[float, GraspPlanLike | PlannerError] | None = None  # (started at, result)
        self._before_source = ""
        self._last_measured: NeedleEstimate | None = None  # newest valid estimate with status TRACKING
        self._q_lift: NDArray[np.float64] | None = None
        self.latency = StreamLatency(self.cfg.latency_window_frames)  # measured when `latency_aware`
        self._qdd = np.zeros(psm.n_joints)  # the setpoint's acceleration: a path started in motion starts from it
        self._qd_is_mean = False  # `_qd` is a period's mean (servo, hold), not an instantaneous velocity
        self._close_profile: JointTrajectory | None = None  # the jaw's checked close (grasp_moving)
        self._moving_init()

    def set_camera_calibration(self, T_rc_ee: ArrayLike) -> None:
        """The camera's calibration in /rc changed (tool feedback's correction, docs/tool-feedback.md): every
        later use of an estimate's pose in /ee (FOLLOW, VERIFY, a pose without ``T_rc_needle``) maps through
        `T_rc_ee`; /ws stays where `T_rc_ws` puts it (the follow offset and the lift are along its z)."""
        self.T_rc_ee = as_transform(T_rc_ee, "T_rc_ee")
        self.T_ws_ee = inverse(self.T_rc_ws) @ self.T_rc_ee

    # ---------------------------------------------------------------------------------------- helpers

    def _go(self, t: float, target: TaskState, reason: str) -> None:
        self.transitions.append(Transition(t, self.state, target, reason))
        self.state = target
        self._t_state = t

    def _setpoint7(self) -> JointState:
        """The setpoint (with the jaw) as a path's start state.

        At rest (the usual case: the arm holds first) with no acceleration; in motion with the acceleration it
        has, so that the stream's acceleration is continuous (a path started at 0 while a jerk-limited hold
        was still braking was a 10x jerk spike). That acceleration is held to `_START_ACCEL_SHARE` of the
        limit: the servo accelerates at up to the limit itself (the filter's bound, to round-off), where
        Ruckig needs a start strictly inside. A servo or hold setpoint's velocity is its period's mean,
        (q_k - q_{k-1}) / dt; the velocity at the setpoint itself is half a period's acceleration on."""
        a = np.zeros(self.psm.n_joints)
        qd = self._qd
        if np.any(self._qd):
            a_max = self.psm.max_acceleration * _START_ACCEL_SHARE
            a = np.minimum(np.maximum(self._qdd, -a_max), a_max)
            if self._qd_is_mean:
                qd = self._qd + 0.5 * self.dt * a
        return JointState(np.append(self._q, self._jaw), np.append(qd, 0.0), np.append(a, 0.0))

    def _start_trajectory(self, t: float, q_goal: NDArray[np.float64], jaw_goal: float, what: str,
                          min_duration_s: float = 0.0) -> bool:
        """Start a checked path from the current setpoint; False (and FAILED, with the reason) if refused."""
        try:
            self._traj = self.paths.plan(self._setpoint7(), np.append(q_goal, jaw_goal), what, min_duration_s)
        except PathOutsideLimits as exc:
            self._go(t, TaskState.FAILED, str(exc))
            return False
        self._traj_t0 = t
        return True

    def _check_approach(self, plan: GraspPlanLike) -> JointTrajectory:
        """The grasp and close paths, from rest at the pre-grasp: checked at PLAN, before the arm moves; the
        close path (the jaw's profile, the arm still) is returned."""
        rest, q = np.zeros(7), np.append(plan.q, self.cfg.jaw_open_rad)
        self.paths.plan(JointState(np.append(plan.q_pregrasp, self.cfg.jaw_open_rad), rest, rest), q, "grasp")
        return self.paths.plan(JointState(q, rest, rest), np.append(plan.q, self.cfg.jaw_closed_rad), "close")

    def _elapsed_beyond(self, t: float, extra_s: float) -> bool:
        return t - self._traj_t0 >= require(self._traj, "a trajectory").duration + extra_s

    def _play(self, t: float) -> bool:
        """Advance the running trajectory to time t; True when it has finished."""
        traj = require(self._traj, "a running trajectory")
        local = min(t - self._traj_t0, traj.duration)
        s = traj.at_time(max(local, 0.0))
        self._q, self._qd, self._jaw = s.q[:6].copy(), s.qd[:6].copy(), float(s.q[6])
        self._qdd = s.qdd[:6].copy()
        self._qd_is_mean = False  # Ruckig's velocity is the instantaneous one
        return local >= traj.duration

    def _valid(self, t: float, est: NeedleEstimate | None) -> bool:
        if est is None or est.status is TrackStatus.LOST or est.T_ee_needle is None:
            return False
        c = self.cfg
        if c.latency_aware:
            return self.latency.is_fresh(t, est, c.freshness_margin_frames, c.max_estimate_age_s, c.max_prediction_s)
        return t - est.timestamp <= c.max_estimate_age_s

    def _measured_since(self, t0: float) -> NeedleEstimate | None:
        """The newest valid MEASURED (TRACKING) estimate captured at or after time `t0` [s], if any."""
        est = self._last_measured
        return est if est is not None and est.timestamp >= t0 else None

    def _T_rc_needle(self, est: NeedleEstimate) -> NDArray[np.float64]:
        if est.T_rc_needle is not None:
            return est.T_rc_needle
        return self.T_rc_ee @ est.T_ee_needle  # type: ignore[operator]

    def _servo(self, target: ServoTarget) -> None:
        cmd = self.controller.step(target)
        self._qdd = (cmd.qd - self._qd) / self.dt
        self._q, self._qd, self._qd_is_mean = cmd.q, cmd.qd, True

    def _follow_target(self, target_rc: NDArray[np.float64], est: NeedleEstimate | None) -> ServoTarget:
        """FOLLOW's goal; with `predict_target`, moving with the followed point's filtered velocity (the
        needle filter's constant-velocity prediction over the MPC's horizon: `ServoTarget.v_rc`)."""
        target = ServoTarget.position(target_rc)
        if not self.cfg.predict_target or est is None:
            return target
        v_ee = point_velocity_ee(est, self.cfg.follow_point_needle)
        return target if v_ee is None else target.moving(self.T_rc_ee[:3, :3] @ v_ee)

    def _follow(self, est: NeedleEstimate) -> None:
        """One servo step to the paper's following goal (the offset above the needle)."""
        T_ee_needle = require(est.T_ee_needle, "a needle pose")
        p_ee = T_ee_needle[:3, :3] @ np.array(self.cfg.follow_point_needle) + T_ee_needle[:3, 3]
        err = pbvs_error(p_ee, self.T_ws_ee, self.T_rc_ws, self.psm.fk(self._q), self.cfg.follow_offset_ws)
        self._servo(self._follow_target(err.target_rc, est))

    def _hold(self) -> None:
        """Brake to rest and stay there (no target is extrapolated)."""
        cmd = self.controller.brake()
        self._qdd = (cmd.qd - self._qd) / self.dt
        self._q, self._qd, self._qd_is_mean = cmd.q, cmd.qd, True

    def _start_close(self, t: float, reason: str) -> None:
        """A moving grasp: the jaws start the close profile checked at PLAN; the arm keeps tracking."""
        self._traj, self._traj_t0 = require(self._close_profile, "the close profile"), t
        self._go(t, TaskState.CLOSE, reason)

    # ------------------------------------------------------------------------------------------- API

    def start(self, t: float, q_measured: ArrayLike, jaw_measured: float = 0.0) -> None:
        """Begin at HOME from the measured state (the arm at rest)."""
        self._q = as_vector(q_measured, self.psm.n_joints, "q_measured").copy()
        self._qd = np.zeros(self.psm.n_joints)
        self._jaw = float(jaw_measured)
        self.controller.reset(self._q)
        self._home_tip_rc, self._lost_since = self.psm.fk(self._q)[:3, 3].copy(), None
        self.latency = StreamLatency(self.cfg.latency_window_frames)  # a new run: a new stream
        self.transitions.clear()
        self.state = TaskState.HOME
        self._t_state = t
        self._go(t, TaskState.FOLLOW, "started")

    def step(self, t: float, estimate: NeedleEstimate | None) -> TaskOutput:
        """One control tick at time t [s] with the newest estimate (or None)."""
        if self.cfg.latency_aware:
            self.latency.observe(t, estimate)
        valid = self._valid(t, estimate)
        if valid and estimate is not None and estimate.status is TrackStatus.TRACKING:
            self._last_measured = estimate
        if valid and estimate is not None and self.cfg.latency_aware:
            estimate = estimate.predicted_to(t)  # FOLLOW and PLAN use the needle as it is now
        s = self.state
        mode = "idle"
        timeout = self.cfg.follow_timeout_s if s is TaskState.FOLLOW else self.cfg.motion_timeout_s
        if s not in TERMINAL and t - self._t_state > timeout:
            self._go(t, TaskState.FAILED, f"timeout in {s.value} after {timeout:g} s")
            s = self.state

        if s is TaskState.FOLLOW:
            if not valid:
                if self.cfg.grasp_moving:
                    mode = self._moving_follow_lost(t)
                else:
                    mode = "hold"
                    self._hold()
                self._still_since = None
            else:
                self._lost_since = None
                self._follow(require(estimate, "an estimate"))
                mode = "servo"
                tracking = estimate is not None and estimate.status is TrackStatus.TRACKING
                if self.cfg.grasp_moving:
                    if self._moving_ready_to_plan(t, estimate, tracking) and t >= self._replan_after:
                        self._go(t, TaskState.PLAN, f"needle tracked for {self.cfg.moving_track_s:.2f} s "
                                                    "(a moving grasp: no wait for stillness)")
                        self._t_plan = t
                else:
                    if tracking and estimate is not None and estimate.still:
                        self._still_since = t if self._still_since is None else self._still_since
                    else:
                        self._still_since = None
                    if (self._still_since is not None and t - self._still_since >= self.cfg.still_hold_s
                            and t >= self._replan_after):
                        self._go(t, TaskState.PLAN, f"needle still for {t - self._still_since:.2f} s")
                        self._t_plan = t
        elif s is TaskState.PLAN:
            mode = "hold"
            if self.cfg.grasp_moving and valid:
                mode = "servo"  # a moving needle: keep following while the planner works
                self._follow(require(estimate, "an estimate"))
            else:
                self._hold()
            if not valid:
                self._planning = None
                self._go(t, TaskState.FOLLOW, "estimate lost or stale while planning")
            elif (result := self._plan_result(t, require(estimate, "an estimate"))) is not None:
                try:
                    if isinstance(result, PlannerError):
                        raise result
                    self._plan, self._plan_needle, self._grasp_corrections = result, self._planning_needle, 0
                    self._legs = []
                    if self.cfg.grasp_moving:  # closed loop from here: no path to the pre-grasp
                        self._close_profile = self._check_approach(result)
                        self._adopt_moving_plan(result)
                        self._plan_jaw_opening(t)
                        self._go(t, TaskState.PREGRASP, "grasp planned (moving: servo to the pre-grasp)")
                    else:
                        traj = self.paths.plan(self._setpoint7(),
                                               np.append(result.q_pregrasp, self.cfg.jaw_open_rad), "pregrasp")
                        self._check_approach(result)
                        self._traj, self._traj_t0 = traj, t
                        self._go(t, TaskState.PREGRASP, "grasp planned")
                except (Unreachable, PathOutsideLimits) as exc:
                    self._replan_after = t + self.cfg.replan_wait_s
                    self._still_since = None
                    kind = "path refused" if isinstance(exc, PathOutsideLimits) else "unreachable"
                    self._go(t, TaskState.FOLLOW, f"{kind}: {exc}")
                except PlannerError as exc:
                    self._go(t, TaskState.FAILED, f"planning error: {exc}")
        elif s in (TaskState.PREGRASP, TaskState.GRASP) and self.cfg.grasp_moving:
            closing_s = require(self._close_profile, "the close profile").duration
            mode = self._moving_approach(t, estimate if valid else None, closing_s)
        elif s is TaskState.CLOSE and self.cfg.grasp_moving:
            done, mode = self._moving_close(t, estimate if valid else None)
            if done:
                closed_at = self._traj_t0 + require(self._traj, "a trajectory").duration
                self._before_source = "after closing"
                self._begin_lift(t, self._measured_since(closed_at))
        elif s in (TaskState.PREGRASP, TaskState.GRASP, TaskState.RETURN):
            mode = "trajectory"
            if self._play(t):
                if s is TaskState.PREGRASP:
                    plan, why = self._pregrasp_plan(t, estimate if valid else None)
                    if plan is not None and self._start_trajectory(t, np.asarray(plan.q), self.cfg.jaw_open_rad,
                                                                   "grasp"):
                        self._go(t, TaskState.GRASP, "at pre-grasp" + why)
                elif s is TaskState.GRASP:
                    self._at_grasp(t)
                else:
                    self._go(t, TaskState.DONE, "home with a verified grasp")
        elif s is TaskState.CLOSE:
            mode = "trajectory"
            if self._play(t) and self._elapsed_beyond(t, self.cfg.jaw_settle_s):
                # The needle before the lift: the newest measured estimate taken after the jaw closed; if the
                # jaws hid too much for one, the newest since PLAN (the assistant held the needle still since).
                closed_at = self._traj_t0 + require(self._traj, "a trajectory").duration
                before = self._measured_since(closed_at)
                self._before_source = "after closing"
                if before is None:
                    before, self._before_source = self._measured_since(self._t_plan), "since planning"
                self._begin_lift(t, before)
        elif s is TaskState.VERIFY:
            mode = "trajectory"
            if self._play(t) and self._elapsed_beyond(t, self.cfg.lift_hold_s):
                # After: the newest measured estimate taken while holding at the top (one dropped or late
                # frame at this very tick must not fail a held grasp; one from before the lift never counts).
                lifted_at = self._traj_t0 + require(self._traj, "a trajectory").duration
                self._finish_verify(t, self._measured_since(lifted_at))
        else:
            mode = "idle"
        if self.cfg.grasp_moving:
            self._record_tool(t)
        return TaskOutput(t=t, state=self.state, q=self._q.copy(), jaw=self._jaw, mode=mode,
                          reacquire=self._take_reacquire())

    def _plan_result(self, t: float, est: NeedleEstimate) -> GraspPlanLike | PlannerError | None:
        """The planner runs on the first PLAN tick's estimate; its plan (or error) is returned once
        `planning_latency_s` has passed, None before (plan not ready yet: the arm holds)."""
        if self._planning is None:
            try:
                self._planning_needle = self._T_rc_needle(est)
                answer: GraspPlanLike | PlannerError = self.grasp_planner.plan(self._planning_needle, self._q)
            except PlannerError as exc:
                answer = exc
            self._planning = (t, answer)
        t0, answer = self._planning
        if t - t0 < self.planning_latency_s - 1e-9:  # 1e-9 s: tick times are k x period in floating point
            return None
        self._planning = None
        return answer

    def _begin_lift(self, t: float, est: NeedleEstimate | None) -> None:
        if est is None:
            self._go(t, TaskState.FAILED, "no measured estimate to verify the grasp against")
            return
        self._lift_before = est
        T_tip = self.psm.fk(self._q)
        up_rc = self.T_rc_ws[:3, :3] @ np.array([0.0, 0.0, self.cfg.lift_m])
        try:
            self._q_lift = analytic_ik(self.psm, transform(T_tip[:3, :3], T_tip[:3, 3] + up_rc), q_ref=self._q)
        except Unreachable as exc:
            self._go(t, TaskState.FAILED, f"lift unreachable: {exc}")
            return
        if self._start_trajectory(t, self._q_lift, self.cfg.jaw_closed_rad, "lift", self.cfg.lift_min_duration_s):
            self._go(t, TaskState.VERIFY, "jaw closed; lifting")

    def _rise_ws(self, before: NeedleEstimate, after: NeedleEstimate) -> NDArray[np.float64]:
        rise, measure = needle_rise_ws(before, after, self.T_rc_ee, self.T_rc_ws, self.marker_points_needle)
        self.verify_measure = f"{measure}; before the lift: {self._before_source}"
        return rise

    def _finish_verify(self, t: float, est: NeedleEstimate | None) -> None:
        if est is None or self._lift_before is None:
            self._go(t, TaskState.FAILED, "no measured estimate after the lift")
            return
        rise = self._rise_ws(self._lift_before, est)
        if self.cfg.grasp_moving:  # the tool moved with the assistant's hand before the lift: compare with it
            miss = float(np.linalg.norm(rise - self.tool_rise_ws(self._lift_before.time_of_pose, est.time_of_pose)))
        else:
            miss = float(np.linalg.norm(rise - np.array([0.0, 0.0, self.cfg.lift_m])))
        if miss > self.cfg.verify_tolerance_m:
            self._go(t, TaskState.FAILED, f"needle did not follow the lift: off by {miss * 1e3:.1f} mm "
                                          f"(on the {self.verify_measure})")
            return
        if not self._start_trajectory(t, self.psm.q_home, self.cfg.jaw_closed_rad, "return"):
            return
        self._go(t, TaskState.RETURN, f"grasp verified (needle followed the lift to {miss * 1e3:.1f} mm, "
                                      f"on the {self.verify_measure})")
