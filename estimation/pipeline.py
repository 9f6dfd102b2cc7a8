"""Stereo pair + timestamp in, filtered needle estimate out: step 2 of the data flow (docs/estimation.md).

Per frame:

1. Predict the constant-velocity filter (`kalman.NeedleKalmanFilter`) to the frame's time. A filter
   whose last accepted update is older than the lost timeout is LOST: the pipeline forgets it and
   re-initialises by itself; until ``reacquire_timeout`` after the last update, a frame without a marker
   triple is also searched around the filter's prediction, where two markers in stereo re-acquire it.
2. Tracking: project the predicted markers with their covariance, detect green blobs only in windows
   around them and associate (`tracking.MarkerTracker.track`). Initialisation: search the full images for
   a needle-shaped marker triple (`tracking.MarkerTracker.initialise`), measure its pose by reprojection
   refinement from the triangulate-then-fit pose and from its mirror, keep the consistent better one
   (`measurement.PoseMeasurer`) and start the filter there.
3. Check the frame's points for consistency (a reprojection fit of the frame alone, chi-square test,
   leave-one-out; `measurement.PoseMeasurer`), then fuse them into the filter by an iterated EKF update
   behind a Mahalanobis gate (any >= 2 image points: a marker seen in one camera only still counts;
   `track_update.TrackUpdater`).
4. Decide stillness with hysteresis (`stillness.StillnessDetector`). While still, the pose is the batch
   fit of all image points since the needle came to rest (`stillness.StillPoseBatch`); if that fit
   settles on the mirrored tilt, the filter is re-seeded there (``mirror_flips``); if it fails its
   chi-square test, the needle moved meanwhile and the batch restarts (``batch_restarts``;
   `still_batch.StillPose`).
5. Return a `state.NeedleEstimate`: pose in ``ee`` (and in ``rc`` if ``T_rc_ee`` is known), covariance,
   velocities, status, still flag, per-marker observations and running counters.

Faults (docs/estimation.md, "Bad input and faults"): with ``exposure`` set, a blown-out or dark pair is
not searched (``frames_overexposed`` / ``frames_underexposed``); a prediction with fewer than 2 marker
views inside the images counts ``needle_out_of_view``; either way the filter coasts, then goes LOST.

With ``filter.flip_gate``, a candidate pose that reverses the needle against the prediction (a tracking
update, a re-initialisation of a LOST track, a still batch) is not used unless it persists
(`flips.FlipGate`; ``flips_gated`` / ``flips_accepted``).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.camera_io import load_stereo_opencv
from estimation.checks import as_image, as_transform
from estimation.config import DEFAULT_ESTIMATION_CONFIG, EstimationConfig
from estimation.errors import TimestampError
from estimation.exposure import Exposure, stereo_exposure
from estimation.flips import FlipGate, FlipVerdict
from estimation.kalman import NeedleKalmanFilter
from estimation.measurement import MeasureResult, PoseMeasurer, alternative_starts
from estimation.needle import DEFAULT_NEEDLE_CONFIG, NeedleModel
from estimation.prediction import CameraPrediction, FrameObservations, predict_markers
from estimation.state import (
    MarkerDetection,
    MarkerId,
    MarkerObservation,
    NeedleEstimate,
    StereoPoints,
    TrackerCounters,
    TrackStatus,
    UpdateInfo,
    ViewStatus,
)
from estimation.still_batch import StillPose
from estimation.track_update import MIN_UPDATE_POINTS, TrackUpdater
from estimation.tracking import MarkerTracker
from estimation.wire_fit import WireFeature
from estimation.wire_track import MarkerlessStep

# Re-acquiring a LOST track around its last pose needs >= 2 markers seen in both images: each passed the
# epipolar test, and their 4 image points leave a testable chi-square (2 dof: the chord between them must
# be the model's). One marker would only say where the needle is, not that it is this needle.
MIN_REACQUIRE_STEREO_MARKERS = 2

_COUNTER_NAMES = frozenset(f.name for f in dataclasses.fields(TrackerCounters))


class NeedlePipeline:
    """The estimation pipeline for one stereo endoscope and one needle."""

    def __init__(self, rig: StereoRig, model: NeedleModel, config: EstimationConfig,
                 T_rc_ee: NDArray[np.float64] | None = None) -> None:
        """
        Args:
            rig: the calibrated stereo rig (frames ``ee`` = left camera, ``er`` = right camera).
            model: the needle model.
            config: the estimation configuration (`EstimationConfig.from_yaml`).
            T_rc_ee: the left camera's pose in the PSM base frame (``T_rc_ws @ T_ws_ee`` from the
                registration and the extrinsic calibration), or None to report poses in ``ee`` only.
        """
        self.rig = rig
        self.model = model
        self.config = config
        self.T_rc_ee = None if T_rc_ee is None else as_transform(T_rc_ee, "T_rc_ee")
        self.tracker = MarkerTracker(rig, model, config.detector, config.tracker)
        self.measurer = PoseMeasurer(rig, model, config.tracker)
        self.filter = NeedleKalmanFilter(config.filter)
        # Reversals of the needle against the prediction (`estimation.flips`): this gate is the frame
        # measurement's; the still-pose batch has its own (`StillPose.flips`).
        self.flips = FlipGate(config.filter.flip_gate, config.filter.flip_persistence_frames)
        self._counts: Counter[str] = Counter()
        self._t: float | None = None
        self._reacquiring = False  # LOST, but the filter still predicts from its last pose (`_reacquire`)
        # ``features: markers+wire``: the wire's image joins the markers' (`estimation.wire_fit`); None = markers.
        self.wire = WireFeature.for_config(rig, model, config)
        self.markerless = MarkerlessStep.for_config(rig, model, config)  # ``features: wire``, else None
        self._images: tuple[NDArray[np.uint8], NDArray[np.uint8]] | None = None  # this frame's, for the wire
        self.still_pose = StillPose(rig, model, config, self.measurer, self.wire, self._counts)
        self.updater = TrackUpdater(rig, model, config.tracker.pixel_sigma, self.filter, self.measurer, self.wire,
                                    self.flips, self.still_pose, self._counts)

    @classmethod
    def from_files(cls, rig_path: str | Path, needle_path: str | Path = DEFAULT_NEEDLE_CONFIG,
                   config_path: str | Path = DEFAULT_ESTIMATION_CONFIG,
                   T_rc_ee: NDArray[np.float64] | None = None) -> NeedlePipeline:
        """Build from an OpenCV stereo YAML (`camera_io.save_stereo_opencv`), needle.yaml, estimation.yaml."""
        return cls(load_stereo_opencv(rig_path), NeedleModel.from_yaml(needle_path),
                   EstimationConfig.from_yaml(config_path), T_rc_ee)

    @property
    def counters(self) -> TrackerCounters:
        return TrackerCounters(**{k: v for k, v in self._counts.items() if k in _COUNTER_NAMES})

    def reset(self) -> None:
        """Forget the needle (the next frame re-initialises); counters are kept."""
        self._reacquiring = False
        self.filter.reset()
        self.still_pose.reset()
        self.flips.reset()
        if self.wire is not None:
            self.wire.reset()

    def process(self, left: NDArray[np.uint8], right: NDArray[np.uint8], timestamp: float) -> NeedleEstimate:
        """Process one stereo pair captured at `timestamp` [s] (non-decreasing from frame to frame).

        While tracking, only windows around the predicted markers are searched; at start-up and after
        LOST, the full images are.
        """
        exposed = self._exposed(left, right)
        if self.markerless is not None:  # ``features: wire``: the wire alone (`estimation.wire_track`)
            self._t = _check_timestamp(timestamp, self._t)
            return self.markerless.process(self, (left, right) if exposed else None, self._t)
        if not exposed:
            self._images = None
            return self._step(timestamp, _unobserved, lambda: _unobserved(None))
        self._images = (left, right)
        return self._step(timestamp, lambda pred: self.tracker.track(left, right, pred),
                          lambda: self.tracker.initialise(left, right))

    def _exposed(self, left: NDArray[np.uint8], right: NDArray[np.uint8]) -> bool:
        """False (and counted) for a blown-out or dark pair, which is not searched: the filter coasts
        (`estimation.exposure`); True if the pair is usable or no ``exposure`` test is configured."""
        exp = self.config.exposure
        if exp is None:
            return True
        size = self.rig.size
        verdict = stereo_exposure(as_image(left, "left", size), as_image(right, "right", size), exp,
                                  self.config.detector.value_min)
        if verdict is Exposure.OK:
            return True
        self._counts[f"frames_{verdict.value}"] += 1
        return False

    def process_detections(self, left: list[MarkerDetection], right: list[MarkerDetection],
                           timestamp: float) -> NeedleEstimate:
        """Like `process`, from green-blob detections of the whole images (e.g. another detector's)."""
        self._images = None
        return self._step(timestamp, lambda pred: self.tracker.associate(left, right, pred),
                          lambda: self.tracker.initialise_from(left, right))

    # ------------------------------------------------------------------------------------------ steps

    def _step(self, timestamp: float, observe: Callable[[tuple[CameraPrediction, CameraPrediction]], FrameObservations],
              initialise: Callable[[], FrameObservations]) -> NeedleEstimate:
        t = _check_timestamp(timestamp, self._t)
        self._t = t
        c = self._counts
        c["frames"] += 1
        kf = self.filter
        if kf.initialised:
            kf.predict(t)
            if kf.status() is TrackStatus.LOST and not self._reacquiring:
                c["lost_events"] += 1
                # Keep the filter's prediction for re-acquisition (`_reacquire`); the rest starts over.
                self._reacquiring = True
                self.still_pose.restart()
            last = kf.last_update_time
            if self._reacquiring and (last is None or t - last > self.config.filter.reacquire_timeout):
                self.reset()
        if kf.initialised and not self._reacquiring:
            frame = observe(self._predict())
            c.update(frame.events)
            frame, update = self.updater.update(frame, self._images)
        else:
            frame = initialise()
            c.update(frame.events)
            update = self._initialise(t, frame)
            if update is None and self._reacquiring:
                frame, update = self._reacquire(observe, frame)
        status = kf.status()
        if status is TrackStatus.COASTING:
            c["coasting_frames"] += 1
        return self._estimate(t, status, frame, update)

    def _reacquire(self, observe: Callable[[tuple[CameraPrediction, CameraPrediction]], FrameObservations],
                   searched: FrameObservations) -> tuple[FrameObservations, UpdateInfo | None]:
        """A LOST track whose full-image search found no marker triple (one marker under the jaws): search
        around the filter's prediction from its last pose, and fuse the frame if >= 2 markers are seen in
        stereo there (checked like a tracking frame); else keep the full-image search's frame."""
        frame = observe(self._predict())
        if sum(o.in_both for o in frame.observations) < MIN_REACQUIRE_STEREO_MARKERS:
            return searched, None
        self._counts.update(frame.events)
        frame, update = self.updater.update(frame, self._images)
        if update is not None and update.accepted:
            self._reacquiring = False
            self._counts["reacquisitions"] += 1
        return frame, update

    def _predict(self) -> tuple[CameraPrediction, CameraPrediction]:
        """The filter's predicted markers; counts ``needle_out_of_view`` when fewer than `MIN_UPDATE_POINTS`
        marker views fall inside the images (nothing can be measured: the filter coasts, then goes LOST)."""
        kf = self.filter
        pred = predict_markers(self.rig, self.model, kf.pose, kf.pose_covariance, self.config.tracker)
        if int(pred[0].in_view.sum() + pred[1].in_view.sum()) < MIN_UPDATE_POINTS:
            self._counts["needle_out_of_view"] += 1
        return pred

    def _initialise(self, t: float, frame: FrameObservations) -> UpdateInfo | None:
        c = self._counts
        fit = frame.init_fit
        if fit is None:
            return None
        # Compare the fit and its alternatives on the same points (no leave-one-out: dropping the view that
        # contradicts a wrong optimum would make it look consistent), then repair the best if needed.
        best: MeasureResult | None = None
        for T0 in alternative_starts(fit.T_ee_needle, self.config.tracker.alternative_tilt):
            r = self.measurer.measure(frame.points, T0, fit_rms=fit.rms, leave_one_out=False)
            if r.refined is not None and r.refined.well_determined and (
                    best is None or best.refined is None or r.refined.chi2 < best.refined.chi2):
                best = r
        if best is not None and best.measurement is None and best.refined is not None:
            c["inconsistent_fits"] += 1
            best = self.measurer.measure(frame.points, best.refined.T_ee_needle, fit_rms=fit.rms)
        if best is None or best.measurement is None:
            c["init_failures"] += 1
            return None
        m = self.updater.with_wire(best.measurement, frame.points, self._images)  # the tilt and its sign
        if self._reacquiring and self.filter.initialised:  # a LOST track's prediction: no reversal of it
            verdict = self.flips.check(self.filter.pose, self.filter.pose_covariance[3:, 3:], m.T_ee_needle)
            if verdict is FlipVerdict.GATED:
                c["flips_gated"] += 1
                return None
            if verdict is FlipVerdict.ACCEPTED:
                c["flips_accepted"] += 1
        c["views_dropped_by_consistency"] += len(best.dropped)
        self.filter.initialise(t, m.T_ee_needle, m.covariance)
        self._reacquiring = False
        self.still_pose.restart()
        c["initialisations"] += 1
        c["measurements_accepted"] += 1
        return UpdateInfo("init", m.n_points, True, 0.0, 2 * m.n_points, m.chi2)

    def _estimate(self, t: float, status: TrackStatus, frame: FrameObservations,
                  update: UpdateInfo | None) -> NeedleEstimate:
        kf = self.filter
        obs = frame.observations
        if status is TrackStatus.LOST:
            self.still_pose.restart()
            return NeedleEstimate(t, TrackStatus.LOST, False, None, None, None, None, None, obs, update, 0,
                                  self.counters)
        if status is TrackStatus.TRACKING:  # may re-seed the filter on a mirrored batch fit
            sf = self.still_pose.update(t, frame.points, kf)
            still, T, P, still_frames = sf.still, sf.T_ee_needle, sf.covariance, sf.batch_frames
        else:
            still, T, P, still_frames = False, kf.pose, kf.pose_covariance, 0
        T_rc = None if self.T_rc_ee is None else self.T_rc_ee @ T
        P12 = kf.covariance
        if still_frames:  # the batch's pose: its correlation with the filter's velocities is not known
            P12[:6, :6], P12[:6, 6:], P12[6:, :6] = P, 0.0, 0.0
        return NeedleEstimate(t, status, still, T, T_rc, P, kf.velocity, kf.angular_velocity, obs, update,
                              still_frames, self.counters, P12, kf.process_noise)


def _unobserved(prediction: tuple[CameraPrediction, CameraPrediction] | None) -> FrameObservations:
    """A frame that was not searched (a blown-out or dark pair): nothing seen, identities as predicted."""
    obs = []
    for i in range(3):
        st = [ViewStatus.UNKNOWN if prediction is None else
              ViewStatus.HIDDEN if prediction[ci].in_view[i] else ViewStatus.OUTSIDE for ci in range(2)]
        obs.append(MarkerObservation(MarkerId(i), None, None, st[0], st[1]))
    none = np.zeros(3, dtype=bool)
    return FrameObservations((obs[0], obs[1], obs[2]), StereoPoints(np.zeros((3, 2)), np.zeros((3, 2)), none, none),
                             None, Counter())


def _check_timestamp(t: float, last: float | None) -> float:
    if isinstance(t, bool) or not isinstance(t, int | float | np.floating | np.integer) or not math.isfinite(t):
        raise TimestampError(f"timestamp must be a finite number of seconds, got {t!r}")
    t = float(t)
    if last is not None and t < last:
        raise TimestampError(f"timestamp {t!r} s is before the previous frame's {last!r} s")
    return t
