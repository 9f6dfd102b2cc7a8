"""The joint markers + wire pose fit, and the pipeline's entry to it (docs/estimation.md).

- `JointObservations`: markers (`reprojection.PoseObservations`) and wire (`wire.WireObservations`)
  stacked behind the markers' interface (``n_points``, ``evaluate``), so that `reprojection.fit_pose` and
  `kalman.NeedleKalmanFilter.update_pixels` fuse them unchanged. Every residual is scaled to the
  tracker's ``pixel_sigma``, so both see one isotropic noise; pairs of scalar wire residuals fill the
  (n, 2) rows.
- `refine_with_wire`: the joint fit from a pose and from its `measurement.mirror_pose`; the one whose
  wire matches better (`WireObservations.silhouette_cost`) is kept: the face-on two-solution ambiguity.
- `WireFeature`: what `pipeline.NeedlePipeline` calls for ``features: markers+wire``.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.config import EstimationConfig, WireConfig
from estimation.errors import InvalidInput
from estimation.kalman import NeedleKalmanFilter
from estimation.measurement import mirror_pose
from estimation.needle import NeedleModel
from estimation.reprojection import PoseObservations, RefinedPose, fit_pose
from estimation.state import PoseMeasurement, StereoPoints
from estimation.wire import WireObservations, wire_observations
from planner import frames
from planner.errors import ConfigError

# The fit on the frozen wire (`WireObservations.freeze`) is re-measured at its result until it moves by
# less than 5 um / 0.5 mrad (~0.03 px at 120 mm: the profile then finds the same points), at most 4 times
# (a start 10-15 deg off converges in 2-3).
REMEASURE_TOLERANCE_M = 5e-6
REMEASURE_TOLERANCE_RAD = 5e-4
MAX_REMEASURES = 4

# While tracking (`WireFeature.fuse`; docs/estimation.md, "Speed"), the wire is searched +- 8 px instead of
# wire.search_px (12: sized for a start 15 deg off): the prior's projected arc is within ~2-3 px (its
# predicted marker sigma) and a 4 px wide wire needs 2-3 px either side; on the FOLLOW render sequence this
# also measured slightly better (0.22 vs 0.25 mm, 1.19 vs 1.25 deg mean). The iterated update stops at
# 10 um / 10 urad (0.05 px at 120 mm, ~1/20 of one frame's error) instead of 0.1 um: it converges
# linearly (x10-30 a step), so this saves 1-2 of its 5-6 evaluations; same errors to 3 digits there.
TRACKING_SEARCH_PX = 8
TRACKING_IEKF_TOLERANCE = 1e-5


class JointObservations:
    """Markers (`reprojection.PoseObservations`) and wire (`WireObservations`) as one observation set, the
    markers' residuals scaled by `marker_scale` (``pixel_sigma / marker_sigma_px``) like the wire's."""

    def __init__(self, markers: PoseObservations, wire: WireObservations, marker_scale: float = 1.0) -> None:
        self.markers = markers
        self.wire = wire
        self.marker_scale = marker_scale

    @property
    def n_points(self) -> int:
        return self.markers.n_points + self.wire.n_points

    def evaluate(self, R: NDArray[np.float64], c: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                                 NDArray[np.float64]]:
        r1, J1 = self.markers.evaluate(R, c) if self.markers.n_points else (np.zeros((0, 2)), np.zeros((0, 6)))
        r2, J2 = self.wire.evaluate(R, c)
        k = self.marker_scale
        return np.concatenate([r1 * k, r2], axis=0), np.concatenate([J1 * k, J2], axis=0)


def _fit_frozen(obs: JointObservations, T0: NDArray[np.float64], sigma_px: float,
                max_iterations: int) -> RefinedPose:
    """`fit_pose` on the wire frozen at the start, re-measured at each result, until the pose moves less
    than `REMEASURE_TOLERANCE_M` / `_RAD` (at most `MAX_REMEASURES` times); the wire is left thawed."""
    T = T0
    try:
        for _ in range(MAX_REMEASURES):
            obs.wire.freeze(T[:3, :3], T[:3, 3])
            ref = fit_pose(obs, T, sigma_px=sigma_px, max_iterations=max_iterations)
            dc = float(np.linalg.norm(ref.T_ee_needle[:3, 3] - T[:3, 3]))
            dr = float(np.linalg.norm(frames.so3_log(ref.T_ee_needle[:3, :3] @ T[:3, :3].T)))
            T = ref.T_ee_needle
            if dc < REMEASURE_TOLERANCE_M and dr < REMEASURE_TOLERANCE_RAD:
                break
    finally:
        obs.wire.thaw()
    return ref


# The mirror start is tried only this close to face-on [deg]. The mirror's normal is 2x the tilt away from
# the true one: beyond 45 deg of tilt it is more than 90 deg off, a flip that the markers' triangle already
# rules out (docs/estimation.md, "Markers plus wire"). Near edge-on the mirror is the needle turned over,
# and the wire's silhouette (a line there) cannot tell them apart: on the 90 deg render the mirror won
# and the normal came out 133 deg off.
MIRROR_MAX_TILT_DEG = 45.0


# Beyond this the wire joins neither fit [-]: `WireFeature.sees_arc`. A half arc of radius R tilted by t from
# face-on projects with a sagitta of R cos t; once that is under 3 wire widths (cos t < 3 d / R = 0.2 for the
# 0.8 mm wire on the 12 mm arc: t > 78.5 deg, at any depth) the silhouette is a thick line, which fixes
# neither the tilt nor its sign. Measured on the renders (docs/estimation.md): at 75 deg the wire still
# helped (1.5 vs 2.0 mm), at 90 deg it coasted 91 % of frames, 2.3 deg / 3.0 mm against the bands' 0.5 / 2.5.
MIN_SAGITTA_WIRE_WIDTHS = 3.0


# While tracking within `MIRROR_MAX_TILT_DEG` of face-on, the filter's pose is tested against its refined
# mirror (`WireFeature.mirror_check`), since the iterated update, linearised at the prior, never crosses
# from one optimum to the other: a needle turning through face-on can leave it on the mirror (trial 4 of
# approach_grasp_40.yaml: 30 deg off for 5 s). Every 10th tracked frame (0.4 s at 25 Hz): the check is one
# joint fit from the mirror, ~10-15 ms, so ~1-1.5 ms a frame on average. The mirror replaces the pose after
# it wins 2 checks in a row (0.8 s of evidence: more than one bad frame; trial 4's wrong track lost every
# check from 0.7 s on, by 35-60) by more than 9 in the joint cost (units of sigma^2, i.e. twice a
# log-likelihood ratio: e^4.5 ~ 90 to 1 per check).
MIRROR_CHECK_EVERY_FRAMES = 10
MIRROR_WINS_NEEDED = 2
MIRROR_COST_MARGIN = 9.0
# ... and only if the other optimum's normal is this far from the filter's [deg]: the mirror of a needle at
# tilt t is 2 t away, and a tracked pose's normal is within ~2-5 deg (p99) of the truth on the renders, so
# 10 deg separates "another optimum" from "the same one, refined on one frame".
MIRROR_SWITCH_MIN_DEG = 10.0


def tilt_from_line_of_sight_deg(T_ee_needle: NDArray[np.float64]) -> float:
    """The angle between the needle plane's normal and the line of sight to its centre [deg], 0 = face-on."""
    c = T_ee_needle[:3, 3]
    cos = abs(float(T_ee_needle[:3, 2] @ c)) / float(np.linalg.norm(c))
    return math.degrees(math.acos(min(1.0, cos)))


def refine_with_wire(markers: PoseObservations, wire: WireObservations, T_start: NDArray[np.float64], *,
                     sigma_px: float, max_iterations: int, marker_sigma_px: float | None = None,
                     try_mirror: bool = True) -> RefinedPose:
    """The joint markers + wire fit from `T_start` and (if `try_mirror`) from its `mirror_pose`; of the
    well-determined fits, the one with the lower marker chi-square (at `marker_sigma_px`, default
    `sigma_px`) plus `WireObservations.silhouette_cost` is kept. The covariance is in units of
    `sigma_px`, the noise every residual is scaled to."""
    sm = sigma_px if marker_sigma_px is None else marker_sigma_px
    obs = JointObservations(markers, wire, sigma_px / sm)
    starts = [T_start, mirror_pose(T_start)] if try_mirror else [T_start]
    best: tuple[float, RefinedPose] | None = None
    for T0 in starts:
        try:
            ref = _fit_frozen(obs, T0, sigma_px, max_iterations)
        except InvalidInput:
            continue
        R, c = ref.T_ee_needle[:3, :3], ref.T_ee_needle[:3, 3]
        rm = markers.evaluate(R, c)[0] if markers.n_points else np.zeros((0, 2))
        cost = float(np.sum(rm * rm)) / (sm * sm) + wire.silhouette_cost(R, c)
        if best is None or (ref.well_determined and not best[1].well_determined) or (
                ref.well_determined == best[1].well_determined and cost < best[0]):
            best = (cost, ref)
    if best is None:
        raise InvalidInput("no start of the wire fit gave a valid pose")
    return best[1]


class WireFeature:
    """What the pipeline calls for ``features: markers+wire`` (`for_config` gives None otherwise)."""

    def __init__(self, rig: StereoRig, model: NeedleModel, config: WireConfig, pixel_sigma: float,
                 colour_order: str, max_iterations: int) -> None:
        self.rig = rig
        self.model = model
        self.config = config
        self.pixel_sigma = pixel_sigma
        self.colour_order = colour_order
        self.max_iterations = max_iterations
        self._frames_since_check = 0
        self._mirror_wins = 0

    @classmethod
    def for_config(cls, rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> WireFeature | None:
        """The wire feature of `config`; None for ``features: markers`` and ``wire`` (the markerless mode
        has its own step, `estimation.wire_track.MarkerlessStep`)."""
        if config.features in ("markers", "wire"):
            return None
        if config.wire is None:
            raise ConfigError("wire", None, "a 'wire' section for features: markers+wire")
        return cls(rig, model, config.wire, config.tracker.pixel_sigma, config.detector.colour_order,
                   config.tracker.max_iterations)

    @functools.cached_property
    def _min_cos_tilt(self) -> float:
        return min(1.0, MIN_SAGITTA_WIRE_WIDTHS * self.model.wire_diameter / self.model.radius)

    def sees_arc(self, T_ee_needle: NDArray[np.float64]) -> bool:
        """Whether the needle at `T_ee_needle` is far enough from edge-on for its wire to show an arc
        (`MIN_SAGITTA_WIRE_WIDTHS`); if not, the markers alone are fitted (counted, ``wire_edge_on``)."""
        return math.cos(math.radians(tilt_from_line_of_sight_deg(T_ee_needle))) >= self._min_cos_tilt

    def observations(self, images: tuple[NDArray[np.uint8], NDArray[np.uint8]],
                     T_ee_needle: NDArray[np.float64]) -> WireObservations:
        return wire_observations(self.rig, self.model, images, T_ee_needle, self.config, self.pixel_sigma,
                                 self.colour_order)

    def joint(self, markers: PoseObservations, images: tuple[NDArray[np.uint8], NDArray[np.uint8]],
              T_ee_needle: NDArray[np.float64]) -> JointObservations:
        """Markers plus the wire, its evidence windowed around the needle at `T_ee_needle` (the prior)."""
        return JointObservations(markers, self.observations(images, T_ee_needle),
                                 self.pixel_sigma / self.config.marker_sigma_px)

    @functools.cached_property
    def _tracking_config(self) -> WireConfig:
        return dataclasses.replace(self.config, search_px=min(self.config.search_px, TRACKING_SEARCH_PX))

    def fuse(self, kf: NeedleKalmanFilter, markers: PoseObservations,
             images: tuple[NDArray[np.uint8], NDArray[np.uint8]]) -> tuple[bool, float, float]:
        """Fuse the markers and the wire into `kf` (iterated EKF, `NeedleKalmanFilter.update_pixels`).

        Returns (accepted, squared Mahalanobis distance of the joint innovation, the markers' own
        reprojection chi-square at the updated pose, at `marker_sigma_px`, their noise in the joint fit):
        the pipeline's consistency test compares the last with the markers' 2 n - 6 dof, as without the
        wire (the wire's samples have their own robust weights and truncation instead).
        """
        T0 = kf.pose
        # Tracking: the narrower wire search and the looser stop of `TRACKING_SEARCH_PX` / `TRACKING_IEKF_TOLERANCE`.
        joint = JointObservations(markers, wire_observations(self.rig, self.model, images, T0, self._tracking_config,
                                                             self.pixel_sigma, self.colour_order),
                                  self.pixel_sigma / self.config.marker_sigma_px)
        joint.wire.freeze(T0[:3, :3], T0[:3, 3])  # measured once at the prior, like the markers
        accepted, d2, chi2_joint = kf.update_pixels(joint, self.pixel_sigma,  # type: ignore[arg-type]
                                                    tolerance=TRACKING_IEKF_TOLERANCE)
        if not accepted:
            return accepted, d2, chi2_joint
        T = kf.pose
        r, _ = markers.evaluate(T[:3, :3], T[:3, 3])
        sm = self.config.marker_sigma_px
        return accepted, d2, float(np.sum(r * r)) / (sm * sm)

    def mirror_check(self, kf: NeedleKalmanFilter, points: StereoPoints,
                     images: tuple[NDArray[np.uint8], NDArray[np.uint8]]) -> bool:
        """After a tracking update: every `MIRROR_CHECK_EVERY_FRAMES` frames near face-on, the joint cost at
        the filter's pose against the refined mirror's; once the mirror has won `MIRROR_WINS_NEEDED` checks
        in a row by `MIRROR_COST_MARGIN`, the filter is re-initialised on it. True if it was."""
        T = kf.pose
        if tilt_from_line_of_sight_deg(T) >= MIRROR_MAX_TILT_DEG:
            self._frames_since_check, self._mirror_wins = 0, 0
            return False
        self._frames_since_check += 1
        if self._frames_since_check < MIRROR_CHECK_EVERY_FRAMES:
            return False
        self._frames_since_check = 0
        markers = PoseObservations.from_points(self.rig, self.model, points)
        sm = self.config.marker_sigma_px
        wire = self.observations(images, T)

        def cost(P: NDArray[np.float64]) -> float:
            r = markers.evaluate(P[:3, :3], P[:3, 3])[0] if markers.n_points else np.zeros((0, 2))
            return float(np.sum(r * r)) / (sm * sm) + wire.silhouette_cost(P[:3, :3], P[:3, 3])

        try:  # this frame's best fit from the mirror (the initialisation's joint fit, one start)
            ref = refine_with_wire(markers, wire, mirror_pose(T), sigma_px=self.pixel_sigma, marker_sigma_px=sm,
                                   max_iterations=self.max_iterations, try_mirror=False)
        except InvalidInput:
            self._mirror_wins = 0
            return False

        # A win: the frame's best fit is another optimum (its normal `MIRROR_SWITCH_MIN_DEG` away), and the
        # filter's pose explains the frame worse by the margin; the same optimum refined is never a win.
        away = math.degrees(math.acos(min(1.0, abs(float(ref.T_ee_needle[:3, 2] @ T[:3, 2])))))
        better = ref.well_determined and ref.covariance is not None and away > MIRROR_SWITCH_MIN_DEG and (
            cost(T) - cost(ref.T_ee_needle) > MIRROR_COST_MARGIN)
        self._mirror_wins = self._mirror_wins + 1 if better else 0
        if self._mirror_wins < MIRROR_WINS_NEEDED or ref.covariance is None:
            return False
        self._mirror_wins = 0
        t = kf.time
        if t is None:
            return False
        kf.initialise(t, ref.T_ee_needle, ref.covariance)
        return True

    def reset(self) -> None:
        """Forget the mirror checks' run (a new track)."""
        self._frames_since_check, self._mirror_wins = 0, 0

    def refine_measurement(self, measurement: PoseMeasurement, points: StereoPoints,
                           images: tuple[NDArray[np.uint8], NDArray[np.uint8]]) -> PoseMeasurement:
        """The markers' measurement refined jointly with the wire, from it and from its mirror
        (`refine_with_wire`); the markers' own if the joint fit fails or is not well determined."""
        markers = PoseObservations.from_points(self.rig, self.model, points)
        T = measurement.T_ee_needle
        wire = self.observations(images, T)
        try:
            ref = refine_with_wire(markers, wire, T, sigma_px=self.pixel_sigma, max_iterations=self.max_iterations,
                                   marker_sigma_px=self.config.marker_sigma_px,
                                   try_mirror=tilt_from_line_of_sight_deg(T) < MIRROR_MAX_TILT_DEG)
        except InvalidInput:
            return measurement
        if not ref.well_determined or ref.covariance is None:
            return measurement
        return PoseMeasurement(ref.T_ee_needle, ref.covariance, ref.rms_px, measurement.n_points, measurement.chi2,
                               measurement.dof, "reprojection+wire", measurement.fit_rms)
