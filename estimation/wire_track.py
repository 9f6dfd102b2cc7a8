"""The markerless per-frame step (``features: wire``; docs/estimation.md, "Markerless"): what
`pipeline.NeedlePipeline.process` runs instead of the marker tracker.

- No track: `wire_init.WireInitialiser` searches the whole stereo pair; FOUND starts the filter
  (``initialisations``), AMBIGUOUS and EDGE_ON are refused and counted (``init_ambiguous``), NO_ARC counted
  as ``init_failures``; the status stays LOST until a start is found: never a guess.
- Tracking: the wire's samples (no band gaps) and its two ends (`wire_ends.WireEnds`: the rotation about
  the normal, which the arc alone leaves free), measured once at the filter's prediction (frozen), fused by
  the iterated EKF update behind its Mahalanobis gate (`NeedleKalmanFilter.update_pixels`). A frame whose
  wire is found at fewer than `wire_init.MIN_FOUND_FRACTION` of the samples in either image is not fused
  (``no_measurement``: the filter coasts). An update that reverses the needle against the prediction is
  undone (``flips_gated``, `estimation.flips`, with ``filter.flip_gate``); if that persists, the track is
  dropped for a fresh search (``flips_accepted``).
- Stillness (`_still_now`: the filtered centre's spread over the dwell window, with the markers'
  speed thresholds; the task plans only on a still needle). No still-pose batch: the filter's pose is the
  estimate. The marker observations are reported UNKNOWN.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.config import EstimationConfig, StillnessConfig
from estimation.flips import FlipVerdict
from estimation.needle import NeedleModel
from estimation.state import (
    MarkerId,
    MarkerObservation,
    NeedleEstimate,
    TrackStatus,
    UpdateInfo,
    ViewStatus,
)
from estimation.wire_init import MIN_FOUND_FRACTION, WireInitialiser, WireInitStatus

if TYPE_CHECKING:
    from estimation.pipeline import NeedlePipeline

_UNSEEN = tuple(MarkerObservation(m, None, None, ViewStatus.UNKNOWN, ViewStatus.UNKNOWN) for m in MarkerId)


class MarkerlessStep:
    """One frame of the markerless mode on `pipeline`'s filter, flip gates and counters."""

    def __init__(self, initialiser: WireInitialiser, stillness: StillnessConfig | None = None) -> None:
        self.initialiser = initialiser
        self.stillness = stillness
        self._poses: deque[tuple[float, NDArray[np.float64]]] = deque()  # (t, centre) of tracked frames
        self._still = False

    @classmethod
    def for_config(cls, rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> MarkerlessStep | None:
        """The markerless step of `config`; None unless ``features: wire``."""
        if config.features != "wire" or config.wire is None:
            return None
        return cls(WireInitialiser(rig, model, config.wire, config.tracker, config.tracker.pixel_sigma,
                                   config.detector.colour_order), config.stillness)

    def _still_now(self, t: float, status: TrackStatus, c: NDArray[np.float64]) -> bool:
        """Stillness without markers, with the markers' thresholds (``stillness.speed_enter`` / ``_exit``
        over ``dwell``): still when the filtered centre stayed within ``speed_enter * dwell`` (0.4 mm) of
        its mean over the last ``dwell`` of tracked frames, moving again beyond ``speed_exit * dwell``.
        Not calibrated on its own noise yet (the marker test's is in configs/estimation.yaml)."""
        cfg = self.stillness
        if cfg is None or status is not TrackStatus.TRACKING:
            self._poses.clear()
            self._still = False
            return False
        self._poses.append((t, c.copy()))
        while self._poses and t - self._poses[0][0] > cfg.dwell + 1e-9:
            self._poses.popleft()
        span = t - self._poses[0][0]
        if span < cfg.dwell - 0.05:  # a window one frame short of the dwell still counts (25 Hz)
            self._still = False
            return False
        pts = np.array([p for _, p in self._poses])
        spread = float(np.max(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))
        limit = (cfg.speed_exit if self._still else cfg.speed_enter) * cfg.dwell
        self._still = spread <= limit
        return self._still

    def process(self, pipe: NeedlePipeline, images: tuple[NDArray[np.uint8], NDArray[np.uint8]] | None,
                t: float) -> NeedleEstimate:
        """One frame of the markerless mode; `images` None = a pair the exposure test refused: the filter
        only predicts (coasts), as with markers."""
        c = pipe._counts
        c["frames"] += 1
        kf = pipe.filter
        if kf.initialised:
            kf.predict(t)
            if kf.status() is TrackStatus.LOST:
                c["lost_events"] += 1
                pipe.reset()
        if images is None:
            update = None
        else:
            update = self._track(pipe, images) if kf.initialised else self._initialise(pipe, images, t)
        status = kf.status()
        if status is TrackStatus.COASTING:
            c["coasting_frames"] += 1
        if status is TrackStatus.LOST:
            self._still_now(t, status, np.zeros(3))
            return NeedleEstimate(t, status, False, None, None, None, None, None, _UNSEEN, update, 0, pipe.counters)
        T = kf.pose
        T_rc = None if pipe.T_rc_ee is None else pipe.T_rc_ee @ T
        still = self._still_now(t, status, T[:3, 3])
        return NeedleEstimate(t, status, still, T, T_rc, kf.pose_covariance, kf.velocity, kf.angular_velocity,
                              _UNSEEN, update, 0, pipe.counters, kf.covariance, kf.process_noise)

    def _initialise(self, pipe: NeedlePipeline, images: tuple[NDArray[np.uint8], NDArray[np.uint8]],
                    t: float) -> UpdateInfo | None:
        c = pipe._counts
        c["full_frame_searches"] += 1
        res = self.initialiser.initialise(images)
        if res.status is WireInitStatus.FOUND and res.T_ee_needle is not None and res.covariance is not None:
            pipe.filter.initialise(t, res.T_ee_needle, res.covariance)
            c["initialisations"] += 1
            c["measurements_accepted"] += 1
            return UpdateInfo("init", 0, True, 0.0, 0, res.cost)
        refused = res.status in (WireInitStatus.AMBIGUOUS, WireInitStatus.EDGE_ON)
        c["init_ambiguous" if refused else "init_failures"] += 1
        return None

    def _track(self, pipe: NeedlePipeline, images: tuple[NDArray[np.uint8], NDArray[np.uint8]]) -> UpdateInfo | None:
        c = pipe._counts
        kf = pipe.filter
        T0 = kf.pose
        obs = self.initialiser.observations(images, T0)
        obs.freeze(T0)
        frozen = obs.wire._frozen
        m = obs.wire.n_points
        found = frozen[2] if frozen is not None else np.zeros(2 * m, dtype=bool)
        if min(found[:m].mean(), found[m:].mean()) < MIN_FOUND_FRACTION:
            c["no_measurement"] += 1
            return None
        snap = kf.snapshot()
        rot_cov = kf.pose_covariance[3:, 3:]
        accepted, d2, chi2 = kf.update_pixels(obs, self.initialiser.pixel_sigma)  # type: ignore[arg-type]
        n = obs.n_points
        if accepted:
            verdict = pipe.flips.check(T0, rot_cov, kf.pose)
            if verdict is not FlipVerdict.SAME:
                kf.restore(snap)
                if verdict is FlipVerdict.ACCEPTED:  # persistent: search afresh next frame
                    c["flips_accepted"] += 1
                    pipe.reset()
                else:
                    c["flips_gated"] += 1
                return UpdateInfo("tracking", n, False, d2, 2 * n, chi2)
        c["measurements_accepted" if accepted else "measurements_gated"] += 1
        return UpdateInfo("tracking", n, accepted, d2, 2 * n, chi2)
