"""The centroid of a partly covered marker band, from its visible part and the model's footprint.

A band under a jaw shows only part of its length: its blob centroid lies half the covered length off the
band's centre, toward the visible end, so the tracker drops such a blob (PARTIAL). But a tool covers a
band from one side: the visible pixels still end where the band ends on the uncovered side. Along the
band's projected centre line (direction ``d``, the predicted end points) the visible extent is
``[s_lo, s_hi]``; of the two hypotheses "the end at s_hi is a true end" (centre ``s_hi - L/2``) and "the
end at s_lo is" (centre ``s_lo + L/2``), with ``L`` the predicted projected band length, the true end is
the one that lies where the prediction puts an end (within `END_GATE_SIGMA` of the innovation's sigma
along ``d``), and the other end must lie clearly inside the band (`END_SEPARATION_SIGMA`): otherwise the
correction is not determined and the band stays dropped. Across the band nothing is covered: the
across-coordinate is the blob's own weighted mean.

The corrected centre's sigma along ``d``: the end's edge noise (`EDGE_SIGMA_PX`) and half the length's
uncertainty (the predicted length range over the orientation uncertainty, taken as +- 2 sigma: see
`prediction.ORIENTATION_SIGMAS`); the correction is used only when that sigma is at most
``tracker.partial_max_sigma_px`` (the fit weights every centroid with one isotropic sigma).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from estimation.prediction import ORIENTATION_SIGMAS, CameraPrediction
from estimation.state import MarkerDetection

# The visible end's position along the band from a binary mask: quantisation (+-0.5 px uniform: 0.29 px)
# and the anti-aliased edge (~0.3 px): 0.5 px.
EDGE_SIGMA_PX = 0.5
# The band's end lies this far inside the extreme mask pixel centre along the band: the mask keeps
# anti-aliased edge pixels down to ~half coverage (detector.saturation_min), each end's pixel centres
# then reach 0.4-1.1 px (mean ~0.6) beyond the true end (12 unoccluded bands of `estimation.synthetic`
# at 100-150 mm; docs/estimation.md, "Partly covered markers").
END_INSET_PX = 0.6
# The uncovered end must lie within 3 sigma of its predicted place ...
END_GATE_SIGMA = 3.0
# ... and the covered (cut) end at least 3 sigma inside the other predicted end (else which end is the
# true one is not determined, or the band is not cut along its length).
END_SEPARATION_SIGMA = 3.0


@dataclass(frozen=True)
class PartialCorrection:
    """A corrected centroid [raw px] and its sigma along the band [px]."""

    u: float
    v: float
    sigma_px: float


def correct_partial(mask: NDArray[np.bool_], x0: int, y0: int, det: MarkerDetection, pred: CameraPrediction,
                    marker: int, gate_floor_px2: float = 0.0) -> PartialCorrection | None:
    """The centre of marker `marker`'s band from its partly covered blob `det`, or None if not determined.

    Args:
        mask: the green mask (bool) of the window whose top-left pixel is (x0, y0) [raw px], holding the blob.
        det: the blob (its bbox picks its pixels from `mask`).
        pred: the camera's prediction; needs ``ends`` and ``length_range``.
        gate_floor_px2: the floor the tracker adds to the innovation covariance so that its gates never
            shrink below ``gate_min_px`` [px^2]: taken out again here, where it would only widen the gate.
    """
    if pred.ends is None or pred.length_range is None:
        return None
    e0, e1 = pred.ends[marker]
    L = float(np.linalg.norm(e1 - e0))
    if L < 2.0:  # seen end-on: no length to fit
        return None
    d = (e1 - e0) / L
    nrm = np.array([-d[1], d[0]])
    centre = 0.5 * (e0 + e1)
    bx, by, bw, bh = det.bbox
    sub = mask[by - y0: by - y0 + bh, bx - x0: bx - x0 + bw]
    ys, xs = np.nonzero(sub)
    if xs.size == 0:
        return None
    p = np.stack([xs + bx, ys + by], axis=1).astype(np.float64) - centre
    s = p @ d
    s_lo, s_hi = float(s.min()) + END_INSET_PX, float(s.max()) - END_INSET_PX
    sig_pred = math.sqrt(max(float(d @ pred.cov[marker] @ d) - gate_floor_px2, 0.0))
    gate = END_GATE_SIGMA * math.hypot(sig_pred, EDGE_SIGMA_PX)
    sep = END_SEPARATION_SIGMA * math.hypot(sig_pred, EDGE_SIGMA_PX)
    hi_is_end = abs(s_hi - 0.5 * L) <= gate and s_lo + 0.5 * L >= sep
    lo_is_end = abs(s_lo + 0.5 * L) <= gate and 0.5 * L - s_hi >= sep
    if hi_is_end == lo_is_end:  # neither (not cut along its length) or both (not determined)
        return None
    l_lo, l_hi = pred.length_range[marker]
    sigma_len = 0.5 * float(l_hi - l_lo) / ORIENTATION_SIGMAS
    sigma = math.hypot(EDGE_SIGMA_PX, 0.5 * sigma_len)
    c_s = s_hi - 0.5 * L if hi_is_end else s_lo + 0.5 * L
    c_n = float(np.mean(p @ nrm))
    uv = centre + c_s * d + c_n * nrm
    return PartialCorrection(float(uv[0]), float(uv[1]), sigma)


def green_mask(detector_hsv: tuple[int, NDArray[np.uint8], NDArray[np.uint8]], image: NDArray[np.uint8],
               roi: tuple[int, int, int, int]) -> NDArray[np.bool_]:
    """The detector's green mask of `image` in the window (x0, y0, x1, y1) (already clipped)."""
    code, lo, hi = detector_hsv
    x0, y0, x1, y1 = roi
    return cv2.inRange(cv2.cvtColor(image[y0:y1, x0:x1], code), lo, hi) > 0
