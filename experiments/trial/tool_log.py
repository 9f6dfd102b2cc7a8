"""Scores tool feedback on ground truth (issue 15, "Report"; docs/tool-feedback.md): an `EpisodeObserver`.

At every frame the loop processes, the tool tip as the corrected chain puts it, ``T_corr @ T_ee_tip_nominal``,
and as nominal FK puts it, are compared with the TRUE tip in the left camera frame ``ee``, at the same
instant (the newest measured joints and the world now, so camera latency does not enter the score).
``ee`` is taken two ways: the true camera's optical frame, and the calibration's own camera frame
(``T_world_ws @ T_ws_ee`` of the calibration, the TRUE ws): the calibrated rig's frame is ~0.75 mm / 0.4 deg
from the true one, an error the needle's estimate shares, so only the second says what the grasp feels.
The rotation error is the angle between the corrected (or nominal) and the true tip orientation. The
sample taken as the task enters CLOSE is the correction's accuracy "at the grasp".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimation.state import NeedleEstimate
from experiments.calibration import rotation_angle_deg
from experiments.stats import stats
from experiments.trial.episode import EpisodeObserver
from experiments.trial.tool_feedback import ToolFeedback, nominal_features
from planner.frames import inverse
from servo.task import TaskState
from sim_bridge.ground_truth import GroundTruth
from sim_bridge.interfaces import StereoFrame


@dataclass(frozen=True)
class CorrectionSample:
    """One frame's score of the correction: tip position [mm] and orientation [deg] errors, corrected and
    nominal (uncorrected), and the filter's status."""

    t: float
    corrected_mm: float
    nominal_mm: float
    corrected_deg: float
    nominal_deg: float
    status: str
    bands_corrected_mm: float  # the same position errors at the bands' centres, mean over the bands
    bands_nominal_mm: float
    cal_corrected_mm: float  # the tip position errors in the calibration's camera frame
    cal_nominal_mm: float


class ToolCorrectionLog(EpisodeObserver):
    """The correction's error over the trial and at the grasp (module docstring)."""

    def __init__(self, gt: GroundTruth, feedback: ToolFeedback, T_ws_ee_cal: np.ndarray) -> None:
        self._gt, self._fb = gt, feedback
        self._T_ws_ee_cal = np.asarray(T_ws_ee_cal, dtype=np.float64)
        self.samples: list[CorrectionSample] = []
        self.at_grasp: CorrectionSample | None = None

    def on_frame(self, frame: StereoFrame, estimate: NeedleEstimate, state: TaskState) -> None:
        gt, fb = self._gt, self._fb
        nominal = nominal_features(fb.psm, fb.T_rc_ee, fb.history.at(gt.time()))
        T_ee_world = inverse(gt.T_world_camera("left"))
        T_true = T_ee_world @ gt.T_world_tip()
        T_corr = fb.filter.T_corr @ nominal.T_ee_tip
        bands_true = gt.tool_feature_points_world() @ T_ee_world[:3, :3].T + T_ee_world[:3, 3]
        C = fb.filter.T_corr
        bands_corr = nominal.p_ee @ C[:3, :3].T + C[:3, 3]
        tip_cal = (inverse(gt.T_world_ws @ self._T_ws_ee_cal) @ gt.T_world_tip())[:3, 3]
        self.samples.append(CorrectionSample(
            frame.t,
            float(np.linalg.norm(T_corr[:3, 3] - T_true[:3, 3]) * 1e3),
            float(np.linalg.norm(nominal.T_ee_tip[:3, 3] - T_true[:3, 3]) * 1e3),
            rotation_angle_deg(T_corr[:3, :3].T @ T_true[:3, :3]),
            rotation_angle_deg(nominal.T_ee_tip[:3, :3].T @ T_true[:3, :3]),
            fb.last.status.value,
            float(np.linalg.norm(bands_corr - bands_true, axis=1).mean() * 1e3),
            float(np.linalg.norm(nominal.p_ee - bands_true, axis=1).mean() * 1e3),
            float(np.linalg.norm(T_corr[:3, 3] - tip_cal) * 1e3),
            float(np.linalg.norm(nominal.T_ee_tip[:3, 3] - tip_cal) * 1e3)))

    def on_transition(self, t: float, source: TaskState, target: TaskState) -> None:
        if target is TaskState.CLOSE and self.samples:
            self.at_grasp = self.samples[-1]

    def report(self) -> dict[str, Any]:
        """The record's ``tool_feedback.correction`` block."""
        s = self.samples

        def block(x: CorrectionSample | None) -> dict[str, float] | None:
            if x is None:
                return None
            return {"t": x.t, "position_error_mm": x.corrected_mm, "rotation_error_deg": x.corrected_deg,
                    "uncorrected_position_error_mm": x.nominal_mm, "uncorrected_rotation_error_deg": x.nominal_deg,
                    "position_error_cal_frame_mm": x.cal_corrected_mm,
                    "uncorrected_position_error_cal_frame_mm": x.cal_nominal_mm}

        return {"at_grasp": block(self.at_grasp),
                "position_error_mm": stats([x.corrected_mm for x in s]),
                "uncorrected_position_error_mm": stats([x.nominal_mm for x in s]),
                "rotation_error_deg": stats([x.corrected_deg for x in s if not math.isnan(x.corrected_deg)]),
                "uncorrected_rotation_error_deg": stats([x.nominal_deg for x in s]),
                "bands_position_error_mm": stats([x.bands_corrected_mm for x in s]),
                "bands_uncorrected_position_error_mm": stats([x.bands_nominal_mm for x in s]),
                "position_error_cal_frame_mm": stats([x.cal_corrected_mm for x in s]),
                "uncorrected_position_error_cal_frame_mm": stats([x.cal_nominal_mm for x in s])}
