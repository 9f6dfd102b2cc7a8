"""The value objects the lumped-error filter hands out: `ToolCorrection`, its status and its counters.

``T_corr`` maps where nominal FK (through the calibration ``T_rc_ee``) puts a tool point in the left
camera frame ``ee`` to where the cameras see it: ``p_true_ee = T_corr @ p_nominal_ee`` (issue 15;
docs/estimation.md, "Tool feedback: the lumped-error filter"). The corrected calibration is
``T_rc_ee_corrected = T_rc_ee @ inv(T_corr)``: a point seen in ``ee`` then maps to the ``rc`` point whose
nominal FK puts the real tool on it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimation.checks import as_array, as_transform, frozen_copy
from planner import frames


class ToolCorrectionStatus(StrEnum):
    """INITIAL: no feature used yet (``T_corr`` = identity, the initial covariance, growing). UPDATED: this
    frame's features moved the correction. COASTING: none this frame (none seen, all gated): the correction
    is kept, its covariance grows. LOST: no accepted update for ``tool.lost_timeout``: the covariance was
    widened by the initial one. IMPLAUSIBLE: this frame's update would have put the correction beyond the
    plausibility bound: refused, the correction unchanged (the task holds; `ToolCorrection.reason` says why)."""

    INITIAL = "initial"
    UPDATED = "updated"
    COASTING = "coasting"
    LOST = "lost"
    IMPLAUSIBLE = "implausible"


@dataclass(frozen=True)
class ToolCounters:
    """Running counts of every case the lumped-error filter handled, since it was created."""

    frames: int = 0  # update / coast calls
    updates: int = 0  # frames whose features moved the correction
    features_used: int = 0  # features that entered an update ...
    views_used: int = 0  # ... and their camera views
    features_one_camera: int = 0  # used features seen in one camera only (2-D constraints)
    features_gated: int = 0  # seen features refused by the per-feature Mahalanobis gate (or behind a camera)
    steps_limited: int = 0  # updates scaled down to max_step_m / max_step_rad
    implausible_refusals: int = 0  # updates refused: the correction would pass the plausibility bound
    coasting_frames: int = 0  # frames without an accepted update (nothing seen, all gated, or refused)
    lost_events: int = 0  # transitions into LOST

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True, eq=False)
class ToolCorrection:
    """The lumped-error estimate after one frame.

    Attributes:
        time: the time [s] it refers to (the frame's capture time).
        T_corr: 4x4 correction in ``ee`` (see the module docstring), read-only.
        covariance: 6x6 covariance of the error ``[dd (3) [m], dphi (3) [rad]]`` about `pivot_ee`, in ``ee``
            axes (`estimation.lumped_error`: ``T_true = P(d) o T_corr``), read-only.
        pivot_ee: (3,) the point the error is expressed at: the centroid of the corrected features [m].
        status: see `ToolCorrectionStatus`.
        features_used, views_used, features_gated: this frame's (0 unless it had features).
        step_scale: the factor this frame's step was scaled by (1: within max_step; 0: no step).
        iterations: iterated-update iterations this frame.
        nis: normalised innovation squared of the used features at the prior (0 without update).
        reason: why the status is COASTING / LOST / IMPLAUSIBLE (empty otherwise).
        counters: the filter's running counts after this frame.
    """

    time: float
    T_corr: NDArray[np.float64]
    covariance: NDArray[np.float64]
    pivot_ee: NDArray[np.float64]
    status: ToolCorrectionStatus
    features_used: int
    views_used: int
    features_gated: int
    step_scale: float
    iterations: int
    nis: float
    reason: str
    counters: ToolCounters

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_corr", frozen_copy(as_transform(self.T_corr, "T_corr")))
        object.__setattr__(self, "covariance", frozen_copy(as_array(self.covariance, (6, 6), "covariance")))
        object.__setattr__(self, "pivot_ee", frozen_copy(as_array(self.pivot_ee, (3,), "pivot_ee")))

    def T_rc_ee_corrected(self, T_rc_ee: ArrayLike) -> NDArray[np.float64]:
        """The corrected calibration ``T_rc_ee @ inv(T_corr)``."""
        return as_transform(T_rc_ee, "T_rc_ee") @ frames.inverse(self.T_corr)

    def displacement_at(self, p_ee: ArrayLike) -> NDArray[np.float64]:
        """How far the correction moves nominal points `p_ee` ((3,) or (N, 3) [m]): ``T_corr p - p`` [m]."""
        p = as_array(p_ee, (None, 3) if np.ndim(p_ee) == 2 else (3,), "p_ee")
        return frames.apply(self.T_corr, p) - p

    @property
    def rotation_rad(self) -> float:
        """The correction's rotation angle [rad]."""
        return frames.rotation_angle(self.T_corr[:3, :3])

    @property
    def position_std_m(self) -> float:
        """1-sigma position uncertainty at the pivot along its worst direction [m]."""
        return float(np.sqrt(np.linalg.eigvalsh(self.covariance[:3, :3])[-1]))

    @property
    def rotation_std_rad(self) -> float:
        """1-sigma rotation uncertainty about its worst axis [rad]."""
        return float(np.sqrt(np.linalg.eigvalsh(self.covariance[3:, 3:])[-1]))
