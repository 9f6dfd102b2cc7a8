"""Tracking-by-detection of the three needle markers in a stereo pair, with automatic initialisation.

Two modes, chosen by whether the caller (the pipeline) has a prediction from the filter:

- **Initialisation** (no prediction: start-up, or after LOST). Detect green blobs in both full images;
  pair left and right blobs that satisfy the epipolar constraint and give a depth in the working range;
  triangulate the pairs; among all triples of pairs, keep the one whose three chord lengths match the
  needle model's best (a chi-square on the chords, weighted by each triangulated point's covariance),
  which also names the markers tail / middle / tip by their order along the arc. No hand-picked ROI.
  Candidates the chords cannot separate (e.g. a strongly tilted needle, whose chords lie along the
  noisy depth axis) are compared by their reprojection fit; if two still fit about equally well (two
  needles, or a tail/tip order the images cannot settle) the initialisation waits and counts
  ``init_ambiguous``: the tracker does not guess.
- **Tracking** (prediction given). Project the predicted markers into both images with their
  covariance, search only windows around them, and assign blobs to markers by a gated (Mahalanobis)
  optimal assignment. Each marker view then is SEEN, HIDDEN (nothing in the gate: occluded), PARTIAL
  (a blob much smaller than the marker's predicted area: partly occluded, centroid biased, not used),
  MERGED (much larger, or cut by a border) or OUTSIDE the image. Unassigned blobs in the windows are
  counted as spurious (or as fragments of a partly hidden marker). Markers seen in both images must
  satisfy the epipolar constraint, otherwise the view farther from its prediction is REJECTED. A marker
  seen in one camera only is kept: it still constrains the pose fit with its two image coordinates.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from estimation.camera import StereoRig
from estimation.checks import as_image
from estimation.config import DetectorConfig, TrackerConfig
from estimation.errors import DegenerateGeometry, InvalidInput
from estimation.markers import MarkerDetector, Roi, merge_rois
from estimation.measurement import alternative_starts
from estimation.needle import NeedleModel, NeedlePoseFit, estimate_pose
from estimation.partial import correct_partial, green_mask
from estimation.prediction import (
    CameraPrediction,
    FrameObservations,
)
from estimation.reprojection import refine_pose
from estimation.state import (
    DetectionFlag,
    MarkerDetection,
    MarkerId,
    MarkerObservation,
    StereoPoints,
    ViewStatus,
)
from estimation.triangulation import triangulate, triangulation_covariance
from planner.errors import ConfigError

# Cost given to a forbidden (out-of-gate) assignment; any real squared Mahalanobis distance that passes
# the gate is far below it.
_FORBIDDEN = 1e9

# With ``tracker.partial_correction``, blobs below this fraction of the predicted area are checked for a
# cut end, SEEN ones too: a band 40 % covered still passes partial_area_ratio (0.5) with its centroid
# ~5-7 px off (synthetic renders, tests/estimation/test_partial.py); an uncut one is left as it is.
PARTIAL_CHECK_RATIO = 0.9

# At most this many chord-consistent candidate triples are compared by reprojection at initialisation
# (each costs ~6 refinements, ~1 ms).
MAX_AMBIGUOUS = 4

# Initialisation considers at most this many left-right candidate pairs (the best by epipolar distance):
# C(24, 3) = 2024 triples x 6 orders is still a few milliseconds of vectorised work.
MAX_INIT_PAIRS = 24


class MarkerTracker:
    """Detects, identifies and associates the three markers in stereo pairs (see the module docstring)."""

    def __init__(self, rig: StereoRig, model: NeedleModel, detector: DetectorConfig, config: TrackerConfig) -> None:
        if model.identity_margin < 2.0 * config.chord_tolerance:
            raise ConfigError(
                "needle.marker_arc", model.marker_arc,
                f"an asymmetric layout: the tail-middle and middle-tip chords differ by "
                f"{model.identity_margin * 1e3:.2f} mm, need >= 2 x tracker.chord_tolerance = "
                f"{2e3 * config.chord_tolerance:.2f} mm to tell tail from tip at initialisation",
            )
        self.rig = rig
        self.model = model
        self.config = config
        self.detector = MarkerDetector(detector)
        self._chi2_chords = float(chi2.ppf(config.consistency_probability, 3))
        self._gate2 = config.gate_sigma**2

    # -------------------------------------------------------------------------------------- tracking

    def track(self, left: NDArray[np.uint8], right: NDArray[np.uint8],
              prediction: tuple[CameraPrediction, CameraPrediction]) -> FrameObservations:
        """Detect blobs in windows around the predicted markers, then `associate` them (tracking mode)."""
        size = self.rig.size
        images = (as_image(left, "left", size), as_image(right, "right", size))
        blobs = [self.detector.detect(images[ci], self.search_windows(prediction[ci])) for ci in range(2)]
        return self.associate(blobs[0], blobs[1], prediction, images if self.config.partial_correction else None)

    def search_windows(self, pred: CameraPrediction) -> list[Roi]:
        """Non-overlapping windows (x0, y0, x1, y1) [px] around the predicted markers of one image."""
        cfg = self.config
        rois: list[Roi] = []
        gate_px = self._gate_px(pred)
        for i in range(3):
            if pred.in_view[i]:
                half = gate_px[i] + pred.extent[i] + cfg.roi_margin_px
                u, v = pred.uv[i]
                rois.append((math.floor(u - half), math.floor(v - half), math.ceil(u + half) + 1,
                             math.ceil(v + half) + 1))
        return merge_rois(rois)

    def _gate_px(self, pred: CameraPrediction) -> NDArray[np.float64]:
        lam = np.linalg.eigvalsh(pred.cov)[:, 1]
        return np.minimum(self.config.gate_sigma * np.sqrt(lam), self.config.gate_max_px)

    def associate(self, left: list[MarkerDetection], right: list[MarkerDetection],
                  prediction: tuple[CameraPrediction, CameraPrediction],
                  images: tuple[NDArray[np.uint8], NDArray[np.uint8]] | None = None) -> FrameObservations:
        """Assign detected blobs (from any detector, in captured-image pixels) to the predicted markers.
        With `images` (``tracker.partial_correction``), PARTIAL views are corrected where determined
        (`estimation.partial`)."""
        ev: Counter[str] = Counter()
        cams = (self.rig.left, self.rig.right)
        statuses: list[list[ViewStatus]] = [[ViewStatus.HIDDEN] * 3, [ViewStatus.HIDDEN] * 3]
        dets: list[list[MarkerDetection | None]] = [[None] * 3, [None] * 3]
        m2s = np.zeros((2, 3))
        for ci, blobs in enumerate((left, right)):
            statuses[ci], dets[ci], m2s[ci] = self._associate(blobs, prediction[ci], ev)
            if images is not None:
                self._correct_partial(images[ci], prediction[ci], statuses[ci], dets[ci], ev)
        uv_ideal = np.zeros((2, 3, 2))
        for ci in range(2):
            idx = [i for i in range(3) if dets[ci][i] is not None]
            if idx:
                raw = np.array([[dets[ci][i].u, dets[ci][i].v] for i in idx])
                uv_ideal[ci, idx] = cams[ci].undistort(raw)
        # Epipolar check of markers seen in both images.
        both = [i for i in range(3) if statuses[0][i] is ViewStatus.SEEN and statuses[1][i] is ViewStatus.SEEN]
        if both:
            d = self.rig.epipolar_distance(uv_ideal[0, both], uv_ideal[1, both])
            for k, i in enumerate(both):
                if d[k] > self.config.epipolar_max_px:
                    worse = 0 if m2s[0, i] >= m2s[1, i] else 1
                    statuses[worse][i] = ViewStatus.REJECTED
                    ev["epipolar_rejections"] += 1
        obs, pts = self._assemble(dets, statuses, uv_ideal, ev)
        return FrameObservations(obs, pts, None, ev)

    def _correct_partial(self, image: NDArray[np.uint8], pred: CameraPrediction, statuses: list[ViewStatus],
                         dets: list[MarkerDetection | None], ev: Counter[str]) -> None:
        """Replace each small blob's centroid (PARTIAL, or SEEN below `PARTIAL_CHECK_RATIO` of the predicted
        area) by its band's centre where a cut end determines it (`estimation.partial`): then SEEN."""
        h, w = image.shape[:2]
        det_ = self.detector
        for i in range(3):
            b = dets[i]
            if b is None or b.flags & DetectionFlag.IMAGE_BORDER or statuses[i] not in (
                    ViewStatus.PARTIAL, ViewStatus.SEEN) or b.area >= PARTIAL_CHECK_RATIO * pred.area_lo[i]:
                continue
            bx, by, bw, bh = b.bbox
            x0, y0, x1, y1 = max(0, bx), max(0, by), min(w, bx + bw), min(h, by + bh)
            mask = green_mask((det_.code, det_.lo, det_.hi), image, (x0, y0, x1, y1))
            fix = correct_partial(mask, x0, y0, b, pred, i, (self.config.gate_min_px / self.config.gate_sigma) ** 2)
            if fix is None or fix.sigma_px > self.config.partial_max_sigma_px:
                continue
            dets[i] = MarkerDetection(fix.u, fix.v, b.area, b.bbox, b.flags)
            statuses[i] = ViewStatus.SEEN
            ev["views_partial_corrected"] += 1

    def _associate(self, blobs: list[MarkerDetection], pred: CameraPrediction,
                   ev: Counter[str]) -> tuple[list[ViewStatus], list[MarkerDetection | None], NDArray[np.float64]]:
        cfg = self.config
        statuses = [ViewStatus.OUTSIDE if not pred.in_view[i] else ViewStatus.HIDDEN for i in range(3)]
        dets: list[MarkerDetection | None] = [None, None, None]
        m2_used = np.zeros(3)
        if not blobs or not pred.in_view.any():
            return statuses, dets, m2_used
        gate_px = self._gate_px(pred)
        buv = np.array([[b.u, b.v] for b in blobs])
        d = buv[None, :, :] - pred.uv[:, None, :]  # (3, M, 2)
        Sinv = np.linalg.inv(pred.cov)
        m2 = np.einsum("imk,ikl,iml->im", d, Sinv, d)
        dist = np.linalg.norm(d, axis=2)
        ok = (m2 <= self._gate2) & (dist <= gate_px[:, None]) & pred.in_view[:, None]
        cost = np.where(ok, m2, _FORBIDDEN)
        rows, cols = linear_sum_assignment(cost)
        taken = set()
        for i, j in zip(rows.tolist(), cols.tolist(), strict=True):
            if cost[i, j] >= _FORBIDDEN:
                continue
            b = blobs[j]
            taken.add(j)
            dets[i] = b
            m2_used[i] = m2[i, j]
            if b.flags & DetectionFlag.IMAGE_BORDER:
                statuses[i] = ViewStatus.PARTIAL
            elif b.flags & DetectionFlag.ROI_BORDER or b.area > cfg.merged_area_ratio * pred.area_hi[i]:
                statuses[i] = ViewStatus.MERGED
            elif b.area < cfg.partial_area_ratio * pred.area_lo[i]:
                statuses[i] = ViewStatus.PARTIAL
            else:
                statuses[i] = ViewStatus.SEEN
        for j in range(len(blobs)):
            if j in taken:
                continue
            near = [i for i in range(3) if ok[i, j] and statuses[i] in (ViewStatus.PARTIAL, ViewStatus.HIDDEN)]
            ev["fragments" if near else "spurious_blobs"] += 1
        return statuses, dets, m2_used

    def _assemble(self, dets: list[list[MarkerDetection | None]], statuses: list[list[ViewStatus]],
                  uv_ideal: NDArray[np.float64],
                  ev: Counter[str]) -> tuple[tuple[MarkerObservation, MarkerObservation, MarkerObservation],
                                             StereoPoints]:
        names = {ViewStatus.SEEN: "views_seen", ViewStatus.HIDDEN: "views_hidden", ViewStatus.PARTIAL: "views_partial",
                 ViewStatus.MERGED: "views_merged", ViewStatus.OUTSIDE: "views_outside"}
        obs = []
        for i in range(3):
            for ci in range(2):
                key = names.get(statuses[ci][i])
                if key:
                    ev[key] += 1
            o = MarkerObservation(MarkerId(i), dets[0][i], dets[1][i], statuses[0][i], statuses[1][i])
            if o.n_views == 1:
                ev["one_camera_only"] += 1
            obs.append(o)
        seen_l = np.array([s is ViewStatus.SEEN for s in statuses[0]])
        seen_r = np.array([s is ViewStatus.SEEN for s in statuses[1]])
        pts = StereoPoints(np.where(seen_l[:, None], uv_ideal[0], 0.0), np.where(seen_r[:, None], uv_ideal[1], 0.0),
                           seen_l, seen_r)
        return (obs[0], obs[1], obs[2]), pts

    # -------------------------------------------------------------------------------- initialisation

    def initialise(self, left: NDArray[np.uint8], right: NDArray[np.uint8]) -> FrameObservations:
        """Detect blobs in both full images, then `initialise_from` them (initialisation mode)."""
        size = self.rig.size
        images = (as_image(left, "left", size), as_image(right, "right", size))
        return self.initialise_from(self.detector.detect(images[0]), self.detector.detect(images[1]))

    def initialise_from(self, left: list[MarkerDetection], right: list[MarkerDetection]) -> FrameObservations:
        """Find the needle-shaped triple of markers among full-image detections (see the module docstring)."""
        ev: Counter[str] = Counter({"full_frame_searches": 1})
        unknown = tuple(MarkerObservation(MarkerId(i), None, None, ViewStatus.UNKNOWN, ViewStatus.UNKNOWN)
                        for i in range(3))
        none_pts = StereoPoints(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(3, bool), np.zeros(3, bool))
        blobs = [[b for b in side if not b.flags & DetectionFlag.IMAGE_BORDER] for side in (left, right)]
        found = self._best_triple(blobs[0], blobs[1])
        if isinstance(found, str):
            ev[found] += 1
            return FrameObservations(unknown, none_pts, None, ev)  # type: ignore[arg-type]
        (li, ri), fit = found
        dets: list[list[MarkerDetection | None]] = [[blobs[0][k] for k in li], [blobs[1][k] for k in ri]]
        ev["spurious_blobs"] += len(blobs[0]) + len(blobs[1]) - 6
        uv_ideal = np.zeros((2, 3, 2))
        for ci, cam in enumerate((self.rig.left, self.rig.right)):
            uv_ideal[ci] = cam.undistort(np.array([[b.u, b.v] for b in dets[ci] if b is not None]))
        statuses = [[ViewStatus.SEEN] * 3, [ViewStatus.SEEN] * 3]
        obs, pts = self._assemble(dets, statuses, uv_ideal, ev)
        return FrameObservations(obs, pts, fit, ev)

    def _best_triple(self, left: list[MarkerDetection],
                     right: list[MarkerDetection]) -> tuple[tuple[list[int], list[int]], NeedlePoseFit] | str:
        """The left/right blob indices (tail, middle, tip) and fit of the best needle triple, or the reason
        why there is none ("init_failures" or "init_ambiguous")."""
        cfg, rig = self.config, self.rig
        if len(left) < 3 or len(right) < 3:
            return "init_failures"
        ul = rig.left.undistort(np.array([[b.u, b.v] for b in left]))
        ur = rig.right.undistort(np.array([[b.u, b.v] for b in right]))
        # All left-right pairs: epipolar distance and blob areas (the same band in both images).
        li, ri = np.meshgrid(np.arange(len(left)), np.arange(len(right)), indexing="ij")
        li, ri = li.ravel(), ri.ravel()
        epi = rig.epipolar_distance(ul[li], ur[ri])
        al = np.array([b.area for b in left], dtype=float)[li]
        ar = np.array([b.area for b in right], dtype=float)[ri]
        keep = (epi <= cfg.epipolar_max_px) & (np.maximum(al, ar) <= cfg.merged_area_ratio * np.minimum(al, ar))
        li, ri, epi = li[keep], ri[keep], epi[keep]
        if li.size < 3:
            return "init_failures"
        order = np.argsort(epi)[:MAX_INIT_PAIRS]
        li, ri = li[order], ri[order]
        try:
            X = triangulate(rig.P_left, rig.P_right, ul[li], ur[ri], F=rig.fundamental)
        except DegenerateGeometry:
            return "init_failures"
        z_r = X @ rig.T_er_ee[2, :3] + rig.T_er_ee[2, 3]
        depth_ok = (X[:, 2] >= cfg.depth_min) & (X[:, 2] <= cfg.depth_max) & (z_r > 0.0)
        li, ri, X = li[depth_ok], ri[depth_ok], X[depth_ok]
        if li.size < 3:
            return "init_failures"
        Sig = triangulation_covariance(rig.P_left, rig.P_right, X, cfg.pixel_sigma)
        combos = np.array(list(itertools.combinations(range(li.size), 3)))
        # A triple must use three different blobs in each image.
        distinct = (li[combos[:, 0]] != li[combos[:, 1]]) & (li[combos[:, 0]] != li[combos[:, 2]]) \
            & (li[combos[:, 1]] != li[combos[:, 2]]) & (ri[combos[:, 0]] != ri[combos[:, 1]]) \
            & (ri[combos[:, 0]] != ri[combos[:, 2]]) & (ri[combos[:, 1]] != ri[combos[:, 2]])
        combos = combos[distinct]
        if combos.shape[0] == 0:
            return "init_failures"
        perms = np.array(list(itertools.permutations(range(3))))  # (6, 3): candidate (tail, middle, tip)
        tri = combos[:, perms]  # (T, 6, 3) indices into the pairs
        chords = self.model.chords
        cost = np.zeros(tri.shape[:2])
        for (u, v), c_model in zip(((0, 1), (1, 2), (0, 2)), chords, strict=True):
            d = X[tri[:, :, u]] - X[tri[:, :, v]]
            n = np.linalg.norm(d, axis=2)
            uvec = d / n[:, :, None]
            S = Sig[tri[:, :, u]] + Sig[tri[:, :, v]]
            var = np.einsum("tpi,tpij,tpj->tp", uvec, S, uvec) + cfg.chord_tolerance**2
            cost += (n - c_model) ** 2 / var
        flat = np.argsort(cost, axis=None)
        c1 = float(cost.flat[flat[0]])
        if c1 > self._chi2_chords:
            return "init_failures"
        # Candidates the chords cannot separate (within ambiguity_ratio of the best) are told apart by
        # the images: each is fitted by reprojection (from its triangulate-then-fit pose and the
        # alternative optima around it), and the best must win by ambiguity_chi2_margin.
        limit = min(self._chi2_chords, cfg.ambiguity_ratio * max(c1, 1.0))
        cands = [np.unravel_index(k, cost.shape) for k in flat[:MAX_AMBIGUOUS] if cost.flat[k] <= limit]
        scored: list[tuple[float, NDArray[np.intp], NeedlePoseFit]] = []
        for idx in cands:
            sel = tri[idx]
            try:
                fit = estimate_pose(X[sel], self.model, threshold=cfg.fit_rms_threshold)
            except DegenerateGeometry:
                continue
            if not fit.consistent:
                continue
            chi = self._reprojection_chi2(ul[li[sel]], ur[ri[sel]], fit.T_ee_needle) if len(cands) > 1 else 0.0
            scored.append((chi, sel, fit))
        if not scored:
            return "init_failures"
        scored.sort(key=lambda s: s[0])
        if len(scored) > 1 and scored[1][0] - scored[0][0] < cfg.ambiguity_chi2_margin:
            return "init_ambiguous"
        _, sel, fit = scored[0]
        return ([int(i) for i in li[sel]], [int(j) for j in ri[sel]]), fit

    def _reprojection_chi2(self, uv_l: NDArray[np.float64], uv_r: NDArray[np.float64],
                           T_fit: NDArray[np.float64]) -> float:
        """Best reprojection chi-square of a candidate triple over the alternative optima of its pose."""
        seen = np.ones(3, dtype=bool)
        best = math.inf
        for T0 in alternative_starts(T_fit, self.config.alternative_tilt):
            try:
                r = refine_pose(self.rig, self.model, T0, uv_l, uv_r, seen, seen, sigma_px=self.config.pixel_sigma,
                                max_iterations=self.config.max_iterations)
            except InvalidInput:
                continue
            best = min(best, r.chi2)
        return best
