"""The still pose of a tracked needle: step 4 of `pipeline.NeedlePipeline` (docs/estimation.md).

On every TRACKING frame, after the filter's update, `StillPose.update`:

- adds the frame's image points to the batch (`stillness.StillPoseBatch`) and decides stillness with
  hysteresis (`stillness.StillnessDetector`); on becoming still, the batch keeps the frames since the
  needle came to rest;
- while still, fits the batch from the filter's pose and reports that fit instead of the filter's pose,
  unless the wire's image is fused and shows an arc (the markers-only batch would discard its evidence).
  A fit that fails its chi-square test means the needle moved meanwhile (a nudge below the stillness
  speed): the batch restarts from this frame (``batch_restarts``). A fit that reverses the needle against
  the filter is not used until the reversal persists (the batch's own `flips.FlipGate`; ``flips_gated`` /
  ``flips_accepted``). A fit outside the filter's gate settled on another optimum (the mirrored tilt): the
  filter is re-seeded there (``mirror_flips``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.flips import FlipGate, FlipVerdict
from estimation.kalman import NeedleKalmanFilter
from estimation.measurement import PoseMeasurer
from estimation.needle import NeedleModel
from estimation.state import StereoPoints
from estimation.stillness import StillnessDetector, StillPoseBatch
from estimation.wire_fit import WireFeature


@dataclass(frozen=True, eq=False)
class StillFrame:
    """One TRACKING frame's stillness decision and the pose to report for it.

    Attributes:
        still: the stillness decision.
        T_ee_needle: the batch fit's pose while it is used, else the filter's.
        covariance: its 6x6 covariance of ``[dc, dtheta]`` in ``ee`` [m^2, rad^2].
        batch_frames: frames in the batch fit reported; 0 = the filter's pose is reported.
    """

    still: bool
    T_ee_needle: NDArray[np.float64]
    covariance: NDArray[np.float64]
    batch_frames: int


class StillPose:
    """Stillness and the still-pose batch of one track; counts into the pipeline's `counts`."""

    def __init__(self, rig: StereoRig, model: NeedleModel, config: EstimationConfig, measurer: PoseMeasurer,
                 wire: WireFeature | None, counts: Counter[str]) -> None:
        self.rig = rig
        self.measurer = measurer
        self.wire = wire
        self._counts = counts
        self.detector = StillnessDetector(config.stillness)
        self.batch = StillPoseBatch(rig, model, config.tracker.pixel_sigma, config.stillness.batch_frames,
                                    config.tracker.max_iterations, config.tracker.alternative_tilt)
        # The batch's reversals (`estimation.flips`) run their own count of consecutive frames, apart from
        # the gate on the frame's measurement.
        self.flips = FlipGate(config.filter.flip_gate, config.filter.flip_persistence_frames)

    def restart(self) -> None:
        """Forget the resting frames (the track was lost, started or re-seeded); the flip count stays."""
        self.detector.reset()
        self.batch.reset()

    def reset(self) -> None:
        """Forget the needle, the flip count too."""
        self.restart()
        self.flips.reset()

    def update(self, t: float, points: StereoPoints, kf: NeedleKalmanFilter) -> StillFrame:
        """One TRACKING frame at `t` [s] with its image `points`, after `kf`'s update (which a mirrored
        batch fit re-seeds)."""
        T, P = kf.pose, kf.pose_covariance
        was_still = self.detector.still
        self.batch.add(t, points)
        still = self.detector.update(t, points, float(T[2, 3]) / self.rig.left.fx, float(np.linalg.norm(kf.velocity)))
        if still and not was_still:
            start = self.detector.window_start
            self.batch.keep_since(t if start is None else start)
        # The markers-only batch would discard the wire's evidence, unless the wire shows no arc (edge-on).
        if not still or (self.wire is not None and self.wire.sees_arc(T)):
            return StillFrame(still, T, P, 0)
        fit = self.batch.estimate(T)
        if fit is not None and fit.chi2 > self.measurer.chi2_limit(fit.dof):
            # One still pose does not explain the resting frames: the needle moved below the stillness
            # speed (a nudge, e.g. by the closing jaws). Neither use nor re-seed from it; restart the batch
            # from this frame (the filter's pose stands meanwhile).
            self._counts["batch_restarts"] += 1
            self.batch.keep_since(t)
            fit = None
        if fit is not None and self._flip_gated(T, P, fit.T_ee_needle):
            fit = None
        if fit is None or fit.covariance is None:
            return StillFrame(still, T, P, 0)
        _, _, d2 = kf.innovation(fit.T_ee_needle, fit.covariance)
        if d2 > kf.gate_threshold:
            # The batch settled on another optimum (the tilt) than the filter, which its covariance does
            # not cover: continue tracking from the batch's.
            self._counts["mirror_flips"] += 1
            kf.initialise(t, fit.T_ee_needle, fit.covariance)
        return StillFrame(still, fit.T_ee_needle, fit.covariance, self.batch.count)

    def _flip_gated(self, T_pred: NDArray[np.float64], P_pred: NDArray[np.float64],
                    T_fit: NDArray[np.float64]) -> bool:
        """True if the batch fit reversed the needle against the filter (`estimation.flips`), not yet
        persistently: the filter's pose stands. A persistent one re-seeds the filter (also ``mirror_flips``)."""
        verdict = self.flips.check(T_pred, P_pred[3:, 3:], T_fit)
        if verdict is FlipVerdict.ACCEPTED:
            self._counts["flips_accepted"] += 1
        elif verdict is FlipVerdict.GATED:
            self._counts["flips_gated"] += 1
            return True
        return False
