"""Blown-out and dark images: detected before any search, so that such a frame is not measured at all.

A blown-out image turns the green bands white (saturation lost: no blob, or a clipped one whose centroid
follows the clipping, not the band) and the steel wire into the clipped background; a dark one leaves no
pixel above the detector's value threshold. Either way the frame says nothing reliable about the needle,
so the pipeline skips its search and the filter coasts on its prediction (``frames_overexposed`` /
``frames_underexposed``; docs/estimation.md, "Bad input and faults"). The test reads every
`ExposureConfig.stride_px`-th pixel of each image's max channel (~0.1 ms at 640x480, stride 4).
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from estimation.config import ExposureConfig


class Exposure(StrEnum):
    OK = "ok"
    OVEREXPOSED = "overexposed"
    UNDEREXPOSED = "underexposed"


def exposure(image: NDArray[np.uint8], config: ExposureConfig, value_min: int) -> Exposure:
    """The exposure verdict of one (H, W, 3) uint8 image (already checked by `checks.as_image`)."""
    s = config.stride_px
    v = image[::s, ::s].max(axis=2)
    if float(np.count_nonzero(v >= config.clipped_level)) > config.overexposed_fraction * v.size:
        return Exposure.OVEREXPOSED
    if float(np.percentile(v, config.dark_percentile)) < value_min:
        return Exposure.UNDEREXPOSED
    return Exposure.OK


def stereo_exposure(left: NDArray[np.uint8], right: NDArray[np.uint8], config: ExposureConfig,
                    value_min: int) -> Exposure:
    """The worse of the two images' verdicts (blown out first: it also corrupts what it does not hide)."""
    a, b = exposure(left, config, value_min), exposure(right, config, value_min)
    if Exposure.OVEREXPOSED in (a, b):
        return Exposure.OVEREXPOSED
    if Exposure.UNDEREXPOSED in (a, b):
        return Exposure.UNDEREXPOSED
    return Exposure.OK
