"""One frame's needle-pose measurement from the associated marker centroids, checked for consistency.

The pose comes from `reprojection.refine_pose`, started from a given pose (the filter's prediction while
tracking, where it serves as the frame's consistency check; at initialisation the triangulate-then-fit
pose and its alternatives, where it is the filter's first measurement). Its reprojection chi-square is
then tested against the chi-square quantile of `consistency_probability` with ``2 n - 6`` degrees of freedom: a failing
measurement has a wrong point in it (a spurious blob inside a gate, a marker partly hidden in a way the
area test missed). Then each used view is left out in turn and the best-fitting subset is kept if it
passes, up to `max_consistency_drops` views; otherwise the frame gives no measurement.

`mirror_pose` and `alternative_starts` reach the other local optima of a needle facing the camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from estimation.camera import StereoRig
from estimation.config import TrackerConfig
from estimation.errors import InvalidInput
from estimation.needle import NeedleModel
from estimation.reprojection import RefinedPose, refine_pose
from estimation.state import PoseMeasurement, StereoPoints
from planner import frames

# A leave-one-out subset needs >= 4 image points: 3 to fix the 6 DoF, one more for a testable chi-square.
_MIN_POINTS_AFTER_DROP = 4


def mirror_pose(T_ee_needle: NDArray[np.float64], viewpoint: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """The needle pose mirrored through the plane perpendicular to the line of sight at its centre.

    Under (weak) perspective a planar figure and its mirror image about that plane project to nearly the
    same image (the Necker reversal of a tilted circle): the plane's tilt toward or away from the camera
    is only told apart by perspective and stereo, which are weak for a needle facing the camera. The
    mirrored rotation is ``(I - 2 l l^T) R diag(1, 1, -1)`` (proper: two reflections), about the same
    centre, with ``l`` the unit line of sight from `viewpoint` (default: the left camera centre).
    """
    c = T_ee_needle[:3, 3]
    o = np.zeros(3) if viewpoint is None else viewpoint
    los = c - o
    n = float(np.linalg.norm(los))
    if n == 0.0:
        raise InvalidInput("the needle centre coincides with the viewpoint: no line of sight")
    los = los / n
    R = (np.eye(3) - 2.0 * np.outer(los, los)) @ T_ee_needle[:3, :3] @ np.diag([1.0, 1.0, -1.0])
    return frames.transform(R, c)


def alternative_starts(T_ee_needle: NDArray[np.float64], tilt: float) -> list[NDArray[np.float64]]:
    """Starting poses that reach the other local optima of a needle facing the camera.

    The reprojection error of a needle seen nearly face-on has a flat, often two-bottomed valley along
    the plane's tilt (one frame tells the tilt's size from the foreshortening better than its sign).
    Besides the pose itself, start from its `mirror_pose` and from the pose tilted by +/- `tilt` [rad]
    about each of the needle's in-plane axes (through its centre).
    """
    R, c = T_ee_needle[:3, :3], T_ee_needle[:3, 3]
    out = [T_ee_needle, mirror_pose(T_ee_needle)]
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            w = np.zeros(3)
            w[axis] = sign * tilt
            out.append(frames.transform(R @ frames.so3_exp(w), c))
    return out


@dataclass(frozen=True, eq=False)
class MeasureResult:
    """Outcome of `PoseMeasurer.measure`.

    Attributes:
        measurement: the pose measurement, or None (`reason` says why).
        refined: the final refinement (None if the points were too few).
        points: the points actually used (after leave-one-out).
        dropped: the views left out, as (camera 0 = left / 1 = right, marker index).
        failed_consistency: the first fit failed the chi-square test (leave-one-out was tried).
        reason: "ok", "too_few_points", "undetermined" or "inconsistent".
    """

    measurement: PoseMeasurement | None
    refined: RefinedPose | None
    points: StereoPoints
    dropped: tuple[tuple[int, int], ...]
    failed_consistency: bool
    reason: str


class PoseMeasurer:
    """Turns associated centroids into a checked pose measurement (see the module docstring)."""

    def __init__(self, rig: StereoRig, model: NeedleModel, config: TrackerConfig) -> None:
        self.rig = rig
        self.model = model
        self.config = config
        self._chi2_cache: dict[int, float] = {}

    def chi2_limit(self, dof: int) -> float:
        """The chi-square acceptance limit for `dof` degrees of freedom (inf for dof = 0: untestable)."""
        if dof <= 0:
            return float("inf")
        if dof not in self._chi2_cache:
            self._chi2_cache[dof] = float(chi2.ppf(self.config.consistency_probability, dof))
        return self._chi2_cache[dof]

    def _refine(self, points: StereoPoints, T_start: NDArray[np.float64]) -> RefinedPose:
        return refine_pose(self.rig, self.model, T_start, points.uv_left, points.uv_right, points.seen_left,
                           points.seen_right, sigma_px=self.config.pixel_sigma,
                           max_iterations=self.config.max_iterations)

    def measure(self, points: StereoPoints, T_start: NDArray[np.float64], *, fit_rms: float = 0.0,
                leave_one_out: bool = True) -> MeasureResult:
        """Refine from `T_start`, test, and (if `leave_one_out`) leave views out if needed."""
        if points.n_points < 3:
            return MeasureResult(None, None, points, (), False, "too_few_points")
        try:
            ref = self._refine(points, T_start)
        except InvalidInput:
            return MeasureResult(None, None, points, (), False, "undetermined")
        if not ref.well_determined:
            return MeasureResult(None, ref, points, (), False, "undetermined")
        failed = ref.chi2 > self.chi2_limit(ref.dof)
        dropped: list[tuple[int, int]] = []
        while ref.chi2 > self.chi2_limit(ref.dof):
            if (not leave_one_out or len(dropped) >= self.config.max_consistency_drops
                    or points.n_points - 1 < _MIN_POINTS_AFTER_DROP):
                return MeasureResult(None, ref, points, tuple(dropped), failed, "inconsistent")
            best: tuple[float, StereoPoints, RefinedPose, tuple[int, int]] | None = None
            for cam, seen in ((0, points.seen_left), (1, points.seen_right)):
                for m in np.flatnonzero(seen).tolist():
                    sub = points.without(cam, m)
                    try:
                        r = self._refine(sub, ref.T_ee_needle)
                    except InvalidInput:
                        continue
                    if not r.well_determined:
                        continue
                    # Compare subsets of equal size by their chi-square's upper-tail probability.
                    score = float(chi2.sf(r.chi2, r.dof)) if r.dof > 0 else 0.0
                    if best is None or score > best[0]:
                        best = (score, sub, r, (cam, m))
            if best is None:
                return MeasureResult(None, ref, points, tuple(dropped), failed, "inconsistent")
            _, points, ref, view = best
            dropped.append(view)
        if ref.covariance is None:  # not reached: every accepted refinement above is well determined
            return MeasureResult(None, ref, points, tuple(dropped), failed, "undetermined")
        meas = PoseMeasurement(ref.T_ee_needle, ref.covariance, ref.rms_px, points.n_points, ref.chi2, ref.dof,
                               "reprojection", fit_rms)
        return MeasureResult(meas, ref, points, tuple(dropped), failed, "ok")
