"""The flip gate: a candidate pose that reverses the needle against the filter's prediction is not used
unless the evidence for it persists (docs/estimation.md#no-flips).

The filter's rotation ``R = [x y z]`` of the needle frame (docs/frames.md) holds both of the needle's
discrete orientations: ``z`` is the plane normal, whose sign also says which way the arc turns from tail
to tip, and ``x`` points from the centre toward the tail marker, the in-plane tail -> tip direction. A
candidate is a *flip* if either reverses (its dot product with the prediction's is negative: more than
90 deg, half way to the reversed orientation). Neither can happen between two frames of a real needle: a
90 deg turn in one 40 ms frame is ~2200 deg/s, against the ~1 rad/s of a wrist (configs/estimation.yaml,
``angular_accel_psd``). Such a candidate is a wrong optimum of one frame's fit: the tail / tip swap of a
near-symmetric marker triple (the half circle turned 180 deg about its axis of symmetry maps the arc onto
itself with the normal reversed), or a mirror of a steeply tilted needle.

The gate only judges when the prediction knows the orientation: its rotation covariance's largest
3-sigma spread below 90 deg (`PREDICTION_SIGMAS`). After a long coast or a LOST spell it does not, and a
re-initialisation is then taken as it comes.

A flip that persists for ``persistence_frames`` frames in a row (``filter.flip_persistence_frames``) is
believed: the pipeline re-initialises on it (the prediction was the wrong one). A frame whose candidate
agrees with the prediction ends the run; a frame with no candidate (no measurement) neither counts nor
ends it.
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

# The prediction judges a reversal only when 3 sigma of its rotation spread, about the worst axis, stays
# below the 90 deg that defines one: then a flipped candidate lies outside 99.7 % of the prediction.
PREDICTION_SIGMAS = 3.0
_QUARTER_TURN = 0.5 * math.pi


class FlipVerdict(StrEnum):
    """What the gate says about one candidate pose."""

    SAME = "same"  # not a reversal (or the prediction cannot tell): use it
    GATED = "gated"  # a reversal, not yet persistent: do not use it
    ACCEPTED = "accepted"  # a reversal seen in `persistence_frames` frames in a row: re-initialise on it


def reversal(R_pred: NDArray[np.float64], R_cand: NDArray[np.float64]) -> str | None:
    """``"normal"`` if the candidate's plane normal (needle z) points away from the prediction's,
    ``"direction"`` if its tail -> tip direction (needle x) does, else None."""
    if float(R_pred[:, 2] @ R_cand[:, 2]) < 0.0:
        return "normal"
    if float(R_pred[:, 0] @ R_cand[:, 0]) < 0.0:
        return "direction"
    return None


def orientation_known(rotation_cov: NDArray[np.float64]) -> bool:
    """True if the prediction's rotation covariance (3x3 [rad^2]) is tight enough to call a reversal
    (`PREDICTION_SIGMAS` sigma of its largest axis below 90 deg)."""
    lam = float(np.linalg.eigvalsh(0.5 * (rotation_cov + rotation_cov.T))[-1])
    return PREDICTION_SIGMAS * math.sqrt(max(lam, 0.0)) < _QUARTER_TURN


class FlipGate:
    """Counts consecutive frames of reversal evidence and says when to believe it.

    Disabled (``enabled=False``, today's behaviour) it says SAME to everything.
    """

    def __init__(self, enabled: bool, persistence_frames: int) -> None:
        self.enabled = enabled
        self.persistence_frames = persistence_frames
        self.run = 0  # consecutive frames whose candidate was a reversal

    def reset(self) -> None:
        self.run = 0

    def check(self, T_pred: NDArray[np.float64], rotation_cov: NDArray[np.float64],
              T_cand: NDArray[np.float64]) -> FlipVerdict:
        """The verdict on `T_cand` (4x4) against the prediction `T_pred` (4x4) with its 3x3 rotation
        covariance [rad^2]; call once per frame and candidate."""
        if not self.enabled:
            return FlipVerdict.SAME
        if reversal(T_pred[:3, :3], T_cand[:3, :3]) is None or not orientation_known(rotation_cov):
            self.run = 0
            return FlipVerdict.SAME
        self.run += 1
        if self.run >= self.persistence_frames:
            self.run = 0
            return FlipVerdict.ACCEPTED
        return FlipVerdict.GATED
