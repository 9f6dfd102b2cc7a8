"""The tool's orange bands in a stereo pair: search around their predicted pixels, associate, count.

The lumped-error filter (`estimation.lumped_error.LumpedErrorFilter.predict_features`) predicts where each
of the n tool features should appear (`ToolFeaturePrediction`, ideal pixels, with an association gate
from its covariance). `ToolFeatureDetector.detect` then searches only windows around those pixels with the
needle's own blob detector (`estimation.markers.MarkerDetector`, configured by ``tool.detector``: another
colour), undistorts the blob centroids to ideal pixels (as `estimation.tracking` does for the needle) and
associates features and blobs inside the features' gates, per camera, by the jointly nearest assignment
(least total squared distance, one blob per feature; a wide gate after start-up may hold two bands):

- SEEN: that blob is used (a feature seen in one camera only is kept: two image coordinates still
  constrain the correction; counted ``one_camera_only``);
- HIDDEN: no blob in the gate (the band is covered by the needle or the grasper, or missed);
- MERGED: a feature left without a blob has another feature's blob in its gate (the two bands may have
  fused into it: both MERGED), or the blob is larger than ``merged_area_ratio`` x the band's predicted area
  (fused with an orange object), or it runs out of its search window; not used;
- PARTIAL: smaller than ``partial_area_ratio`` x the predicted area (partly covered: its centroid is
  biased), or cut by the image border; not used;
- OUTSIDE: predicted outside the image, or the band faces the camera with no surface.

Blobs in the windows that no feature takes are counted ``spurious_blobs`` (a second orange object, a
fragment of a covered band): never used. Every case is a named count (`ToolFeatureCounters`).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from estimation.camera import StereoRig
from estimation.checks import as_array, as_image
from estimation.config import ToolConfig
from estimation.errors import InvalidInput
from estimation.markers import MarkerDetector, Roi, merge_rois
from estimation.state import DetectionFlag, MarkerDetection, ViewStatus

# Cost of a forbidden (out-of-gate) assignment; any in-gate squared distance is far below it.
_FORBIDDEN = 1e12

_EVENT_OF = {ViewStatus.SEEN: "views_seen", ViewStatus.HIDDEN: "views_hidden", ViewStatus.PARTIAL: "views_partial",
             ViewStatus.MERGED: "views_merged", ViewStatus.OUTSIDE: "views_outside"}


@dataclass(frozen=True, eq=False)
class ToolFeaturePrediction:
    """Where each of n features should appear in each camera (index 0 = left, 1 = right).

    Attributes:
        uv: (2, n, 2) predicted centroids, ideal (undistorted) pixels [px].
        gate_px: (2, n) association radius around them [px].
        extent_px: (2, n) half-extent of the band's blob, for the search window [px] (0: a point).
        area_px: (2, n) predicted blob area [px^2]; NaN = unknown (no area tests).
        in_view: (2, n) bool: predicted inside the image with some surface facing the camera.
    """

    uv: NDArray[np.float64]
    gate_px: NDArray[np.float64]
    extent_px: NDArray[np.float64]
    area_px: NDArray[np.float64]
    in_view: NDArray[np.bool_]

    def __post_init__(self) -> None:
        uv = np.asarray(self.uv, dtype=np.float64)
        if uv.ndim != 3 or uv.shape[0] != 2 or uv.shape[2] != 2 or uv.shape[1] < 1:
            raise InvalidInput(f"uv must have shape (2, n, 2) with n >= 1, got {uv.shape}")
        n = uv.shape[1]
        for name in ("uv", "gate_px", "extent_px", "area_px", "in_view"):
            shape = (2, n, 2) if name == "uv" else (2, n)
            raw = np.asarray(getattr(self, name))
            if name == "in_view":
                a = np.array(raw, dtype=bool)
                if a.shape != shape:
                    raise InvalidInput(f"in_view must have shape {shape}, got {a.shape}")
            elif name == "area_px":
                a = np.array(raw, dtype=np.float64)
                if a.shape != shape or np.any(np.isinf(a)) or np.any(a[np.isfinite(a)] < 0.0):
                    raise InvalidInput(f"area_px must be a {shape} array of areas >= 0 [px^2] or NaN (unknown)")
            else:
                a = as_array(raw, shape, name).copy()
                if name != "uv" and np.any(a < 0.0):
                    raise InvalidInput(f"{name} must be >= 0 [px], got min {a.min():.6g}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n(self) -> int:
        return int(self.uv.shape[1])


@dataclass(frozen=True, eq=False)
class ToolFeatureObservations:
    """What the stereo pair showed of the n features in one frame.

    Attributes:
        uv: (2, n, 2) used centroids, ideal pixels [px]; rows not SEEN hold zeros.
        seen: (2, n) bool: which rows are measurements (status SEEN).
        statuses: per camera, per feature, see `ViewStatus`.
        events: counts of this frame's cases (keys of `ToolFeatureCounters`).
    """

    uv: NDArray[np.float64]
    seen: NDArray[np.bool_]
    statuses: tuple[tuple[ViewStatus, ...], tuple[ViewStatus, ...]]
    events: dict[str, int]

    def __post_init__(self) -> None:
        seen = np.array(self.seen, dtype=bool)
        if seen.ndim != 2 or seen.shape[0] != 2 or seen.shape[1] < 1:
            raise InvalidInput(f"seen must have shape (2, n) with n >= 1, got {seen.shape}")
        uv = as_array(self.uv, (2, seen.shape[1], 2), "uv").copy()
        uv[~seen] = 0.0
        if len(self.statuses) != 2 or any(len(s) != seen.shape[1] for s in self.statuses):
            raise InvalidInput(f"statuses must hold 2 cameras x {seen.shape[1]} features")
        for a in (uv, seen):
            a.setflags(write=False)
        object.__setattr__(self, "uv", uv)
        object.__setattr__(self, "seen", seen)
        object.__setattr__(self, "events", dict(self.events))

    @classmethod
    def from_pixels(cls, uv_left: ArrayLike, uv_right: ArrayLike, seen_left: ArrayLike | None = None,
                    seen_right: ArrayLike | None = None) -> ToolFeatureObservations:
        """Observations from ideal pixels (n, 2) per camera (e.g. another detector's, or a test's); features
        not seen (``seen_*`` False; default all seen) are HIDDEN."""
        ul = as_array(uv_left, (None, 2), "uv_left")
        ur = as_array(uv_right, (ul.shape[0], 2), "uv_right")
        n = ul.shape[0]
        seen = np.stack([np.ones(n, bool) if s is None else np.asarray(s, dtype=bool).reshape(n)
                         for s in (seen_left, seen_right)])
        statuses = tuple(tuple(ViewStatus.SEEN if s else ViewStatus.HIDDEN for s in row) for row in seen)
        return cls(np.stack([ul, ur]), seen, statuses, {})  # type: ignore[arg-type]

    @property
    def n(self) -> int:
        return int(self.seen.shape[1])

    @property
    def n_views(self) -> int:
        return int(self.seen.sum())


@dataclass(frozen=True)
class ToolFeatureCounters:
    """Running counts of every case the tool-feature detector handled, since it was created."""

    frames: int = 0
    views_seen: int = 0  # feature views (feature x camera) associated and used
    views_hidden: int = 0  # no blob in the gate: covered (needle, grasper) or missed
    views_partial: int = 0  # blob too small (partly covered) or cut by the image border: not used
    views_merged: int = 0  # blob shared by two features, too large, or running out of its window: not used
    views_outside: int = 0  # predicted outside the image, or showing no surface
    one_camera_only: int = 0  # features seen in exactly one camera (used as 2-D constraints)
    spurious_blobs: int = 0  # orange blobs in the windows that no feature took

    def add(self, events: dict[str, int]) -> ToolFeatureCounters:
        """These counts plus one frame's `events`."""
        return dataclasses.replace(self, **{k: getattr(self, k) + int(v) for k, v in events.items()})

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class ToolFeatureDetector:
    """Finds the tool's bands near their predicted pixels in stereo pairs (see the module docstring)."""

    def __init__(self, rig: StereoRig, config: ToolConfig) -> None:
        self.rig = rig
        self.config = config
        self.detector = MarkerDetector(config.detector)
        self.counters = ToolFeatureCounters()

    def detect(self, left: NDArray[np.uint8], right: NDArray[np.uint8],
               prediction: ToolFeaturePrediction) -> ToolFeatureObservations:
        """Search windows around the predicted features in both images, then `associate` (counted)."""
        size = self.rig.size
        images = (as_image(left, "left", size), as_image(right, "right", size))
        blobs = [self.detector.detect(images[ci], self.search_windows(prediction, ci)) for ci in range(2)]
        return self.associate(blobs[0], blobs[1], prediction)

    def search_windows(self, prediction: ToolFeaturePrediction, camera: int) -> list[Roi]:
        """Non-overlapping windows (x0, y0, x1, y1) [px] of the captured image of `camera` (0 left, 1 right)
        around its predicted features: gate + the band's half-extent + ``window_margin_px``."""
        cam = (self.rig.left, self.rig.right)[camera]
        idx = np.flatnonzero(prediction.in_view[camera])
        if idx.size == 0:
            return []
        uv = cam.distort_normalised(cam.normalised(prediction.uv[camera, idx]))  # ideal -> captured pixels
        half = prediction.gate_px[camera, idx] + prediction.extent_px[camera, idx] + self.config.window_margin_px
        rois = [(math.floor(u - h), math.floor(v - h), math.ceil(u + h) + 1, math.ceil(v + h) + 1)
                for (u, v), h in zip(uv.tolist(), half.tolist(), strict=True)]
        return merge_rois(rois)

    def associate(self, left: list[MarkerDetection], right: list[MarkerDetection],
                  prediction: ToolFeaturePrediction) -> ToolFeatureObservations:
        """Assign blobs (captured-image pixels, e.g. from `detect`'s windows) to the predicted features."""
        n = prediction.n
        ev: Counter[str] = Counter({"frames": 1})
        uv = np.zeros((2, n, 2))
        statuses: list[tuple[ViewStatus, ...]] = []
        for ci, blobs in enumerate((left, right)):
            st, uv[ci] = self._associate_camera(ci, blobs, prediction, ev)
            statuses.append(st)
        seen = np.array([[s is ViewStatus.SEEN for s in row] for row in statuses])
        for row in statuses:
            for s in row:
                key = _EVENT_OF.get(s)
                if key:
                    ev[key] += 1
        ev["one_camera_only"] += int(np.sum(seen.sum(axis=0) == 1))
        events = {k: v for k, v in ev.items() if v}
        self.counters = self.counters.add(events)
        return ToolFeatureObservations(uv, seen, (statuses[0], statuses[1]), events)

    def _associate_camera(self, ci: int, blobs: list[MarkerDetection], pred: ToolFeaturePrediction,
                          ev: Counter[str]) -> tuple[tuple[ViewStatus, ...], NDArray[np.float64]]:
        cfg = self.config
        n = pred.n
        in_view = pred.in_view[ci]
        status = [ViewStatus.HIDDEN if in_view[i] else ViewStatus.OUTSIDE for i in range(n)]
        uv = np.zeros((n, 2))
        if not blobs:
            return tuple(status), uv
        cam = (self.rig.left, self.rig.right)[ci]
        buv = cam.undistort(np.array([[b.u, b.v] for b in blobs]))
        dist = np.linalg.norm(buv[None, :, :] - pred.uv[ci][:, None, :], axis=2)  # (n, M) [px]
        ok = (dist <= pred.gate_px[ci][:, None]) & in_view[:, None]
        cost = np.where(ok, dist**2, _FORBIDDEN)
        owner = np.full(n, -1)
        for i, j in zip(*linear_sum_assignment(cost), strict=True):
            if ok[i, j]:
                owner[i] = j
        taken = set(owner[owner >= 0].tolist())
        # A feature left without a blob whose gate holds another feature's blob: the two bands may have fused
        # into that blob (its centroid lies between them), so neither is used.
        shared = {j for i in range(n) if owner[i] < 0 for j in np.flatnonzero(ok[i]).tolist() if j in taken}
        for i in range(n):
            j = int(owner[i])
            if j < 0:
                if any(j2 in shared for j2 in np.flatnonzero(ok[i]).tolist()):
                    status[i] = ViewStatus.MERGED
                continue
            b, area = blobs[j], pred.area_px[ci, i]
            if j in shared or b.flags & DetectionFlag.ROI_BORDER or (np.isfinite(area) and b.area >
                                                                     cfg.merged_area_ratio * area):
                status[i] = ViewStatus.MERGED
            elif b.flags & DetectionFlag.IMAGE_BORDER or (np.isfinite(area) and b.area < cfg.partial_area_ratio * area):
                status[i] = ViewStatus.PARTIAL
            else:
                status[i] = ViewStatus.SEEN
                uv[i] = buv[j]
        ev["spurious_blobs"] += len(blobs) - len(taken)
        return tuple(status), uv
