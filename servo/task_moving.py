"""The grasp of a needle that never holds still, a part of `servo.task.PickupTask` (issue 16;
docs/moving-grasp.md). On with `TaskConfig.grasp_moving`; off, the paper's protocol is unchanged.

- FOLLOW goes to PLAN once the estimate has been TRACKING for `moving_track_s`: no wait for stillness.
- PLAN keeps following while the planner works; its plan becomes two poses relative to the needle it was
  planned on (the pre-grasp and the grasp in the needle frame).
- PREGRASP and GRASP servo, in closed loop and under the chosen law, on that pose carried by the newest
  estimate predicted to the tick, moving with the needle filter's velocities (`ServoTarget.moving`: the
  MPC tracks its constant-velocity prediction over the horizon; DLS reacts to the error). PREGRASP ends
  when the tip is within `moving_arrive_m` / `moving_arrive_rad` of its goal.
- GRASP closes the jaws when the tool-to-grasp error is within `moving_close_tolerance_m` and
  `moving_close_tolerance_rad` now and, predicted, within `moving_capture_tolerance_m` / `_rad` at the end
  of the closing time: a straight line fitted to the error over the last `moving_fit_window_s` (the
  relative pose's constant-velocity prediction), evaluated now and then.
- A goal that jumps more than `moving_jump_m` / `_rad` from the last one servoed on is not followed (the
  arm holds); after `moving_implausible_s` of such goals, or `moving_grasp_timeout_s` in GRASP without
  closing, the approach is abandoned: back to FOLLOW, which plans again. After a jump it plans only on
  `moving_track_s` of fresh tracking, and asks the estimator to start over (`TaskOutput.reacquire`, with
  `moving_reacquire_on_jump`).
- FOLLOW without a valid estimate for `moving_lost_home_s` servoes the tip back to where the trial
  started, the view from which the needle was first found, until the needle is seen again.
- CLOSE: the jaws follow the checked close profile while the arm keeps tracking the grasp; once the
  commanded jaw reaches `moving_grip_jaw_rad` (the jaws at the wire), the arm brakes to rest and holds,
  and the jaw closes on, settling for `jaw_settle_s`; then VERIFY's lift, as in the paper's protocol
  (Ruckig starts from the setpoint's velocity and acceleration, ~0 by then). The rise is measured against
  the tool's own motion between the two estimates.

A mixin: the state it reads (annotated below) and the helpers it calls are the task's.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from estimation.state import NeedleEstimate
from planner.frames import inverse, rotation_angle, so3_log
from planner.trajectory import CheckedPaths, JointState, JointTrajectory
from servo.errors import require
from servo.pbvs import point_velocity_ee
from servo.task_types import GraspPlanLike, TaskConfig, TaskState
from servo.types import ServoTarget

if TYPE_CHECKING:
    from planner.kinematics import PSM

Array = NDArray[np.float64]

# The tool's path is kept this long [s] for VERIFY's comparison: more than the close, the settle and the
# 0.12 s an estimate may be old by (max_estimate_age_s), so the capture time of the estimate "before the
# lift" is always inside it.
_TOOL_HISTORY_S = 3.0


class MovingGrasp:
    """`PickupTask`'s closed-loop approach to a moving needle (module docstring)."""

    psm: PSM
    cfg: TaskConfig
    paths: CheckedPaths
    dt: float
    T_rc_ee: Array
    T_rc_ws: Array
    _q: Array
    _qd: Array
    _jaw: float
    _traj: JointTrajectory | None
    _traj_t0: float
    _plan: GraspPlanLike | None
    _plan_needle: Array | None
    _t_state: float

    def _moving_init(self) -> None:
        self._T_needle_pregrasp: Array | None = None
        self._T_needle_grasp: Array | None = None
        self._tracking_since: float | None = None
        self._tool_path: deque[tuple[float, Array]] = deque()
        self._grasp_errors: deque[tuple[float, Array]] = deque()  # (t, tool-to-grasp error) in GRASP
        self._accepted_goal: Array | None = None  # the last goal servoed on (`_plausible`)
        self._rejected_since: float | None = None
        self._jump = (0.0, 0.0)
        self._reacquire = False  # ask the estimator to start over (read once by `_take_reacquire`)
        self._lost_since: float | None = None  # FOLLOW without a valid estimate since [s]
        self._home_tip_rc: Array | None = None  # the tip where the trial started [m] in /rc
        self._open_profile: JointTrajectory | None = None
        self._open_t0 = 0.0
        self.moving_close_error: tuple[float, float] | None = None  # predicted (m, rad) when the jaws closed

    # -------------------------------------------------------------------------------------- helpers

    def _record_tool(self, t: float) -> None:
        """Keep the tool's commanded tip in /rc for VERIFY (only with `grasp_moving`)."""
        self._tool_path.append((t, self.psm.fk(self._q)[:3, 3].copy()))
        while self._tool_path and self._tool_path[0][0] < t - _TOOL_HISTORY_S:
            self._tool_path.popleft()

    def _tool_at(self, t: float) -> Array:
        """The commanded tip in /rc [m] at the recorded tick nearest to time `t` [s]."""
        if not self._tool_path:
            return self.psm.fk(self._q)[:3, 3]
        return min(self._tool_path, key=lambda item: abs(item[0] - t))[1]

    def tool_rise_ws(self, t_before: float, t_after: float) -> Array:
        """The tool tip's motion in /ws [m] between two capture times: the needle held by the jaws moves alike."""
        return self.T_rc_ws[:3, :3].T @ (self._tool_at(t_after) - self._tool_at(t_before))

    def _adopt_moving_plan(self, plan: GraspPlanLike) -> None:
        """The plan as two poses in the frame of the needle it was planned on."""
        T_needle_rc = inverse(require(self._plan_needle, "the needle the plan was made on"))
        self._T_needle_pregrasp = T_needle_rc @ self.psm.fk(np.asarray(plan.q_pregrasp))
        self._T_needle_grasp = T_needle_rc @ self.psm.fk(np.asarray(plan.q))
        self._accepted_goal, self._rejected_since = None, None

    def _moving_goal(self, est: NeedleEstimate, T_needle_goal: Array) -> tuple[Array, ServoTarget]:
        """The goal pose in /rc on this estimate, and the servo target moving with it."""
        T_rc_needle = self._T_rc_needle(est)
        T_rc_goal = T_rc_needle @ T_needle_goal
        target = ServoTarget.pose(T_rc_goal)
        if not self.cfg.predict_target:  # the goal as it is now: the MPC, too, then reacts to the error
            return T_rc_goal, target
        R_rc_ee = self.T_rc_ee[:3, :3]
        # The goal's origin in the needle frame, for the velocity of that point.
        v_ee = point_velocity_ee(est, T_needle_goal[:3, 3])
        if v_ee is None:
            return T_rc_goal, target
        w_rc = None if est.angular_velocity is None else R_rc_ee @ np.asarray(est.angular_velocity)
        return T_rc_goal, target.moving(R_rc_ee @ v_ee, w_rc)

    def _pose_error(self, T_rc_goal: Array) -> tuple[float, float]:
        """Tip to goal now: position [m] and rotation angle [rad]."""
        T = self.psm.fk(self._q)
        return float(np.linalg.norm(T[:3, 3] - T_rc_goal[:3, 3])), rotation_angle(T[:3, :3].T @ T_rc_goal[:3, :3])

    def _observe_grasp_error(self, t: float, T_rc_goal: Array) -> None:
        """Keep the tool-to-grasp error (position [m], rotation vector [rad] in the tip frame) for the fit."""
        T = self.psm.fk(self._q)
        e = np.concatenate((T_rc_goal[:3, 3] - T[:3, 3], so3_log(T[:3, :3].T @ T_rc_goal[:3, :3])))
        self._grasp_errors.append((t, e))
        while self._grasp_errors and self._grasp_errors[0][0] < t - self.cfg.moving_fit_window_s:
            self._grasp_errors.popleft()

    def predicted_close_error(self, closing_s: float) -> tuple[float, float, float, float] | None:
        """The tool-to-grasp error now and at the end of the closing time: (position now [m], angle now
        [rad], position then [m], angle then [rad]); None until `moving_fit_window_s` of errors is kept.

        A straight line fitted (least squares) to the error over the window, evaluated now and `closing_s`
        ahead: the relative pose's constant-velocity prediction. The fit, not the last sample and the two
        velocities: the setpoint's velocity carries the solver's tick-to-tick noise and the needle's the
        filter's, and 0.8 s of either alone was off by 3-8 mm in the first sim trials."""
        errors = self._grasp_errors
        if not errors or errors[-1][0] - errors[0][0] < self.cfg.moving_fit_window_s - 0.5 * self.dt:
            return None
        t = np.array([item[0] for item in errors])
        e = np.array([item[1] for item in errors])
        tc = t - t[-1]
        A = np.column_stack((np.ones_like(tc), tc))
        (e_now, slope), *_ = np.linalg.lstsq(A, e, rcond=None)
        e_then = e_now + slope * closing_s
        return (float(np.linalg.norm(e_now[:3])), float(np.linalg.norm(e_now[3:])),
                float(np.linalg.norm(e_then[:3])), float(np.linalg.norm(e_then[3:])))

    # --------------------------------------------------------------------------------------- states

    def _moving_ready_to_plan(self, t: float, est: NeedleEstimate | None, tracking: bool) -> bool:
        """FOLLOW -> PLAN without stillness: the estimate has been TRACKING for `moving_track_s`."""
        if est is None or not tracking:
            self._tracking_since = None
            return False
        self._tracking_since = t if self._tracking_since is None else self._tracking_since
        return t - self._tracking_since >= self.cfg.moving_track_s

    def _plausible(self, t: float, T_rc_goal: Array) -> bool:
        """Whether this tick's goal is within `moving_jump_m` / `_rad` of the last one servoed on (a needle
        estimate that jumped, e.g. flipped or mis-associated round the open jaws, is not followed). After
        `moving_implausible_s` of rejected goals the approach is abandoned (`_abandon`)."""
        c, last = self.cfg, self._accepted_goal
        if last is not None:
            jump_m = float(np.linalg.norm(T_rc_goal[:3, 3] - last[:3, 3]))
            jump_rad = rotation_angle(last[:3, :3].T @ T_rc_goal[:3, :3])
            if jump_m > c.moving_jump_m or jump_rad > c.moving_jump_rad:
                self._rejected_since = t if self._rejected_since is None else self._rejected_since
                self._jump = (jump_m, jump_rad)
                return False
        self._accepted_goal, self._rejected_since = T_rc_goal, None
        return True

    def _abandoned(self, t: float) -> bool:
        """Back to FOLLOW (the arm servos up to the following goal, the grasp is planned again) when the
        goal has been implausible for `moving_implausible_s`, or GRASP has not closed in `moving_grasp_timeout_s`."""
        c = self.cfg
        why = ""
        if self._rejected_since is not None and t - self._rejected_since >= c.moving_implausible_s:
            jump_m, jump_rad = self._jump
            why = (f"the needle's estimate jumped {jump_m * 1e3:.1f} mm, {math.degrees(jump_rad):.1f} deg from the "
                   f"goal servoed on, for {c.moving_implausible_s:g} s")
        elif self.state is TaskState.GRASP and t - self._t_state >= c.moving_grasp_timeout_s:  # type: ignore[attr-defined]
            why = f"not within the closing tolerance in {c.moving_grasp_timeout_s:g} s"
        if not why:
            return False
        if self._rejected_since is not None:
            # The estimate jumped: plan again on fresh tracking only (the time tracked before the jump vouches
            # for nothing), from a fresh search with `moving_reacquire_on_jump`. An approach that merely timed
            # out is planned again at once, from where the tool is.
            self._tracking_since, self._reacquire = None, c.moving_reacquire_on_jump
        self._accepted_goal, self._rejected_since = None, None
        self._go(t, TaskState.FOLLOW, f"moving grasp abandoned: {why}; planning again")
        return True

    def _take_reacquire(self) -> bool:
        """Whether the estimator should start over (`TaskOutput.reacquire`); True at most once per request."""
        asked, self._reacquire = self._reacquire, False
        return asked

    def _moving_follow_lost(self, t: float) -> str:
        """FOLLOW without a valid estimate: hold, and after `moving_lost_home_s` servo the tip back to where
        the trial started (no needle pose is extrapolated). The mode streamed."""
        self._lost_since = t if self._lost_since is None else self._lost_since
        wait_s = self.cfg.moving_lost_home_s
        if wait_s is None or t - self._lost_since < wait_s:
            self._hold()
            return "hold"
        self._servo(ServoTarget.position(require(self._home_tip_rc, "the tip at the trial's start")))
        return "servo"

    def _moving_approach(self, t: float, est: NeedleEstimate | None, closing_s: float) -> str:
        """One PREGRASP or GRASP tick on the moving needle; the mode streamed ('servo' or 'hold')."""
        if self._abandoned(t):
            self._hold()
            return "hold"
        if est is None:
            self._hold()  # no valid estimate: brake, never extrapolate (the module docstring of servo.task)
            return "hold"
        c = self.cfg
        if self.state is TaskState.PREGRASP:  # type: ignore[attr-defined]
            T_goal, target = self._moving_goal(est, require(self._T_needle_pregrasp, "a moving plan"))
            if not self._plausible(t, T_goal):
                self._hold()
                return "hold"
            self._servo(target)
            opened = self._open_jaw(t)
            dp, dr = self._pose_error(T_goal)
            if opened and dp <= c.moving_arrive_m and dr <= c.moving_arrive_rad:
                self._grasp_errors.clear()
                self._accepted_goal = None  # the goal moves from the pre-grasp to the grasp, 15 mm on
                self._go(t, TaskState.GRASP, f"at the moving pre-grasp ({dp * 1e3:.2f} mm, {math.degrees(dr):.2f} deg)")
            return "servo"
        T_goal, target = self._moving_goal(est, require(self._T_needle_grasp, "a moving plan"))
        if not self._plausible(t, T_goal):
            self._hold()
            return "hold"
        self._servo(target)
        self._observe_grasp_error(t, T_goal)
        # Now and at the end of the close: the end alone would let an approach still closing in at speed
        # "arrive" 0.8 s ahead, where the servo will in fact slow down.
        prediction = self.predicted_close_error(closing_s)
        if prediction is None:
            return "servo"
        dp_now, dr_now, dp, dr = prediction
        if (dp_now <= c.moving_close_tolerance_m and dr_now <= c.moving_close_tolerance_rad
                and dp <= c.moving_capture_tolerance_m and dr <= c.moving_capture_tolerance_rad):
            self.moving_close_error = (dp, dr)
            self._start_close(t, f"closing on the moving needle: {dp_now * 1e3:.2f} mm, {math.degrees(dr_now):.2f} "
                                 f"deg now, predicted {dp * 1e3:.2f} mm, {math.degrees(dr):.2f} deg at the end "
                                 f"of the {closing_s:.2f} s close")
        return "servo"

    def _open_jaw(self, t: float) -> bool:
        """The jaw along its checked opening profile, from PREGRASP's start; True once open."""
        traj = require(self._open_profile, "the opening profile")
        local = min(t - self._open_t0, traj.duration)
        self._jaw = float(traj.at_time(max(local, 0.0)).q[6])
        return local >= traj.duration

    def _plan_jaw_opening(self, t: float) -> None:
        """The jaw's opening, checked like every path (the arm's part of it stays where it is: the servo
        moves the arm)."""
        rest = np.zeros(7)
        here = np.append(self._q, self._jaw)
        self._open_profile = self.paths.plan(JointState(here, rest, rest), np.append(self._q, self.cfg.jaw_open_rad),
                                             "open")
        self._open_t0 = t

    def _moving_close(self, t: float, est: NeedleEstimate | None) -> tuple[bool, str]:
        """One CLOSE tick: while the jaw follows the close profile the arm keeps tracking the grasp; once
        the commanded jaw reaches `moving_grip_jaw_rad` (the jaws at the wire) the arm brakes to rest and
        holds. From there on the needle is gripped: its estimate, seen round the jaws, is no longer
        independent of the tool, and tracking it on pulled the needle along the jaws or out of them, against
        the assistant's hand (TaskConfig). True when the jaw has closed and settled; the mode streamed."""
        traj = require(self._traj, "the close profile")
        local = min(t - self._traj_t0, traj.duration)
        self._jaw = float(traj.at_time(max(local, 0.0)).q[6])
        T_goal, target = (None, None) if est is None else self._moving_goal(
            est, require(self._T_needle_grasp, "a moving plan"))
        if (T_goal is None or target is None or self._jaw <= self.cfg.moving_grip_jaw_rad
                or not self._plausible(t, T_goal)):
            self._hold()
            mode = "hold"
        else:
            self._servo(target)
            mode = "servo"
        # The lift starts from rest, as in the paper's protocol (its minimum duration is a time scaling of a
        # path from rest; a lift from motion would be the time-optimal 0.3 s one the tracker loses).
        at_rest = not np.any(self._qd)
        return at_rest and t - self._traj_t0 >= traj.duration + self.cfg.jaw_settle_s, mode
