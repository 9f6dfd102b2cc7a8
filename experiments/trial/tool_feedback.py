"""Tool feedback in the trial's loop (issue 15; docs/tool-feedback.md): the tool's bands seen in each frame
correct the calibration the needle pipeline maps its estimates through.

Per camera frame (`ToolFeedback.on_frame`):
1. the measured joints at the frame's capture time (`JointHistory`, recorded every control tick: with
   40 ms of camera latency a tool moving at 20 mm/s is 0.8 mm from where the newest joints put it);
2. the bands' nominal centres and axes in the left camera frame ``ee``, from nominal FK through the
   calibration: ``p_nominal_ee = inv(T_rc_ee) @ FK(q) @ p_link`` (`planner.kinematics.PSM.tool_feature_points`);
3. the lumped-error filter (`estimation.lumped_error`): predict where the bands are, detect them
   (`estimation.tool_features`), update ``T_corr``;
4. the needle pipeline's ``T_rc_ee`` becomes the corrected ``T_rc_ee @ inv(T_corr)``, so every needle
   estimate the task sees (FOLLOW, PLAN, the re-plan at the pre-grasp) is in the corrected frame.

A correction the filter refuses as implausible leaves ``T_corr`` unchanged and makes `refused` True: the
episode then withholds the needle estimate, so the task holds (brakes and waits), and the reason is logged.

Only robot-side quantities enter (measured joints, the camera's images, the calibration): ground truth is
read by `ToolCorrectionLog`, an observer that scores the correction.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.config import ToolConfig
from estimation.lumped_error import LumpedErrorFilter
from estimation.pipeline import NeedlePipeline
from estimation.tool_bands import ToolBands
from estimation.tool_correction import ToolCorrection, ToolCorrectionStatus
from estimation.tool_features import ToolFeatureDetector
from planner.errors import ConfigError, InvalidInput
from planner.frames import inverse
from planner.kinematics import PSM
from sim_bridge.interfaces import StereoFrame

Array = NDArray[np.float64]

# The joint history holds 1 s: more than any camera plus perception latency of the bench (0.2 s at most,
# configs/sim_gap_latency200_fast.yaml) [s].
HISTORY_S = 1.0
# At most this many refusals keep their reason in the record (the count is always kept).
MAX_LOGGED_REFUSALS = 20


class JointHistory:
    """The measured joint vectors of the last `HISTORY_S`, linearly interpolated at a past time."""

    def __init__(self, period_s: float) -> None:
        self._t: deque[float] = deque(maxlen=max(2, round(HISTORY_S / period_s) + 1))
        self._q: deque[Array] = deque(maxlen=self._t.maxlen)

    def record(self, t: float, q: Array) -> None:
        if self._t and t <= self._t[-1]:
            return  # the same tick again
        self._t.append(float(t))
        self._q.append(np.asarray(q, dtype=np.float64).copy())

    def at(self, t: float) -> Array:
        """The joints at time `t` [s]: interpolated; the oldest / newest ones outside the kept span."""
        if not self._t:
            raise InvalidInput("the joint history is empty: record a measured_js before asking for a frame's joints")
        ts = np.fromiter(self._t, dtype=np.float64)
        k = int(np.searchsorted(ts, t))
        if k == 0:
            return self._q[0].copy()
        if k >= ts.size:
            return self._q[-1].copy()
        w = (t - ts[k - 1]) / (ts[k] - ts[k - 1])
        return (1.0 - w) * self._q[k - 1] + w * self._q[k]


@dataclass(frozen=True)
class NominalFeatures:
    """The bands' nominal centres `p_ee` (n, 3) [m] and unit axes `axes_ee` (n, 3) in ``ee``, and the nominal
    tool-tip pose `T_ee_tip` (4x4), for the joints `q`."""

    q: Array
    p_ee: Array
    axes_ee: Array
    T_ee_tip: Array


def nominal_features(psm: PSM, T_rc_ee: Array, q: Array) -> NominalFeatures:
    T_ee_rc = inverse(T_rc_ee)
    p_rc, a_rc = psm.tool_feature_points(q), psm.tool_feature_axes(q)
    p_ee = p_rc @ T_ee_rc[:3, :3].T + T_ee_rc[:3, 3]
    return NominalFeatures(q, p_ee, a_rc @ T_ee_rc[:3, :3].T, T_ee_rc @ psm.fk(q))


class ToolFeedback:
    """The loop's tool feedback for one trial (module docstring). `T_rc_ee` is the calibration's."""

    def __init__(self, psm: PSM, rig: StereoRig, config: ToolConfig, T_rc_ee: Array, pipeline: NeedlePipeline,
                 period_s: float) -> None:
        if not psm.params.tool_features:
            raise ConfigError("servo.tool_feedback", True, "a kinematic config with tool_features")
        self.psm, self.T_rc_ee, self.pipeline = psm, np.asarray(T_rc_ee, dtype=np.float64), pipeline
        feats = psm.params.tool_features
        bands = ToolBands(np.array([f.length_m for f in feats]), np.array([f.diameter_m for f in feats]))
        self.filter = LumpedErrorFilter(rig, config, bands)
        self.detector = ToolFeatureDetector(rig, config)
        self.history = JointHistory(period_s)
        self.last: ToolCorrection = self.filter.correction
        self.refusals: list[tuple[float, str]] = []
        self.n_refusals = 0

    @property
    def refused(self) -> bool:
        """The last frame's correction was refused as implausible: the task must hold."""
        return self.last.status is ToolCorrectionStatus.IMPLAUSIBLE

    def on_tick(self, t: float, q_measured: Array) -> None:
        self.history.record(t, q_measured)

    def on_frame(self, frame: StereoFrame) -> ToolCorrection:
        nominal = nominal_features(self.psm, self.T_rc_ee, self.history.at(frame.t))
        prediction = self.filter.predict_features(frame.t, nominal.p_ee, nominal.axes_ee)
        observations = self.detector.detect(frame.left, frame.right, prediction)
        self.last = self.filter.update(frame.t, observations, nominal.p_ee, nominal.axes_ee)
        if self.refused:
            self.n_refusals += 1
            if len(self.refusals) < MAX_LOGGED_REFUSALS:
                self.refusals.append((frame.t, self.last.reason))
        self.pipeline.T_rc_ee = self.filter.T_rc_ee_corrected(self.T_rc_ee)
        return self.last

    def report(self) -> dict[str, object]:
        """The record's counters and refusals (the correction's accuracy is `ToolCorrectionLog`'s)."""
        return {"filter": self.filter.counters.as_dict(), "detector": self.detector.counters.as_dict(),
                "refusals": self.n_refusals, "refusal_reasons": [[t, r] for t, r in self.refusals],
                "final_status": self.last.status.value}
