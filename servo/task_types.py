"""The pick-up task's value types: its states, its config, what it streams, its transitions, and the
shape of the grasp planner it calls (split from `servo.task`, the state machine itself).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from planner.schema import Bool, Float, Int, config_dataclass
from servo.pbvs import FOLLOW_OFFSET_WS


class TaskState(StrEnum):
    HOME = "home"
    FOLLOW = "follow"
    PLAN = "plan"
    PREGRASP = "pregrasp"
    GRASP = "grasp"
    CLOSE = "close"
    VERIFY = "verify"
    RETURN = "return"
    DONE = "done"
    FAILED = "failed"


TERMINAL = (TaskState.DONE, TaskState.FAILED)


@config_dataclass
class TaskConfig:
    follow_offset_ws: tuple[Float, Float, Float] = FOLLOW_OFFSET_WS  # [m] the paper's 2.5 cm along ws z
    follow_point_needle: tuple[Float, Float, Float] = (0.0, 0.0, 0.0)  # [m] point followed, in the needle frame
    still_hold_s: Float = Field(0.5, ge=0.0, le=60.0)  # still flag must hold
    # An estimate older than this is stale: 3 frames at the paper's 25 Hz stream.
    max_estimate_age_s: Float = Field(0.12, ge=0.0, le=10.0)
    # Latency-aware estimates (servo.freshness, docs/estimation.md#latency-aware-estimates). On (the default
    # since issue 14): every use of the pose is the estimate predicted to the control tick, and an
    # estimate is fresh while its age beyond the stream's measured latency (median of the last
    # latency_window_frames deliveries) is at most freshness_margin_frames measured frame periods. Off:
    # the fixed max_estimate_age_s above on the capture time, and the estimate used as captured.
    latency_aware: Bool = True
    # 2 frames: at today's 0.04 s latency and 25 Hz that is today's 0.12 s (0.04 + 2 x 0.04); one dropped
    # frame (5 % in sim_gap.yaml) still leaves the next on time, as today.
    freshness_margin_frames: Float = Field(2.0, ge=0.0, le=100.0)
    latency_window_frames: Int = Field(25, ge=1, le=10_000)  # 1 s at 25 Hz: see servo.freshness
    # Never predict further than this [s]: the estimator's own lost_timeout (configs/estimation.yaml), beyond
    # which a hand-held needle's constant-velocity prediction is ~6.5 mm (1 sigma) off.
    max_prediction_s: Float = Field(0.5, ge=0.0, le=10.0)
    # The servo's goal moves with the needle filter's velocities (issue 16): FOLLOW's and, with grasp_moving,
    # the pre-grasp's and the grasp's; the MPC tracks their constant-velocity prediction over the horizon
    # (servo.mpc); the DLS law ignores them. Off: every goal is the needle as it is now (reactive).
    predict_target: Bool = False
    jaw_open_rad: Float = Field(1.047, ge=-0.698, le=1.396)  # 60 deg
    jaw_closed_rad: Float = Field(-0.349, ge=-0.698, le=1.396)  # dVRK grips at -20 deg
    jaw_settle_s: Float = Field(0.3, ge=0.0, le=10.0)
    lift_m: Float = Field(0.010, ge=0.0, le=0.05)  # the paper's 10 mm check lift
    lift_hold_s: Float = Field(1.0, ge=0.0, le=60.0)
    # The lift takes at least this long [s] (10 mm at <= ~7 mm/s mean): with a marker under the jaws the
    # tracker follows two markers, and the dVRK-limited lift (~0.3 s, ~40 mm/s peak, ~1.6 mm per 25 Hz
    # frame) outran its association in the reality-gap runs (the estimate coasted, then was lost).
    lift_min_duration_s: Float = Field(1.5, ge=0.0, le=60.0)
    # The needle must rise with the tool within this [m]: half the 10 mm lift, the midpoint between a held
    # needle (rises 10 mm: off by 0) and a dropped or left one (rises <= 0: off by >= 10 mm). 3 mm (3x the
    # still estimate's depth noise) failed held grasps in the reality-gap runs: the pose fit changes when the
    # jaws and the lift change which parts of the markers are seen (estimates off by 3-8 mm before vs after).
    verify_tolerance_m: Float = Field(0.005, ge=1e-4, le=0.05)
    replan_wait_s: Float = Field(0.5, ge=0.0, le=60.0)  # after an unreachable plan
    # Correct at the end of the move (Paradis et al. 2021's intermittent visual servoing; docs/tool-feedback.md):
    # at the pre-grasp, `pregrasp_settle_s` after arriving, the grasp is planned again on the newest estimate
    # (with tool feedback: in the frame corrected at this very configuration, 15 mm from the grasp). 0.3 s
    # is ~7 frames at 25 Hz: the correction's bounded steps (0.5 mm a frame, configs/estimation.yaml) absorb
    # the follow-to-pre-grasp change of the lumped error. A new grasp more than `replan_max_shift_m` from the
    # first (5 mm: beyond the lumped error's plausible change over 15 mm of travel) is not trusted and the
    # first plan stands (logged); so does the first plan if no valid estimate comes within 1 s.
    replan_at_pregrasp: Bool = False
    pregrasp_settle_s: Float = Field(0.3, ge=0.0, le=10.0)
    replan_max_shift_m: Float = Field(0.005, ge=0.0, le=0.05)
    # The last centimetre (servo.grasp_correction, docs/tool-feedback.md): at the grasp pose, jaws open,
    # `grasp_settle_s` after arriving, the grasp is moved by the change of the needle-to-tool relative pose on
    # the newest estimate captured there, up to `grasp_corrections_max` times, until a step is under
    # `grasp_correction_min_m`. 0.3 s is ~7 frames at 25 Hz: with tool feedback, the frames the correction
    # averages at this configuration (its random walk grows with the travel, configs/estimation.yaml).
    # 0.2 mm: the correction's own frame-to-frame jitter at rest. A step beyond `grasp_correction_max_m`
    # (3 mm: ~4x the dVRK bench's change of the lumped error over the last 15 mm, 0.8 mm, docs/tool-feedback.md,
    # and a third of the open jaws' span at their tips, 60 deg and 10 mm jaws: ~10 mm) is not made sideways
    # between the open jaws round the wire: the arm backs out to the pre-grasp, moves to the pre-grasp
    # corrected alike, and approaches again (the SRC preset's hidden joint errors change the lumped error by
    # up to ~5 mm between the follow and the grasp configurations). A step beyond `grasp_correction_limit_m`
    # (10 mm, ~2x that) is not trusted: the jaws close where they are (logged).
    correct_at_grasp: Bool = False
    grasp_settle_s: Float = Field(0.3, ge=0.0, le=10.0)
    grasp_corrections_max: Int = Field(2, ge=1, le=10)
    grasp_correction_min_m: Float = Field(0.0002, ge=0.0, le=0.01)
    grasp_correction_max_m: Float = Field(0.003, ge=0.0, le=0.02)
    grasp_correction_limit_m: Float = Field(0.010, ge=0.0, le=0.05)
    # A grasp on a needle that never holds still (issue 16, servo.task_moving, docs/moving-grasp.md). Off: the
    # paper's protocol (wait for stillness, Ruckig paths), unchanged. On: PLAN once the estimate has been
    # TRACKING for `moving_track_s` (0.5 s, the paper's still hold: ~12 frames at 25 Hz, over which the
    # filter's velocities settle); the pre-grasp and grasp are servoed in closed loop on the moving needle;
    # the pre-grasp is reached within `moving_arrive_m` / `_rad` (2 mm, 5 deg: a waypoint 15 mm behind the
    # grasp, where only the approach direction matters); the jaws close when the tool-to-grasp error is
    # within `moving_close_tolerance_m` (1 mm: the calibrated dVRK's
    # accuracy, docs/reality-gap.md, so closing adds no more than the still protocol's error) and
    # `moving_close_tolerance_rad` (5 deg: half the suture-ready 10 deg perpendicularity check, the other
    # half left to the estimator's orientation error), both on a line fitted to the error over
    # `moving_fit_window_s` (0.4 s: 10 frames at 25 Hz, twice the time constant of both laws; it averages
    # the estimate's frame-to-frame jumps, ~0.5 mm and ~1-2 deg, and is short against the hand's 0.2-1 Hz).
    # The same line at the end of the closing time (~0.8 s ahead) must be within the jaws' capture,
    # `moving_capture_tolerance_m` (3 mm: the half-opening of the 60 deg jaws at the grasp's 5 mm depth in
    # them, 5 tan 30 deg = 2.9 mm) and `_rad` (10 deg: the suture-ready perpendicularity check): over 0.8 s
    # the line's slope carries the estimate's velocity noise (~3-5 mm/s in the first sim trials), which no
    # 1 mm tolerance survives. replan_at_pregrasp and correct_at_grasp do not apply: the loop is closed.
    # In the first 40-trial sim run the estimate flipped or jumped 20-50 mm while the open jaws hovered round
    # the needle, and the servo chased it (3 of 12 MPC trials ended > 20 mm off). A goal that jumps more than
    # `moving_jump_m` (3 mm: 2.5x the hand's ~30 mm/s peak over a 40 ms frame plus the estimate's ~0.5 mm
    # frame-to-frame noise) or `moving_jump_rad` (10 deg: ~5x the estimate's frame-to-frame rotation noise)
    # from the last goal servoed on is not followed; after `moving_implausible_s` (0.5 s: ~12 frames) of them,
    # or `moving_grasp_timeout_s` (3 s: the time-to-grasp budget) in GRASP without closing, the
    # approach is abandoned and planned again from FOLLOW.
    # In CLOSE the arm tracks the grasp only while the commanded jaw is wider than `moving_grip_jaw_rad`
    # (0.16 rad: where the jaws' gap at the grasp's 5 mm depth is the 0.8 mm wire, 2 atan(0.4 / 5);
    # configs/needle.yaml), then brakes to rest and holds. In the 40-trial sim run the arm kept tracking the
    # estimate seen round the closing jaws after they had touched the needle: the arm and the hand then pulled
    # the gripped needle 5 mm along the jaws, or out of them (12 of 40 MPC grasps dropped at the lift).
    moving_grip_jaw_rad: Float = Field(0.16, ge=-0.698, le=1.396)
    # Recovering a lost or confused estimate (docs/moving-grasp.md#recovering-the-estimate). In the 40-trial
    # sim run at commit 1687075 an approach abandoned on a jump was planned again on the very tick, on the
    # jumped estimate (its tracking time ran on), and abandoned again, up to 11 times; and a FOLLOW without a
    # valid estimate held where the estimate had vanished, often with the shaft between the needle and the
    # endoscope, for the rest of the trial (~350 failed initialisations). Now an approach abandoned because
    # the estimate jumped plans again only after `moving_track_s` of fresh tracking, and with
    # `moving_reacquire_on_jump` it asks the estimator to start over (a full-image search, no
    # prior: neither the track before the jump nor after it is trusted); and FOLLOW without a valid estimate
    # for `moving_lost_home_s` (1 s: 25 frames at 25 Hz) servoes the tip back to where the trial started, the
    # view from which the needle was first found (None: hold, as before).
    moving_reacquire_on_jump: Bool = True
    moving_lost_home_s: Float | None = Field(1.0, ge=0.0, le=60.0)
    grasp_moving: Bool = False
    moving_jump_m: Float = Field(0.003, ge=1e-4, le=0.05)
    moving_jump_rad: Float = Field(0.1745, ge=1e-3, le=3.2)
    moving_implausible_s: Float = Field(0.5, ge=0.0, le=10.0)
    moving_grasp_timeout_s: Float = Field(3.0, ge=0.1, le=60.0)
    moving_track_s: Float = Field(0.5, ge=0.0, le=60.0)
    moving_arrive_m: Float = Field(0.002, ge=1e-5, le=0.05)
    moving_arrive_rad: Float = Field(0.0873, ge=1e-4, le=1.0)
    moving_close_tolerance_m: Float = Field(0.001, ge=1e-5, le=0.02)
    moving_close_tolerance_rad: Float = Field(0.0873, ge=1e-4, le=0.5)
    moving_fit_window_s: Float = Field(0.4, ge=0.01, le=5.0)
    moving_capture_tolerance_m: Float = Field(0.003, ge=1e-5, le=0.02)
    moving_capture_tolerance_rad: Float = Field(0.1745, ge=1e-4, le=0.5)
    follow_timeout_s: Float = Field(120.0, ge=0.1, le=3600.0)
    motion_timeout_s: Float = Field(20.0, ge=0.1, le=3600.0)  # each trajectory state


class GraspPlanLike(Protocol):
    q: NDArray[np.float64]  # joint vector at the grasp [rad, m]
    q_pregrasp: NDArray[np.float64]  # joint vector at the pre-grasp


class GraspPlannerLike(Protocol):
    def plan(self, T_rc_needle: NDArray[np.float64], q_current: NDArray[np.float64]) -> GraspPlanLike:
        """A grasp for the needle at ``T_rc_needle``; raises `planner.errors.Unreachable` if none."""
        ...


@dataclass(frozen=True)
class Transition:
    t: float
    source: TaskState
    target: TaskState
    reason: str


@dataclass(frozen=True)
class TaskOutput:
    """What to stream this tick: joint setpoint `q` (6,) [rad, m] and jaw angle [rad]."""

    t: float
    state: TaskState
    q: NDArray[np.float64]
    jaw: float
    mode: str  # 'servo' (controller), 'trajectory' (Ruckig), 'hold' (braking/holding), 'idle'
    # The task asks the estimator to forget the needle and start over from a full-image search (a moving
    # grasp abandoned because the estimate jumped: `TaskConfig.moving_reacquire_on_jump`).
    reacquire: bool = False
