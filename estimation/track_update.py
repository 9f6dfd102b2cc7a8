"""A tracked frame's marker points into the filter: step 3 of `pipeline.NeedlePipeline` (docs/estimation.md).

`TrackUpdater.update`:

1. A frame of fewer than `MIN_UPDATE_POINTS` image points is not fused (``no_measurement``).
2. The points are fused by the filter's iterated EKF update behind its Mahalanobis gate, with the wire's
   image when ``features: markers+wire`` and the needle shows an arc (`wire_fit.WireFeature`; near
   edge-on the markers alone, counted ``wire_edge_on``).
3. Consistency: a gated frame, or one whose points do not fit the updated pose, is undone, fitted alone
   (chi-square test, leave-one-out; `measurement.PoseMeasurer`), its failing view marked REJECTED, and the
   rest fused; a frame that cannot be made consistent is not fused.
4. With ``filter.flip_gate``, an accepted update that reverses the needle against the prior is undone
   (``flips_gated``); a persistent reversal re-seeds the filter on the frame's own measurement
   (``flips_accepted``, `flips.FlipGate`).
5. With the wire, near face-on, the track is tested against its mirror every few frames; a mirror that
   explains the frames persistently better re-seeds the filter (``wire_mirror_switches``,
   `wire_fit.WireFeature.mirror_check`).
"""

from __future__ import annotations

import dataclasses
from collections import Counter

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.errors import TimestampError
from estimation.flips import FlipGate, FlipVerdict
from estimation.kalman import NeedleKalmanFilter
from estimation.measurement import PoseMeasurer
from estimation.needle import NeedleModel
from estimation.prediction import FrameObservations
from estimation.reprojection import PoseObservations
from estimation.state import PoseMeasurement, StereoPoints, UpdateInfo, ViewStatus
from estimation.still_batch import StillPose
from estimation.wire_fit import WireFeature

# A tracking update needs >= 2 image points (4 constraints): one marker in stereo, or markers in two views.
# A single point would still be a valid EKF update, but would let the unobserved directions drift while
# the status claims TRACKING.
MIN_UPDATE_POINTS = 2

Images = tuple[NDArray[np.uint8], NDArray[np.uint8]]


class TrackUpdater:
    """Fuses tracked frames into `kf`, checked and flip-gated; counts into the pipeline's `counts`."""

    def __init__(self, rig: StereoRig, model: NeedleModel, pixel_sigma: float, kf: NeedleKalmanFilter,
                 measurer: PoseMeasurer, wire: WireFeature | None, flips: FlipGate, still: StillPose,
                 counts: Counter[str]) -> None:
        """
        Args:
            pixel_sigma: marker centroid noise per coordinate [px] (``tracker.pixel_sigma``).
            flips: the gate on the frame's measurement; `still` is restarted when a reversal re-seeds `kf`.
        """
        self.rig = rig
        self.model = model
        self.pixel_sigma = pixel_sigma
        self.filter = kf
        self.measurer = measurer
        self.wire = wire
        self.flips = flips
        self.still = still
        self._counts = counts

    def update(self, frame: FrameObservations, images: Images | None) -> tuple[FrameObservations, UpdateInfo | None]:
        """Fuse `frame` (its `images`, for the wire; None without) into the filter; the frame as used
        (views dropped by the consistency test marked REJECTED) and how it entered (None: not fused)."""
        c = self._counts
        kf = self.filter
        if frame.points.n_points < MIN_UPDATE_POINTS:
            c["no_measurement"] += 1
            return frame, None
        snap = kf.snapshot()
        T_prior, rot_cov_prior = kf.pose, kf.pose_covariance[3:, 3:]
        accepted, d2, chi2_post = self._fuse(frame.points, images)
        n = frame.points.n_points
        # Consistency check: a gated frame, or one whose points do not fit the updated pose (reprojection
        # chi-square above its limit), may hold one wrong blob that passed the gate. Undo, fit the frame's
        # points alone (chi-square test, leave-one-out; `measurement.PoseMeasurer`), drop the failing view
        # (marked REJECTED) and fuse the rest; a frame that cannot be made consistent is not fused.
        # Frames of <= 3 points have no testable fit: the filter's prior completes them unchecked.
        suspect = not accepted or chi2_post > self.measurer.chi2_limit(2 * n - 6)
        if suspect and n >= 4:
            kf.restore(snap)
            res = self.measurer.measure(frame.points, kf.pose)
            if res.failed_consistency:
                c["inconsistent_fits"] += 1
            if res.reason == "inconsistent":
                c["no_measurement"] += 1
                return frame, None
            if res.dropped:
                frame = self._reject(frame, res.points, res.dropped)
            accepted, d2, chi2_post = self._fuse(frame.points, images)
            n = frame.points.n_points
        if accepted and self._flip_gated(snap, T_prior, rot_cov_prior, frame.points, images):
            return frame, UpdateInfo("tracking", n, False, d2, 2 * n, chi2_post)
        c["measurements_accepted" if accepted else "measurements_gated"] += 1
        if accepted and self.wire is not None and images is not None and self.wire.mirror_check(kf, frame.points,
                                                                                                  images):
            self.still.restart()  # the track left the mirror optimum: re-seeded (`WireFeature.mirror_check`)
            c["wire_mirror_switches"] += 1
        return frame, UpdateInfo("tracking", n, accepted, d2, 2 * n, chi2_post)

    def with_wire(self, m: PoseMeasurement, points: StereoPoints, images: Images | None) -> PoseMeasurement:
        """`m` refined jointly with the wire's image if the wire is fused and shows an arc at `m`'s pose
        (which also fixes the sign of the tilt); else `m`."""
        if (wire := self.wire_at(m.T_ee_needle)) is not None and images is not None:
            return wire.refine_measurement(m, points, images)
        return m

    def wire_at(self, T_ee_needle: NDArray[np.float64]) -> WireFeature | None:
        """The wire feature if configured and the needle at `T_ee_needle` shows an arc; near edge-on the
        markers are fitted alone (`WireFeature.sees_arc`), and the frame is counted (``wire_edge_on``)."""
        if self.wire is None or self.wire.sees_arc(T_ee_needle):
            return self.wire
        self._counts["wire_edge_on"] += 1
        return None

    def _flip_gated(self, snap: tuple[object, ...], T_prior: NDArray[np.float64], rot_cov_prior: NDArray[np.float64],
                    points: StereoPoints, images: Images | None) -> bool:
        """After an accepted update: True if it reversed the needle against the prior (`estimation.flips`)
        and was undone; a persistent reversal re-initialises the filter on the frame's own measurement."""
        kf = self.filter
        verdict = self.flips.check(T_prior, rot_cov_prior, kf.pose)
        if verdict is FlipVerdict.SAME:
            return False
        T_post = kf.pose
        kf.restore(snap)
        m = self.measurer.measure(points, T_post).measurement if verdict is FlipVerdict.ACCEPTED else None
        if m is None:
            self._counts["flips_gated"] += 1
            return True
        m = self.with_wire(m, points, images)  # re-seed with the wire too
        kf.initialise(_require_time(kf.time), m.T_ee_needle, m.covariance)
        self.still.restart()
        self._counts["flips_accepted"] += 1
        self._counts["measurements_accepted"] += 1
        return False

    def _fuse(self, points: StereoPoints, images: Images | None) -> tuple[bool, float, float]:
        obs = PoseObservations.from_points(self.rig, self.model, points)
        if (wire := self.wire_at(self.filter.pose)) is not None and images is not None:
            return wire.fuse(self.filter, obs, images)
        return self.filter.update_pixels(obs, self.pixel_sigma)

    def _reject(self, frame: FrameObservations, points: StereoPoints,
                dropped: tuple[tuple[int, int], ...]) -> FrameObservations:
        """The frame with the views that the consistency test dropped marked REJECTED and not used."""
        obs = list(frame.observations)
        for cam, m in dropped:
            field = "left_status" if cam == 0 else "right_status"
            obs[m] = dataclasses.replace(obs[m], **{field: ViewStatus.REJECTED})
            self._counts["views_dropped_by_consistency"] += 1
            self._counts["views_seen"] -= 1
        return dataclasses.replace(frame, observations=(obs[0], obs[1], obs[2]), points=points)


def _require_time(t: float | None) -> float:
    if t is None:
        raise TimestampError("internal: the needle filter has no time after an update")
    return t
