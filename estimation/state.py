"""Small frozen value objects that `estimation` hands out: detections, observations, estimates, counters.

Frames and units are in the names and docstrings: ``T_ee_needle`` maps needle-frame points into the left
camera frame ``ee`` [m]; pixel values are [px] in the distorted (as captured) image unless called ideal.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from enum import IntEnum, IntFlag, StrEnum

import numpy as np
from numpy.typing import NDArray

from estimation.errors import TimestampError
from estimation.plane import Plane
from planner import frames


class MarkerId(IntEnum):
    """The three green bands, in order along the needle's arc from the tail (swage) end to the tip."""

    TAIL = 0
    MIDDLE = 1
    TIP = 2


class TrackStatus(StrEnum):
    """TRACKING: a measurement was accepted this frame. COASTING: none this frame, the filter predicts and
    its covariance grows. LOST: never initialised, or no accepted measurement for the lost timeout."""

    TRACKING = "tracking"
    COASTING = "coasting"
    LOST = "lost"


class DetectionFlag(IntFlag):
    """What is special about one detected green blob."""

    NONE = 0
    IMAGE_BORDER = 1  # touches the image border: the marker may be cut off, its centroid biased
    ROI_BORDER = 2  # touches the border of the search window: it may continue outside it
    SMALL = 4  # area below the partial-occlusion fraction of the marker's expected area
    LARGE = 8  # area above the merge factor: two blobs merged, or not a marker


class ViewStatus(StrEnum):
    """What one camera saw of one marker in one frame, after association."""

    SEEN = "seen"  # a detection was associated and used
    HIDDEN = "hidden"  # no detection inside the gate (occluded, or missed)
    PARTIAL = "partial"  # a detection inside the gate, too small: partly hidden, centroid biased; not used
    MERGED = "merged"  # a detection inside the gate, too large or cut by a border; not used
    REJECTED = "rejected"  # associated, then dropped by the epipolar or the reprojection consistency test
    OUTSIDE = "outside"  # predicted outside the image
    UNKNOWN = "unknown"  # no prediction and no initialisation: identity not known


@dataclass(frozen=True)
class MarkerDetection:
    """One green blob in one image.

    Attributes:
        u, v: centroid [px] (sub-pixel, in the captured, distorted image).
        area: number of pixels in the blob [px].
        bbox: (x, y, width, height) of the blob's bounding box [px].
        flags: see `DetectionFlag`.
    """

    u: float
    v: float
    area: int
    bbox: tuple[int, int, int, int]
    flags: DetectionFlag = DetectionFlag.NONE

    @property
    def uv(self) -> NDArray[np.float64]:
        return np.array([self.u, self.v])


@dataclass(frozen=True)
class MarkerObservation:
    """What the stereo pair showed of one marker in one frame.

    Attributes:
        marker: which marker.
        left, right: the associated detection in each image, or None.
        left_status, right_status: see `ViewStatus`; a detection is used iff its status is SEEN.
    """

    marker: MarkerId
    left: MarkerDetection | None
    right: MarkerDetection | None
    left_status: ViewStatus
    right_status: ViewStatus

    @property
    def in_both(self) -> bool:
        return self.left_status is ViewStatus.SEEN and self.right_status is ViewStatus.SEEN

    @property
    def n_views(self) -> int:
        return int(self.left_status is ViewStatus.SEEN) + int(self.right_status is ViewStatus.SEEN)


@dataclass(frozen=True, eq=False)
class StereoPoints:
    """The used marker centroids of one frame, in ideal (undistorted) pixels, for the pose fit.

    Attributes:
        uv_left, uv_right: (3, 2) ideal pixels of tail, middle, tip [px]; rows not seen hold zeros.
        seen_left, seen_right: (3,) bool, which rows are measurements.
    """

    uv_left: NDArray[np.float64]
    uv_right: NDArray[np.float64]
    seen_left: NDArray[np.bool_]
    seen_right: NDArray[np.bool_]

    @property
    def n_points(self) -> int:
        return int(self.seen_left.sum() + self.seen_right.sum())

    @property
    def in_both(self) -> NDArray[np.bool_]:
        return self.seen_left & self.seen_right

    def without(self, camera: int, marker: int) -> StereoPoints:
        """A copy with one view (camera 0 = left, 1 = right) removed."""
        sl, sr = self.seen_left.copy(), self.seen_right.copy()
        (sl if camera == 0 else sr)[marker] = False
        return StereoPoints(self.uv_left, self.uv_right, sl, sr)


@dataclass(frozen=True, eq=False)
class PoseMeasurement:
    """The needle pose measured from one stereo frame, before filtering.

    Attributes:
        T_ee_needle: measured pose.
        covariance: 6x6 covariance of ``[dc, dtheta]`` in ``ee`` [m^2, rad^2]: ``dc`` moves the circle centre,
            ``dtheta`` rotates the needle about its centre (``R = exp(dtheta) R_meas``).
        rms_px: RMS reprojection residual of the used image points [px].
        n_points: number of image points used (a marker seen in both images counts twice).
        chi2, dof: reprojection chi-square and its degrees of freedom (2 n_points - 6).
        method: ``"reprojection"`` (refined on both images) or ``"triangulate_fit"``.
        fit_rms: RMS 3-D residual of the triangulate-then-fit model fit [m] (NaN-free; 0 if not computed).
    """

    T_ee_needle: NDArray[np.float64]
    covariance: NDArray[np.float64]
    rms_px: float
    n_points: int
    chi2: float
    dof: int
    method: str
    fit_rms: float = 0.0


@dataclass(frozen=True)
class UpdateInfo:
    """How this frame's image points entered the filter.

    Attributes:
        kind: ``"init"`` (the filter started from a checked pose measurement) or ``"tracking"`` (iterated
            EKF update with the image points).
        n_points: image points used (a marker seen in both images counts twice).
        accepted: False if the filter's Mahalanobis gate rejected the points.
        mahalanobis2: squared Mahalanobis distance of the innovation at the prior (0 for ``"init"``).
        dof: its degrees of freedom (2 n_points).
        chi2: reprojection chi-square of the points at the new estimate (or of the initial measurement).
    """

    kind: str
    n_points: int
    accepted: bool
    mahalanobis2: float
    dof: int
    chi2: float


@dataclass(frozen=True)
class TrackerCounters:
    """Running counts of every case the tracker handled (never guessed), since it was created."""

    frames: int = 0
    full_frame_searches: int = 0  # frames searched without a prediction (start-up and after LOST)
    initialisations: int = 0  # successful automatic initialisations
    init_failures: int = 0  # full-frame searches that found no needle-shaped triple of markers
    init_ambiguous: int = 0  # ... that found two triples fitting the model about equally well
    views_seen: int = 0  # marker views (marker x camera) associated and used
    views_hidden: int = 0  # marker views with no detection in the gate (occlusion, miss)
    views_partial: int = 0  # marker views whose blob was too small: partly occluded, not used
    views_merged: int = 0  # marker views whose blob was too large or cut by a border, not used
    views_outside: int = 0  # marker views predicted outside the image
    one_camera_only: int = 0  # markers seen in exactly one camera (used as 2-D constraints)
    spurious_blobs: int = 0  # green blobs that matched no marker (in the search windows, or at initialisation)
    fragments: int = 0  # extra blobs in the gate of a partly hidden marker (a band cut in two by the tool)
    epipolar_rejections: int = 0  # marker pairs dropped for breaking the epipolar constraint
    inconsistent_fits: int = 0  # initial measurements whose reprojection chi-square failed (leave-one-out)
    views_dropped_by_consistency: int = 0  # marker views removed by leave-one-out
    no_measurement: int = 0  # tracking frames with fewer than 2 usable image points
    measurements_accepted: int = 0
    measurements_gated: int = 0  # frames whose points the filter's Mahalanobis gate rejected
    mirror_flips: int = 0  # still-pose batch fits that chose the mirrored tilt and re-seeded the filter
    batch_restarts: int = 0  # still-pose batches that failed their chi-square (the needle moved): restarted
    coasting_frames: int = 0
    lost_events: int = 0  # transitions into LOST after having tracked
    reacquisitions: int = 0  # LOST tracks picked up again from >= 2 markers in stereo near the last pose
    # Candidate poses (a tracking update, a re-initialisation, a still-pose batch) that reversed the plane
    # normal or the tail -> tip direction against the prediction and were not used (`estimation.flips`) ...
    flips_gated: int = 0
    # ... and the times such evidence persisted for `filter.flip_persistence_frames` frames: re-initialised on it.
    flips_accepted: int = 0
    # Faults (docs/estimation.md, "Bad input and faults"): frames not searched because an image was blown
    # out or too dark to segment (`estimation.exposure`; the filter coasts) ...
    frames_overexposed: int = 0
    frames_underexposed: int = 0
    # ... and tracking frames whose prediction put fewer than 2 marker views inside the images (the needle
    # left the view: nothing to measure, the filter coasts, then goes LOST).
    needle_out_of_view: int = 0
    # Partly covered marker views whose centroid was corrected from their visible end (`estimation.partial`).
    views_partial_corrected: int = 0
    # ``features: markers+wire`` frames whose needle was too near edge-on for its wire to show an arc
    # (`estimation.wire_fit.MIN_SAGITTA_WIRE_WIDTHS`): the markers were fitted alone.
    wire_edge_on: int = 0
    # ... and tracks re-seeded on their mirror, which explained the frames persistently better near face-on
    # (`estimation.wire_fit.WireFeature.mirror_check`).
    wire_mirror_switches: int = 0

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class ProcessNoise:
    """The white-noise acceleration spectral densities of the filter's constant-velocity model
    (``filter.accel_psd``, ``filter.angular_accel_psd`` in configs/estimation.yaml)."""

    accel_psd: float  # [m^2/s^3]
    angular_accel_psd: float  # [rad^2/s^3]


def constant_velocity_model(dt: float, noise: ProcessNoise) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Transition F and process noise Q (12x12, state ``[c, dtheta, v, w]``) over `dt` [s] of the
    constant-velocity model: Bar-Shalom's discretised continuous white-noise acceleration, per axis
    ``Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``. The filter's `predict` and `NeedleEstimate.predicted_to`
    both use it, so a predicted estimate is the filter's own prediction."""
    F = np.eye(12)
    Q = np.zeros((12, 12))
    for i in range(6):
        F[i, i + 6] = dt
    q3, q2, q1 = dt**3 / 3.0, dt**2 / 2.0, dt
    for i, q in ((0, noise.accel_psd), (3, noise.angular_accel_psd)):
        for k in range(3):
            a, b = i + k, i + k + 6
            Q[a, a], Q[a, b], Q[b, a], Q[b, b] = q3 * q, q2 * q, q2 * q, q1 * q
    return F, Q


@dataclass(frozen=True, eq=False)
class NeedleEstimate:
    """The filtered needle estimate for one stereo frame (docs/architecture.md, data flow step 2).

    Attributes:
        timestamp: capture time of the frame [s].
        status: see `TrackStatus`. The pose fields are None iff the status is LOST.
        still: the stillness decision (hysteresis, see `estimation.stillness`); False unless TRACKING.
            While still, the pose and covariance are those of the batch fit over the resting frames.
        T_ee_needle: needle pose in the left camera frame.
        T_rc_needle: the same in the PSM base frame (None if the pipeline has no ``T_rc_ee``).
        covariance: 6x6 covariance of ``[dc, dtheta]`` in ``ee`` [m^2, rad^2] (see `PoseMeasurement`).
        velocity: filtered centre velocity in ``ee`` [m/s].
        angular_velocity: filtered angular velocity in ``ee`` [rad/s].
        observations: per marker (tail, middle, tip), what the two cameras showed.
        update: how this frame's points entered the filter (None if there were too few).
        still_frames: frames in the still-pose batch (0 unless still).
        counters: the tracker's running counts, after this frame.
        state_covariance: 12x12 covariance of ``[dc, dtheta, v, w]`` [SI] whose pose block is `covariance`
            (None: not known, e.g. an estimate built by hand; `predicted_to` then keeps `covariance`).
        process_noise: the filter's process model, for `predicted_to` (None: covariance not grown).
        pose_time: the time [s] the pose, velocities and covariances refer to: None for `timestamp` (the
            capture time); `predicted_to` sets it. ``timestamp`` stays the capture time of the frame.
    """

    timestamp: float
    status: TrackStatus
    still: bool
    T_ee_needle: NDArray[np.float64] | None
    T_rc_needle: NDArray[np.float64] | None
    covariance: NDArray[np.float64] | None
    velocity: NDArray[np.float64] | None
    angular_velocity: NDArray[np.float64] | None
    observations: tuple[MarkerObservation, ...]
    update: UpdateInfo | None
    still_frames: int
    counters: TrackerCounters
    state_covariance: NDArray[np.float64] | None = None
    process_noise: ProcessNoise | None = None
    pose_time: float | None = None

    @property
    def time_of_pose(self) -> float:
        """The time [s] the pose refers to: `pose_time`, or the capture time."""
        return self.timestamp if self.pose_time is None else self.pose_time

    def predicted_to(self, t: float) -> NeedleEstimate:
        """This estimate predicted to time `t` [s] (>= `time_of_pose`) by the filter's constant-velocity
        model (`constant_velocity_model`), e.g. from the frame's capture time to the time of use.

        The centre moves by ``v dt`` and the rotation by ``exp(w dt)`` (``w`` in ``ee``: exact for a
        constant twist), the covariance grows as the filter's ``F P F^T + Q``. The capture `timestamp`,
        status, still flag, observations and counters are kept; `pose_time` becomes `t`. A LOST estimate
        (no pose) is returned unchanged; without velocities the pose is kept (zero velocity); without
        `state_covariance` and `process_noise` the covariance is kept.
        """
        if isinstance(t, bool) or not isinstance(t, int | float | np.floating | np.integer) or not math.isfinite(t):
            raise TimestampError(f"t must be a finite number of seconds, got {t!r}")
        t0 = self.time_of_pose
        dt = float(t) - t0
        if dt < 0.0:
            raise TimestampError(f"t = {t!r} s is before the estimate's time {t0!r} s: an estimate is only "
                                 "predicted forward")
        if self.T_ee_needle is None or dt == 0.0:
            return self
        v = np.zeros(3) if self.velocity is None else self.velocity
        w = np.zeros(3) if self.angular_velocity is None else self.angular_velocity
        T = frames.transform(frames.so3_exp(w * dt) @ self.T_ee_needle[:3, :3], self.T_ee_needle[:3, 3] + v * dt)
        T_rc = None
        if self.T_rc_needle is not None:
            T_rc = self.T_rc_needle @ frames.inverse(self.T_ee_needle) @ T  # T_rc_ee @ T
        P6, P12 = self.covariance, self.state_covariance
        if P6 is not None and P12 is not None and self.process_noise is not None:
            F, Q = constant_velocity_model(dt, self.process_noise)
            P12 = F @ P12 @ F.T + Q
            P12 = 0.5 * (P12 + P12.T)
            P6 = P12[:6, :6].copy()
        return dataclasses.replace(self, T_ee_needle=T, T_rc_needle=T_rc, covariance=P6, state_covariance=P12,
                                   pose_time=float(t))

    @property
    def centre_ee(self) -> NDArray[np.float64] | None:
        """Circle centre in ``ee`` [m]."""
        return None if self.T_ee_needle is None else self.T_ee_needle[:3, 3].copy()

    @property
    def normal_ee(self) -> NDArray[np.float64] | None:
        """Plane normal (needle z: tail -> tip turns positively about it) in ``ee``."""
        return None if self.T_ee_needle is None else self.T_ee_needle[:3, 2].copy()

    @property
    def plane_ee(self) -> Plane | None:
        """The needle plane in ``ee`` (where the paper's target point P_pl lies)."""
        if self.T_ee_needle is None:
            return None
        return Plane.from_point_normal(self.T_ee_needle[:3, 3], self.T_ee_needle[:3, 2])

    @property
    def plane_rc(self) -> Plane | None:
        """The needle plane in ``rc`` (None without ``T_rc_needle``)."""
        if self.T_rc_needle is None:
            return None
        return Plane.from_point_normal(self.T_rc_needle[:3, 3], self.T_rc_needle[:3, 2])
