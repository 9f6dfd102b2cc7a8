"""What a trial keeps besides its score, as observers of the `Episode`: the picture's arrays, the streamed
setpoints (for the servo metrics) and the GIF.

`TrialTrace` reads ground truth (the true tip and needle, for the picture); it is logging, never fed back.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from estimation.camera import CameraIntrinsics
from estimation.needle import NeedleModel
from estimation.state import NeedleEstimate
from experiments.servo_metrics import CommandStream
from experiments.trial.episode import EpisodeObserver
from experiments.video import TrialVideo, VideoInfo, overlay_from_estimate
from planner.frames import inverse
from planner.kinematics import PSM
from servo.grasp_adapter import GraspAdapter
from servo.task import TaskOutput, TaskState
from sim_bridge.ground_truth import GroundTruth
from sim_bridge.interfaces import StereoFrame

Array = NDArray[np.float64]

# Log the true tip and needle every this many control ticks: 50 Hz at 500 Hz, enough for the plots.
LOG_EVERY_TICKS = 10


class TrialTrace(EpisodeObserver):
    """The arrays behind the trial's picture: the true tool tip and needle centre in ws [m] and the
    commanded tip (nominal FK of the setpoint, through the calibrated ``T_rc_ws``) every `LOG_EVERY_TICKS`
    ticks, the left image when the jaws began to close, and (set by the caller) the last image."""

    def __init__(self, gt: GroundTruth, psm: PSM, T_rc_ws: Array) -> None:
        self._gt = gt
        self._psm = psm
        self._T_ws_rc = inverse(T_rc_ws)
        self._T_ws_world = inverse(gt.T_world_ws)
        self._ticks = 0
        self.t: list[float] = []
        self.tip_ws: list[Array] = []
        self.needle_ws: list[Array] = []
        self.tip_cmd_ws: list[Array] = []
        self.grasp_frame: NDArray[np.uint8] | None = None  # left image of the first frame seen in CLOSE
        self.last_frame: NDArray[np.uint8] | None = None

    def on_frame(self, frame: StereoFrame, estimate: NeedleEstimate, state: TaskState) -> None:
        if state is TaskState.CLOSE and self.grasp_frame is None:
            self.grasp_frame = frame.left

    def on_tick(self, t: float, out: TaskOutput) -> None:
        self._ticks += 1
        if self._ticks % LOG_EVERY_TICKS:
            return
        gt, T = self._gt, self._T_ws_world
        self.t.append(t)
        self.tip_ws.append((T @ np.append(gt.T_world_tip()[:3, 3], 1.0))[:3])
        self.needle_ws.append((T @ np.append(gt.T_world_needle()[:3, 3], 1.0))[:3])
        self.tip_cmd_ws.append((self._T_ws_rc @ np.append(self._psm.fk(out.q)[:3, 3], 1.0))[:3])


class CommandLog(EpisodeObserver):
    """Every joint setpoint streamed to the arm, into `stream` (the servo metrics' input)."""

    def __init__(self, period_s: float) -> None:
        self.stream = CommandStream(period_s)

    def on_tick(self, t: float, out: TaskOutput) -> None:
        self.stream.append(out.q)


class EpisodeVideo(EpisodeObserver):
    """Each new frame's left view with the estimate, the current plan and the task state, into a GIF
    (`experiments.video.TrialVideo`); `close` writes it."""

    def __init__(self, path: Path, fps: float, model: NeedleModel, left: CameraIntrinsics, T_rc_ee: Array,
                 plans: GraspAdapter, title: str) -> None:
        self._video = TrialVideo(path, fps=fps)
        self._model, self._left, self._plans, self._title = model, left, plans, title
        self._T_ee_rc = inverse(T_rc_ee)

    def on_frame(self, frame: StereoFrame, estimate: NeedleEstimate, state: TaskState) -> None:
        plan = self._plans.last
        T_ee_grasp = None if plan is None else self._T_ee_rc @ plan.T_rc_grasp
        self._video.add(frame.left, frame.t, state.value,
                        overlay_from_estimate(estimate, self._model, self._left, T_ee_grasp, (self._title,)))

    def close(self) -> VideoInfo:
        return self._video.close()
