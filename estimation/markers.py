"""Green-marker detection: HSV segmentation, connected components, sub-pixel centroids and flags.

One call handles the full image (start-up, after LOST) or a set of search windows around the filter's
predictions (tracking), so that the per-frame cost scales with the windows, not the image. A centroid is
the intensity-weighted mean of the blob's pixel centres, weighted by each pixel's "greenness" (its
saturation above the threshold): edge pixels that the marker only partly covers then count in proportion
instead of all-or-nothing, which removes most of the quantisation of a binary centroid.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from estimation.checks import as_image
from estimation.config import DetectorConfig
from estimation.errors import InvalidInput
from estimation.state import DetectionFlag, MarkerDetection

Roi = tuple[int, int, int, int]  # (x0, y0, x1, y1) [px], half-open: columns x0..x1-1, rows y0..y1-1


class MarkerDetector:
    """Finds green blobs in an image (BGR or RGB uint8, as configured)."""

    def __init__(self, config: DetectorConfig) -> None:
        self.config = config
        self._code = cv2.COLOR_BGR2HSV if config.colour_order == "bgr" else cv2.COLOR_RGB2HSV
        self._lo = np.array([config.hue_min, config.saturation_min, config.value_min], dtype=np.uint8)
        self._hi = np.array([config.hue_max, 255, 255], dtype=np.uint8)

    @property
    def code(self) -> int:
        """The OpenCV colour conversion to HSV of the configured channel order."""
        return self._code

    @property
    def lo(self) -> NDArray[np.uint8]:
        """Lower HSV bound of the green mask."""
        return self._lo

    @property
    def hi(self) -> NDArray[np.uint8]:
        """Upper HSV bound of the green mask."""
        return self._hi

    def detect(self, image: NDArray[np.uint8], rois: list[Roi] | None = None, *,
               max_count: int | None = None) -> list[MarkerDetection]:
        """Green blobs of at least ``min_area_px``, largest first.

        Args:
            image: (H, W, 3) uint8 image.
            rois: search windows (x0, y0, x1, y1) [px], clipped to the image; None = the whole image.
                Windows should not overlap (see `merge_rois`), or a blob in two windows is found twice.
            max_count: keep at most this many blobs (default: the config's ``max_candidates`` when
                searching the whole image, all of them in windows).
        """
        img = as_image(image, "image")
        h, w = img.shape[:2]
        if rois is None:
            out = self._detect_window(img, 0, 0, w, h, w, h)
            limit = self.config.max_candidates if max_count is None else max_count
        else:
            out = []
            for roi in rois:
                if len(roi) != 4:
                    raise InvalidInput(f"roi must be (x0, y0, x1, y1), got {roi!r}")
                x0, y0 = max(0, int(roi[0])), max(0, int(roi[1]))
                x1, y1 = min(w, int(roi[2])), min(h, int(roi[3]))
                if x1 - x0 >= 1 and y1 - y0 >= 1:
                    out.extend(self._detect_window(img, x0, y0, x1, y1, w, h))
            limit = len(out) if max_count is None else max_count
        out.sort(key=lambda d: -d.area)
        return out[:limit]

    def _detect_window(self, img: NDArray[np.uint8], x0: int, y0: int, x1: int, y1: int, w: int,
                       h: int) -> list[MarkerDetection]:
        hsv = cv2.cvtColor(img[y0:y1, x0:x1], self._code)
        mask = cv2.inRange(hsv, self._lo, self._hi)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
        if n <= 1:
            return []
        keep = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= self.config.min_area_px) + 1
        if keep.size == 0:
            return []
        sat = hsv[:, :, 1]
        s_min = float(self.config.saturation_min)
        out = []
        for k in keep.tolist():
            bx, by, bw, bh, area = (int(v) for v in stats[k])
            lab = labels[by : by + bh, bx : bx + bw] == k
            # Weight = saturation above the threshold, + 1 so that every blob pixel counts.
            wgt = np.where(lab, sat[by : by + bh, bx : bx + bw].astype(np.float64) - (s_min - 1.0), 0.0)
            tot = float(wgt.sum())
            cu = float(wgt.sum(axis=0) @ np.arange(bw)) / tot + bx + x0
            cv = float(wgt.sum(axis=1) @ np.arange(bh)) / tot + by + y0
            flags = DetectionFlag.NONE
            gx0, gy0, gx1, gy1 = bx + x0, by + y0, bx + x0 + bw, by + y0 + bh
            if gx0 == 0 or gy0 == 0 or gx1 == w or gy1 == h:
                flags |= DetectionFlag.IMAGE_BORDER
            elif (bx == 0 and x0 > 0) or (by == 0 and y0 > 0) or (gx1 == x1 and x1 < w) or (gy1 == y1 and y1 < h):
                flags |= DetectionFlag.ROI_BORDER
            out.append(MarkerDetection(cu, cv, area, (gx0, gy0, bw, bh), flags))
        return out


def merge_rois(rois: list[Roi]) -> list[Roi]:
    """Merge overlapping windows into their bounding windows until none overlap (at most a few windows)."""
    boxes = [tuple(int(v) for v in r) for r in rois]
    merged = True
    while merged and len(boxes) > 1:
        merged = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                if a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]:
                    boxes[i] = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                    del boxes[j]
                    merged = True
                    break
            if merged:
                break
    return boxes  # type: ignore[return-value]
